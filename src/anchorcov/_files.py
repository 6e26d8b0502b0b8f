"""Reading a file a user named: only regular files, never more than a stated size.

``Path.read_bytes`` on a FIFO blocks until someone writes to it (forever, for a scenario path
that is a named pipe), and on ``/dev/zero`` it never ends. Every file anchorcov reads because
a user named it (scenarios, key files, Zenoh configs, results) goes through :func:`read_regular`
instead, which opens without blocking, checks that the file is regular and reads at most
``limit`` bytes. Problems are ``OSError``s with ``strerror`` set, so the callers' existing
one-line messages ("cannot be read (…)") name them.
"""

from __future__ import annotations

import errno
import os
import stat

__all__ = ["MAX_TEXT_BYTES", "read_regular"]

#: Size limit for the text files anchorcov reads (a scenario with an inline grid is ~1 MB).
MAX_TEXT_BYTES = 64 << 20


def read_regular(path: str | os.PathLike[str], limit: int = MAX_TEXT_BYTES) -> bytes:
    """The bytes of the regular file at ``path``; ``OSError`` for anything else.

    Raises ``OSError`` with ``strerror`` "a FIFO, not a regular file" and the like for FIFOs,
    devices, sockets and directories, and "larger than N bytes" past ``limit``; the usual
    ``OSError`` when it cannot be opened.
    """
    # O_NONBLOCK: opening a FIFO for reading would otherwise wait for a writer.
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise OSError(
                errno.EINVAL, f"{_kind(info.st_mode)}, not a regular file", os.fspath(path)
            )
        if info.st_size > limit:
            raise OSError(errno.EFBIG, f"larger than {limit} bytes", os.fspath(path))
        os.set_blocking(fd, True)
        chunks: list[bytes] = []
        size = 0
        while True:
            chunk = os.read(fd, min(1 << 20, limit + 1 - size))
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
            if size > limit:  # grew while being read
                raise OSError(errno.EFBIG, f"larger than {limit} bytes", os.fspath(path))
        return b"".join(chunks)
    finally:
        os.close(fd)


def _kind(mode: int) -> str:
    for test, name in (
        (stat.S_ISDIR, "a directory"),
        (stat.S_ISFIFO, "a FIFO"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a special file"
