"""The cross-process compile lock (``anchorcov._compile_lock``): a process that needs a kernel
another process is compiling waits for it and loads it; the wait is bounded; a failed compile
releases its lock.

The kernels are a tiny module of the test's own with its own empty cache (``NUMBA_CACHE_DIR``),
each process a child interpreter that prepares anchorcov's cache first (which installs the
lock, as every anchorcov process does) and logs what it compiles (``ANCHORCOV_COMPILE_LOG``).
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from anchorcov import _compile_lock

_KERNELS = """
from numba import njit


@njit(cache=True)
def plus_one(x):
    return x + 1


@njit(cache=True)
def broken(x):
    return x.no_such_attribute
"""

# role "holder": hold plus_one's lock until a line arrives, then compile it under that lock.
# role "waiter": compile (or load) plus_one. role "impatient": the same with a wait of 0.3 s,
# then compile the broken kernel, and say what locks it holds afterwards.
_CHILD = """
import fcntl, json, os, signal, sys
from anchorcov import _compile_lock, _jitcache

signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C raises, however started

_jitcache.prepare()
import kernels

role = sys.argv[1]
lock = kernels.plus_one._cache._lock_path
print("READY " + json.dumps({"lock": lock, "installed": _compile_lock.installed(),
      "cache": type(kernels.plus_one._cache).__name__}), flush=True)
if role == "holder":
    assert _compile_lock._acquire(lock)
    print("HELD", flush=True)
    sys.stdin.readline()
    kernels.plus_one(1)
    _compile_lock._release(lock)
    print("DONE", flush=True)
    sys.exit(0)
if role == "impatient":
    _compile_lock.WAIT_S = 0.3
sys.stdin.readline()  # go
print("RESULT " + str(kernels.plus_one(1)), flush=True)
if role == "impatient":
    try:
        kernels.broken(1)
    except Exception as exc:
        failed = type(exc).__name__
    else:
        failed = None
    fd = os.open(kernels.broken._cache._lock_path, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # raises if anyone still held it
    print("AFTER " + json.dumps({"failed": failed, "held": sorted(_compile_lock._held),
          "waited_out": bool(_compile_lock._waited_out)}), flush=True)
"""


def _start(tmp_path: Path, role: str, logs: Path | None = None) -> subprocess.Popen[str]:
    (tmp_path / "kernels.py").write_text(_KERNELS)
    env = dict(os.environ)
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "cache")
    env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
    env.pop("ANCHORCOV_COMPILE_LOG", None)
    if logs is not None:
        logs.mkdir(exist_ok=True)
        env["ANCHORCOV_COMPILE_LOG"] = str(logs)
    return subprocess.Popen(
        [sys.executable, "-c", _CHILD, role],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True, env=env, cwd=tmp_path,
    )  # fmt: skip


def _line(child: subprocess.Popen[str], prefix: str) -> str:
    """The child's next line, which must start with ``prefix`` (its rest is returned)."""
    assert child.stdout is not None
    line = child.stdout.readline()
    if not line.startswith(prefix):
        child.kill()
        _, err = child.communicate(timeout=60)
        pytest.fail(f"expected {prefix!r}, got {line!r}; stderr: {err[-2000:]}")
    return line.removeprefix(prefix).strip()


def _say(child: subprocess.Popen[str], text: str = "go") -> None:
    assert child.stdin is not None
    child.stdin.write(text + "\n")
    child.stdin.flush()


def _finish(child: subprocess.Popen[str]) -> None:
    try:
        _, err = child.communicate(timeout=120)
    finally:
        child.kill()
        child.wait()
    assert child.returncode == 0, (err or "")[-2000:]


def _compiled(logs: Path) -> list[str]:
    return [
        json.loads(line)["qualname"]
        for log in logs.glob("*.jsonl")
        for line in log.read_text().splitlines()
    ]


def test_every_anchorcov_kernel_has_the_locking_cache() -> None:
    from anchorcov.geometry import voronoi
    from anchorcov.sim import fused

    assert _compile_lock.installed()
    for kernel in (voronoi.voronoi_cells_packed, fused._engine_step):
        assert type(kernel._cache).__name__ == "LockingCache"
        assert kernel._cache._lock_path.endswith(".nbi.lock")


def test_a_process_waits_for_anothers_compile_and_loads_it(tmp_path: Path) -> None:
    holder = _start(tmp_path, "holder")
    waiter = None
    try:
        ready = json.loads(_line(holder, "READY "))
        assert ready["installed"] and ready["cache"] == "LockingCache"
        _line(holder, "HELD")
        waiter = _start(tmp_path, "waiter", tmp_path / "logs")
        _line(waiter, "READY ")
        _say(waiter)  # it misses plus_one and waits: the holder has the lock
        time.sleep(1.0)
        assert waiter.poll() is None, "the waiter did not wait for the lock"
        _say(holder)  # compile and save under the lock, then let go
        _line(holder, "DONE")
        assert _line(waiter, "RESULT ") == "2"
    finally:
        for child in (holder, waiter):
            if child is not None:
                _finish(child)
    assert _compiled(tmp_path / "logs") == []  # loaded what the holder compiled


def test_the_wait_is_bounded_and_a_failed_compile_lets_go(tmp_path: Path) -> None:
    """Past ``WAIT_S`` (0.3 s here) a process compiles on its own, as without the lock, and
    waits for no other lock after; and a compile that fails (a typing error) releases the lock
    it took: no save follows it."""
    child = _start(tmp_path, "impatient", tmp_path / "logs")
    fd = None
    try:
        lock = json.loads(_line(child, "READY "))["lock"]
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # this process holds it, for good
        _say(child)
        assert _line(child, "RESULT ") == "2"
        after = json.loads(_line(child, "AFTER "))
    finally:
        _finish(child)
        if fd is not None:
            os.close(fd)
    # After a wait ran out, the process waits for no lock again (the holder may be stopped).
    assert after == {"failed": "TypingError", "held": [], "waited_out": True}
    # plus_one itself, once the wait ran out; then the broken one (a compile, which failed)
    assert _compiled(tmp_path / "logs") == ["plus_one", "broken"]


def test_a_wait_ends_at_ctrl_c(tmp_path: Path) -> None:
    """A process waiting for another's compile is interruptible: Ctrl-C ends it at once, not
    after ``WAIT_S``."""
    child = _start(tmp_path, "waiter", tmp_path / "logs")
    fd = None
    try:
        lock = json.loads(_line(child, "READY "))["lock"]
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        _say(child)
        time.sleep(1.0)
        assert child.poll() is None, "the child did not wait for the lock"
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=10)  # WAIT_S is 180 s
    finally:
        child.kill()
        child.wait()
        if fd is not None:
            os.close(fd)
    assert child.returncode != 0 and "KeyboardInterrupt" in err, err[-2000:]
    assert _compiled(tmp_path / "logs") == []
