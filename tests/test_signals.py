"""SIGINT and SIGTERM: deferred where a pool's locks are at stake, found inside the SystemError
a compiled kernel wraps them in, and turned into one line with exit 130 or 143 by every command."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from anchorcov import _signals


@pytest.fixture
def handlers():
    """Restore SIGINT and SIGTERM after a test that installs its own."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for signum, handler in saved.items():
        signal.signal(signum, handler)
    _signals._RAISED.clear()  # the signals it sent itself are not a later test's


@pytest.mark.parametrize("what", ["validate", "serialize"])
def test_a_signal_inside_pydantic_is_an_interruption_not_a_config_error(
    handlers, monkeypatch, what
):
    """pydantic-core calls the scenario's validators and serializers from Rust and turned a
    KeyboardInterrupt raised in one into its own error: seen on a loaded machine, Ctrl-C during
    `show small` printed "Error calling function `_sweep_as_table`: KeyboardInterrupt" as a
    configuration error, exit 2. Here the signal lands inside the sweep's serializer, which
    validation also calls."""
    from anchorcov.experiments.config import load_scenario, scenario, scenario_to_dict

    s = load_scenario("small")
    real, fired = scenario._thaw, []

    def thaw(value):
        if not fired:
            fired.append(True)
            os.kill(os.getpid(), signal.SIGINT)
        return real(value)

    monkeypatch.setattr(scenario, "_thaw", thaw)
    with pytest.raises(KeyboardInterrupt):
        if what == "validate":
            load_scenario("small")
        else:
            scenario_to_dict(s)
    assert fired


def _wait_for(flag: _signals.Deferred) -> None:
    for _ in range(1000):
        if flag.is_set():
            return
        time.sleep(0.001)


@pytest.mark.parametrize(
    ("signum", "expected"),
    [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, _signals.Terminated)],
)
def test_deferred_turns_either_signal_into_a_flag_then_raises_it(handlers, signum, expected):
    """Inside the block a signal only sets the flag (a raise inside concurrent.futures.wait
    would leave future locks held); raise_if_set then raises the matching interruption."""
    _signals.install()
    with _signals.deferred() as flag:
        os.kill(os.getpid(), signum)
        _wait_for(flag)
        assert flag.is_set() and flag.signum == signum
    with pytest.raises(expected) as info:
        flag.raise_if_set()
    assert _signals.exit_status(info.value) == 128 + signum
    # The handlers that raise are back after the block.
    with pytest.raises(expected):
        os.kill(os.getpid(), signum)
        time.sleep(1.0)


@pytest.mark.parametrize(
    ("signum", "expected"),
    [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, _signals.Terminated)],
)
def test_a_signal_during_a_held_import_is_raised_once_the_module_is_in(
    handlers, monkeypatch, signum, expected
):
    """A pyo3 extension's initialisation broken into by a signal panics (seen: SIGTERM to
    `show small` on a loaded machine, "thread '<unnamed>' panicked … failed to import
    `datetime` C API" and a PanicException traceback). import_held lets the import finish
    and raises the interruption after it; a module already imported is returned as it is."""
    import importlib
    import types

    _signals.install()
    done: list[str] = []

    def slow_import(name: str) -> types.ModuleType:
        os.kill(os.getpid(), signum)  # lands while the "initialisation" runs
        time.sleep(0.05)
        for _ in range(100):  # Python code runs, where a raising handler would raise
            sum(range(100))
        done.append(name)
        return types.ModuleType(name)

    monkeypatch.setattr(importlib, "import_module", slow_import)
    monkeypatch.delitem(sys.modules, "some_extension", raising=False)
    with pytest.raises(expected):
        _signals.import_held("some_extension")
    assert done == ["some_extension"]  # the import ran to its end before the raise
    assert _signals.import_held("signal") is signal  # already in: no import at all
    assert done == ["some_extension"]


def test_the_pyo3_extensions_are_imported_held(monkeypatch):
    """pydantic-core by the config package before any of its modules, zenoh by the commands
    whose own processes talk Zenoh (before their first import of it)."""
    import anchorcov.cli as cli

    source = Path(_signals.__file__).parent / "experiments" / "config" / "__init__.py"
    first = next(ln for ln in source.read_text().splitlines() if ln.startswith("from "))
    assert first.startswith("from . import _pyo3")
    pyo3 = (source.parent / "_pyo3.py").read_text()
    assert '_signals.import_held("pydantic_core")' in pyo3
    held: list[str] = []
    monkeypatch.setattr(_signals, "import_held", lambda name: held.append(name))
    for command in ("robot", "world", "node", "sim-robot", "fleet", "launch", "show", "run"):
        cli._import_extensions(command)
    # Not for the launcher (its children talk Zenoh), show or run.
    assert held == ["zenoh"] * 5
    assert cli._ZENOH_COMMANDS == {"robot", "world", "node", "sim-robot", "fleet"}


def test_deferred_leaves_someone_elses_handler_alone(handlers):
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    with _signals.deferred() as flag:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert not flag.is_set()
    assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    flag.raise_if_set()  # nothing arrived: nothing raised


def test_install_keeps_an_ignored_signal_ignored(handlers):
    """A process started with SIGTERM ignored (nohup-like set-ups) keeps it ignored."""
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _signals.install()
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    with pytest.raises(KeyboardInterrupt):  # SIGINT raises, as Python's default does
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1.0)


def test_interruption_is_found_in_an_exception_chain():
    """numba's dispatcher reports a signal raised in its C code as SystemError caused by it."""
    try:
        try:
            raise _signals.Terminated
        except KeyboardInterrupt as inner:
            raise SystemError("CPUDispatcher(f) returned a result with an exception set") from inner
    except SystemError as outer:
        found = _signals.interruption(outer)
    assert isinstance(found, _signals.Terminated)
    assert not _signals._RAISED  # no signal in this process: nothing to fall back on
    assert _signals.interruption(ValueError("x")) is None
    assert _signals.interruption(None) is None
    # A cycle in the chain ends the walk.
    a, b = ValueError("a"), ValueError("b")
    a.__context__, b.__context__ = b, a
    assert _signals.interruption(a) is None


def test_the_cli_turns_a_wrapped_interruption_into_its_exit_status(monkeypatch, capsys):
    """What main does with the SystemError a kernel wraps a signal in: one line, 143."""
    from anchorcov import cli

    def wrapped(argv):
        try:
            raise _signals.Terminated
        except KeyboardInterrupt as exc:
            raise SystemError("returned a result with an exception set") from exc

    monkeypatch.setattr(cli, "_dispatch", wrapped)
    assert cli.main(["list"]) == 143
    assert capsys.readouterr().err == "anchorcov: terminated\n"
    monkeypatch.setattr(cli, "_dispatch", lambda argv: (_ for _ in ()).throw(SystemError("x")))
    with pytest.raises(SystemError):
        cli.main(["list"])


def test_an_interruption_lost_in_the_compiler_still_ends_with_one_line(monkeypatch, capsys):
    """A signal whose interruption numba's compiler swallowed, after which the compiler fails
    in its own state (seen: RuntimeError "no compiled object yet" while saving a kernel to the
    cache, its chain without the interruption): one line and 143, not a traceback. The same
    error with no signal before it is a crash, and stays one."""
    from anchorcov import cli

    def lost_then_failed(argv):
        try:
            _signals._raise_interruption(signal.SIGTERM, None)  # what the handler does
        except KeyboardInterrupt:
            pass  # swallowed, as in a ctypes callback
        _signals.disarm()  # no backstop timer in this test
        raise RuntimeError("no compiled object yet for <Library '_engine_step'>")

    monkeypatch.setattr(cli, "_BACKSTOP_S", None)
    monkeypatch.setattr(cli, "_dispatch", lost_then_failed)
    try:
        assert cli.main(["list"]) == 143
        assert capsys.readouterr().err == "anchorcov: terminated\n"
        # The next command starts afresh (install clears the record).
        monkeypatch.setattr(
            cli, "_dispatch", lambda argv: (_ for _ in ()).throw(RuntimeError("crash"))
        )
        with pytest.raises(RuntimeError, match="crash"):
            cli.main(["list"])
    finally:
        _signals._RAISED.clear()


def _anchorcov(*args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
    )


def _signal_after(proc: subprocess.Popen[str], delay: float, signum: int) -> tuple[int, str]:
    time.sleep(delay)
    sent = time.monotonic()
    proc.send_signal(signum)
    try:
        _, err = proc.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        pytest.fail(f"no exit within 60 s of signal {signum}")
    assert time.monotonic() - sent < 60
    return proc.returncode, err


def _handling_installed(pid: int) -> None:
    """Wait (at most 30 s) until process ``pid`` catches SIGTERM: anchorcov's first statement
    (``_entry``) does; the interpreter does not. Until then the interpreter is starting (its
    ``site`` and ``runpy``, tens of milliseconds, far more on a loaded machine), out of any
    program's reach: a KeyboardInterrupt there is the interpreter's own traceback."""
    bit = 1 << (signal.SIGTERM - 1)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
        except OSError:
            return  # it has ended already
        caught = next(ln for ln in status.splitlines() if ln.startswith("SigCgt:"))
        if int(caught.split()[1], 16) & bit:
            return
        time.sleep(0.002)
    pytest.fail("anchorcov installed no signal handling within 30 s")


@pytest.mark.parametrize(
    ("signum", "status", "word"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
)
@pytest.mark.parametrize("delay", [0.0, 0.1, 0.3, 1.5])
def test_show_ends_with_one_line_whenever_the_signal_comes(signum, status, word, delay):
    """`show small` interrupted early (while modules are still importing) used to print a
    KeyboardInterrupt traceback. Whenever it lands after anchorcov's first statement (the
    delay counts from there, see _handling_installed): one line and the signal's status, or the
    command had already finished."""
    proc = _anchorcov("show", "small")
    _handling_installed(proc.pid)
    code, err = _signal_after(proc, delay, signum)
    assert "Traceback" not in err
    # -signum: the signal came before the interpreter had installed any handler (its default
    # action ends the process silently); 0: the command had already finished.
    if code not in (0, -signum):
        assert code == status, err
        assert err.strip().splitlines()[-1].startswith(f"anchorcov: {word}"), err


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
@pytest.mark.parametrize("delay", [1.0, 2.5, 4.0])
def test_a_long_run_ends_with_one_line(signum, status, delay):
    """`run` of a long scenario: a signal while kernels compile or run ends it with one line;
    before, 2 of 7 tries ended in `SystemError: CPUDispatcher(...) returned a result with an
    exception set`."""
    proc = _anchorcov("run", "small", "--method", "aoc", "--trials", "5", "--set", "steps=50000")
    code, err = _signal_after(proc, delay, signum)
    assert "Traceback" not in err and "SystemError" not in err, err
    assert code == status, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_sweep_and_its_pool_workers_end_on_a_signal(tmp_path, signum, status):
    """A sweep on a local pool: the signal ends the sweep and every worker it started, with one
    line and the signal's status; finished tasks are kept (the rerun resumes)."""
    psutil = pytest.importorskip("psutil")
    out = tmp_path / "results"
    proc = _anchorcov(
        "sweep",
        "small",
        "--trials",
        "6",
        "--jobs",
        "2",
        "--out",
        str(out),
        "--quiet",
        "--set",
        "steps=20000",
    )
    parent = psutil.Process(proc.pid)
    workers: list[psutil.Process] = []
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(workers) < 2 and proc.poll() is None:
        workers = [c for c in parent.children(recursive=True) if c.is_running()]
        time.sleep(0.1)
    assert len(workers) >= 2, "the pool never started"
    time.sleep(1.0)
    proc.send_signal(signum)
    sent = time.monotonic()
    _, err = proc.communicate(timeout=60)
    _, alive = psutil.wait_procs(workers, timeout=30)
    gone_after = time.monotonic() - sent
    assert not alive, f"workers still running {gone_after:.1f} s after the signal: {alive}"
    assert proc.returncode == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "rerun the same command to resume" in lines[0]


@pytest.mark.parametrize(
    "args",
    [
        ["run", "small", "--method", "aoc", "--trials", "1", "--set", "steps=3"],  # rich table
        ["run", "small", "--method", "aoc", "--trials", "1", "--set", "steps=3", "--json"],
        ["show", "small"],
    ],
)
def test_a_closed_output_pipe_ends_a_command_quietly_with_141(args):
    """`anchorcov … | true`: the reader is gone before the output is written. The table path
    (rich) used to exit 1; every output path now exits 141 with nothing on stderr."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env={**os.environ, "NUMBA_NUM_THREADS": "1"},
    )
    assert proc.stdout is not None
    proc.stdout.close()  # the reader is gone
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 141, err
    assert err == b""


_SWALLOWED = r"""
import ctypes, sys, time
from anchorcov import _signals

_signals.install(backstop=1.0)


@ctypes.CFUNCTYPE(None)
def callback():
    # As numba's compiler does through llvmlite: Python called back from C. An exception
    # raised here cannot propagate; the interpreter reports it as unraisable and goes on.
    print("ready", flush=True)
    time.sleep(5.0)


callback()
time.sleep(30.0)  # the program would go on, the interruption lost
print("not interrupted", flush=True)
"""


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_an_interruption_lost_in_a_callback_still_ends_the_process(signum, status):
    """Seen on a fresh clone: Ctrl-C while numba compiled was raised inside a ctypes callback,
    printed as 'Exception ignored …' with a traceback, and lost; the run went on. The backstop
    ends the process with the one line, and the lost exception prints nothing."""
    proc = subprocess.Popen(
        [sys.executable, "-c", _SWALLOWED],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signum)
    out, err = proc.communicate(timeout=20)  # the program alone would run 35 s
    assert proc.returncode == status, err
    assert "not interrupted" not in out
    assert err.strip().splitlines() == [
        "anchorcov: terminated" if signum == signal.SIGTERM else "anchorcov: interrupted"
    ], err
