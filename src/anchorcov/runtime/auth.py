"""The team key and the HMAC-SHA256 tag that authenticates every envelope of :mod:`.wire`.

Authentication. With a team key (:func:`load_key`; at least ``MIN_KEY_BYTES`` = 16 bytes) the
encoders append the tag and :func:`decode` rejects an untagged envelope (``"untagged"``) and a
wrong tag (``"bad-tag"``, compared in constant time) before it looks at the payload. Without a
key the encoders send no tag and :func:`decode` accepts one only if it is present in full (its
value is not checked). The header is validated before the tag: a damaged header is reported as
what it is.

The tag binds the envelope to a context, the team name and the run id (:class:`TeamKey`), so
that a message recorded under another team, or in an earlier run with the same key (whose steps
restart at 0), fails as ``"bad-tag"``::

    tag = HMAC-SHA256(secret, b"AOCR-ctx" || uint16 len(T) || T || uint16 len(R) || R
                              || envelope bytes [0, 22+L))

with ``T`` the team name and ``R`` the run id as UTF-8 (both ASCII in practice), lengths
big-endian byte counts. A plain ``bytes`` key is the secret with an empty team and run id
(``T = R = b""``). Without a run id (``R`` empty) a recording of an earlier run of the same team
and key is still accepted.

Every name is importable from :mod:`anchorcov.runtime.wire` too.
"""

from __future__ import annotations

import hmac
import os
import re
import stat
from typing import Final

from .._files import read_regular
from .fields import WireError

__all__ = [
    "MIN_KEY_BYTES",
    "RUN_ID_CHARS",
    "TAG_BYTES",
    "TAG_CONTEXT_MAGIC",
    "TeamKey",
    "check_run_id",
    "key_file_too_open",
    "load_key",
    "tag_context",
    "team_key",
]

TAG_BYTES: Final = 32
MIN_KEY_BYTES: Final = 16
#: What the HMAC input starts with, before the team and the run id (module docstring).
TAG_CONTEXT_MAGIC: Final = b"AOCR-ctx"
#: What a run id may be made of, for messages: 1 to 64 of these.
RUN_ID_CHARS: Final = "letters, digits, '_' or '-'"
_RUN_ID = re.compile(r"[A-Za-z0-9_-]{1,64}")
_UINT16 = 2**16


def check_run_id(run_id: object) -> str:
    """``run_id`` if it is 1 to 64 ASCII letters, digits, ``_`` or ``-``; else ValueError with
    a one-line message saying what is allowed (the CLI's ``--run-id``)."""
    if not isinstance(run_id, str) or not _RUN_ID.fullmatch(run_id):
        raise ValueError(f"run id: {run_id!r} is not allowed; use 1 to 64 {RUN_ID_CHARS}")
    return run_id


def tag_context(team: str, run_id: str) -> bytes:
    """The bytes the HMAC input starts with (module docstring): ``TAG_CONTEXT_MAGIC``, then the
    team and the run id, each as a big-endian uint16 byte count and its UTF-8 bytes."""
    parts = [TAG_CONTEXT_MAGIC]
    for name, text in (("team", team), ("run id", run_id)):
        if not isinstance(text, str):
            raise WireError("key", f"tag context: {name} must be a str; got {type(text).__name__}")
        raw = text.encode("utf-8")
        if len(raw) >= _UINT16:
            raise WireError("key", f"tag context: {name} is {len(raw)} bytes; at most 65535")
        parts += [len(raw).to_bytes(2, "big"), raw]
    return b"".join(parts)


class TeamKey:
    """The team's shared secret bound to a context: the team name and the run id.

    Every tag made or checked with it covers :func:`tag_context` ``(team, run_id)`` before the
    envelope, so a message tagged for another team or another run fails as ``"bad-tag"`` (a
    replay of an earlier run's recording among them). ``run_id = ""`` binds no run. The secret
    is never shown by ``repr``.
    """

    __slots__ = ("_prefix", "_secret", "run_id", "team")

    def __init__(self, secret: bytes, team: str = "", run_id: str = "") -> None:
        if not isinstance(secret, bytes | bytearray | memoryview):
            raise WireError(
                "key", f"team key must be bytes, a TeamKey or None; got {type(secret).__name__}"
            )
        raw = bytes(secret)
        if len(raw) < MIN_KEY_BYTES:
            raise WireError(
                "key",
                f"team key must be at least MIN_KEY_BYTES = {MIN_KEY_BYTES} bytes; got {len(raw)}",
            )
        if run_id != "":
            check_run_id(run_id)
        self._prefix = tag_context(team, run_id)
        self._secret = raw
        self.team = team
        self.run_id = run_id

    def tag(self, body: bytes) -> bytes:
        """The 32-byte HMAC-SHA256 tag of the envelope bytes ``body`` in this context."""
        return hmac.digest(self._secret, self._prefix + body, "sha256")

    def __repr__(self) -> str:
        return f"TeamKey(team={self.team!r}, run_id={self.run_id!r})"


def team_key(key: object) -> TeamKey | None:
    """``key`` as a :class:`TeamKey` (a plain secret binds no team or run), or None."""
    if key is None or isinstance(key, TeamKey):
        return key
    return TeamKey(key)  # type: ignore[arg-type]


def load_key(path: str | os.PathLike[str]) -> bytes:
    """The team key: the raw bytes of the regular file at ``path``, one trailing newline
    (``\\n``) stripped; at least :data:`MIN_KEY_BYTES` bytes, else :class:`WireError` (reason
    ``"key"``). (:func:`key_file_too_open` says whether others may read it.)"""
    try:
        raw = read_regular(path, 1 << 20)
    except OSError as exc:
        raise WireError(
            "key", f"team key file {os.fspath(path)!s}: cannot read ({exc.strerror})"
        ) from None
    key = raw[:-1] if raw.endswith(b"\n") else raw
    if len(key) < MIN_KEY_BYTES:
        raise WireError(
            "key",
            f"team key file {os.fspath(path)!s} holds {len(key)} bytes; a key must be at least "
            f"MIN_KEY_BYTES = {MIN_KEY_BYTES} bytes (one trailing newline is not counted)",
        )
    return key


def key_file_too_open(path: str | os.PathLike[str]) -> str | None:
    """A one-line warning if the key file at ``path`` is readable or writable by its group or
    by others (as ssh warns about a private key), else None."""
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        return None
    if not mode & 0o077:
        return None
    return (
        f"permissions {mode:04o} for {os.fspath(path)!r} are too open: the team key must be "
        "readable by its owner only (chmod 600)"
    )
