"""The compiled-kernel cache is keyed by the package's sources (anchorcov._jitcache)."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numba
import numpy as np
import pytest

from anchorcov import _jitcache


def _tree(root: Path) -> Path:
    pkg = root / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("from numba import njit\nx = 1\n")
    (pkg / "sub" / "b.py").write_text("# njit kernels\ny = 2\n")
    (pkg / "plain.py").write_text("z = 3\n")
    (pkg / "notes.txt").write_text("not source\n")
    return pkg


def test_digest_follows_every_file_with_kernels(tmp_path: Path) -> None:
    pkg = _tree(tmp_path)
    first = _jitcache.source_digest(pkg)
    assert len(first) == 16 and first == _jitcache.source_digest(pkg)
    (pkg / "notes.txt").write_text("changed, but not source\n")
    (pkg / "plain.py").write_text("z = 4  # no kernels here\n")
    assert _jitcache.source_digest(pkg) == first
    (pkg / "sub" / "b.py").write_text("# njit kernels\ny = 3\n")
    second = _jitcache.source_digest(pkg)
    assert second != first
    # A renamed file with the same bytes is a different tree too.
    (pkg / "sub" / "b.py").rename(pkg / "sub" / "c.py")
    assert _jitcache.source_digest(pkg) not in (first, second)


def _cache_dir_in_child(env: dict[str, str]) -> str:
    code = "import anchorcov.geometry, numba; print(numba.config.CACHE_DIR)"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_import_keys_the_cache_by_the_sources(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    import anchorcov

    digest = _jitcache.source_digest(Path(anchorcov.__file__).parent)
    assert _cache_dir_in_child(env) == str(tmp_path / "anchorcov" / "numba" / digest)


def test_the_package_and_its_command_line_import_without_numba() -> None:
    """`import anchorcov` (and so the command line, which installs its signal handling first)
    loads no numba; the first kernel package imported prepares the cache and threading layer,
    and `anchorcov.lloyd` is still there."""
    code = (
        "import sys, anchorcov, anchorcov.cli; assert 'numba' not in sys.modules; "
        "from anchorcov import _jitcache; assert not _jitcache._PREPARED; "
        "lloyd = anchorcov.lloyd; assert 'numba' in sys.modules and _jitcache._PREPARED; "
        "print(lloyd.__module__)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "anchorcov.geometry.lloyd"


def test_a_users_numba_cache_dir_wins(tmp_path: Path) -> None:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"), XDG_CACHE_HOME=str(tmp_path))
    assert _cache_dir_in_child(env) == str(tmp_path / "mine")
    assert not (tmp_path / "anchorcov").exists()


def test_stale_versions_are_pruned_and_recent_ones_kept(tmp_path: Path) -> None:
    base = tmp_path / "anchorcov" / "numba"
    old, recent = base / "old", base / "recent"
    for d in (old, recent):
        d.mkdir(parents=True)
        (d / ".writable").touch()
    long_ago = time.time() - 30 * 24 * 3600
    os.utime(old / ".writable", (long_ago, long_ago))
    keep = base / "current"
    keep.mkdir()
    _jitcache._prune(base, keep)
    assert not old.exists() and recent.exists() and keep.exists()


_KERNELS = """
import numpy as np
from numba import njit, prange


@njit(cache=True, parallel=True)
def inner(x):
    y = np.zeros(x.size)
    for i in prange(x.size):
        y[i] = 2.0 * x[i]
    return y


@njit(cache=True)
def outer(x):
    return inner(x).sum()
"""


def _kernel_child(tmp_path: Path, call: str, *, first: str = "") -> subprocess.CompletedProcess:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(tmp_path))
    code = f"{first}import numpy as np, nbkernels; print(np.sum(nbkernels.{call}(np.ones(10))))"
    return subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )


def test_cached_serial_callers_of_parallel_kernels_survive_any_fill_order(tmp_path: Path) -> None:
    """numba saves a serial kernel without the hook that starts the threading layer when the
    parallel kernel it calls came from the cache; loading that entry in a fresh process then
    crashes (the SIGSEGV of tests/test_runtime.py's robots, anchorcov._jitcache). Importing
    a package of anchorcov's kernels first starts the layer, so the same entry runs."""
    (tmp_path / "nbkernels.py").write_text(_KERNELS)
    # One process compiles only the parallel kernel; the next compiles the caller on top of the
    # cached callee, so the caller's entry is saved without the hook.
    for call in ("inner", "outer"):
        done = _kernel_child(tmp_path, call)
        assert done.returncode == 0 and done.stdout.strip() == "20.0", done.stderr
    fixed = _kernel_child(tmp_path, "outer", first="import anchorcov.sim; ")
    assert fixed.returncode == 0 and fixed.stdout.strip() == "20.0", fixed.stderr
    # The control shows the test can fail: without anchorcov the same entry crashes, as long as
    # numba has the bug. If a numba release fixes it, this skip says the guard may go.
    bare = _kernel_child(tmp_path, "outer")
    if bare.returncode == 0:
        pytest.skip("this numba no longer drops the hook; _jitcache.start_parallel_runtime may go")
    assert bare.returncode == -signal.SIGSEGV, (bare.returncode, bare.stderr)


# In a new process: what numba decided about BLAS with the check deferred, whether SciPy's
# linalg was imported to decide it, and a BLAS product compiled and run afterwards.
_BLAS_CHILD = """
import sys
import numpy as np
import anchorcov.geometry  # prepares the cache: the deferred check is installed here
from numba import njit
from numba.core.registry import cpu_target

cpu_target.target_context.refresh()  # what loading the first kernel does
import numba.np.arraymath as arraymath

quiet = "scipy.linalg" not in sys.modules
matmul = njit(cache=False)(lambda a, b: np.dot(a, b))
a = np.arange(12.0).reshape(3, 4)
b = np.arange(8.0).reshape(4, 2) - 3.0
print(arraymath._HAVE_BLAS, quiet, bool(np.array_equal(matmul(a, b), a @ b)))
"""


def test_numbas_blas_check_gives_its_answer_without_importing_scipy_linalg() -> None:
    """``_jitcache.defer_scipy_linalg``: the same answer as numba's own check (SciPy's BLAS is
    a dependency: True), made without importing ``scipy.linalg``; ``np.dot`` still compiles
    to BLAS and runs, importing what it needs then."""
    from numba.np.linalg import ensure_blas

    ensure_blas()  # numba's own check passes here (it imports scipy.linalg in this process)
    child = [sys.executable, "-c", _BLAS_CHILD]
    done = subprocess.run(child, capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["True", "True", "True"]


# numba's parallel transformations other than prange (numba.core.cpu.ParallelOptions).
_TRANSFORMS = (
    "comprehension",
    "reduction",
    "inplace_binop",
    "setitem",
    "numpy",
    "stencil",
    "fusion",
)


def _parallel_kernels() -> list[tuple[str, str, ast.expr]]:
    """(module, kernel, the ``parallel=`` expression) of every kernel in the package's sources
    that numba compiles with a ``parallel`` option."""
    import anchorcov

    root = Path(anchorcov.__file__).parent
    found = []
    for path in sorted(root.rglob("*.py")):
        module = ".".join(("anchorcov", *path.relative_to(root).with_suffix("").parts))
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if not isinstance(node, ast.FunctionDef):
                continue
            for deco in node.decorator_list:
                if isinstance(deco, ast.Call):
                    for kw in deco.keywords:
                        if kw.arg == "parallel":
                            found.append((module.removesuffix(".__init__"), node.name, kw.value))
    return found


def test_threaded_kernels_parallelise_their_prange_loop_only() -> None:
    """Every threaded kernel has numba's ``parallel`` option set to ``PRANGE_ONLY`` (its
    ``prange`` loop, no other transformation), and reading the option leaves it whole: numba
    empties a dict given for it (see ``geometry._parallel``)."""
    import importlib

    from numba.core.cpu import ParallelOptions

    from anchorcov.geometry._parallel import PRANGE_ONLY

    kernels = _parallel_kernels()
    names = {f"{m}.{k}" for m, k, _ in kernels}
    assert names >= {
        "anchorcov.geometry.voronoi._walk_spans",
        "anchorcov.geometry.gaussian.mixture._mixture_spans",
        "anchorcov.agent.gossip._merge_rows_parallel",
        "anchorcov.agent.gossip._used_columns_parallel",
        "anchorcov.sim.network._count_rows_parallel",
        "anchorcov.sim.network._fill_rows_parallel",
    }, names
    for module, kernel, value in kernels:
        assert isinstance(value, ast.Name) and value.id == "PRANGE_ONLY", (module, kernel)
        dispatcher = getattr(importlib.import_module(module), kernel)
        assert dispatcher.targetoptions["parallel"] is PRANGE_ONLY, (module, kernel)
    for _ in range(2):  # as numba reads it at every compile
        read = ParallelOptions(PRANGE_ONLY)
        assert read.enabled and read.prange and not any(getattr(read, f) for f in _TRANSFORMS)


def _double_beside_a_prange(x: np.ndarray) -> np.ndarray:
    """Compiled by the test below (its globals, numba's prange among them, are module-level: a
    closure's ``prange`` is not recognised as one)."""
    out = np.zeros(x.shape[0])
    for i in numba.prange(x.shape[0]):
        out[i] = 2 * x[i]
    return out + x


def test_prange_only_compiles_one_parallel_loop_at_every_compile() -> None:
    """A kernel with an allocation and an array expression beside its ``prange`` loop compiles
    one parallel loop, for its first signature and its second, with ``PRANGE_ONLY``; with the
    dict numba documents, only its first signature does (the control: the trap it avoids)."""
    from anchorcov.geometry._parallel import PRANGE_ONLY

    def loops(option: object) -> list[int]:
        kernel = numba.njit(parallel=option)(_double_beside_a_prange)
        counts = []
        for x in (np.arange(4.0), np.arange(4)):  # two signatures
            with warnings.catch_warnings():
                # numba's note that the helpers it compiles for np.zeros and the sum, which
                # inherit the option, have nothing to run in parallel.
                warnings.simplefilter("ignore", numba.NumbaPerformanceWarning)
                assert list(kernel(x)) == [0, 3, 6, 9]
            diagnostics = kernel.overloads[kernel.signatures[-1]].metadata["parfor_diagnostics"]
            counts.append(len(diagnostics.initial_parfors))
        return counts

    assert loops(PRANGE_ONLY) == [1, 1]
    as_dict = {f: getattr(PRANGE_ONLY, f) for f in ("prange", *_TRANSFORMS)}
    first, second = loops(as_dict)
    if second == 1:
        pytest.skip("this numba no longer empties a dict parallel option; a dict would now do")
    assert first == 1 and second > 1
