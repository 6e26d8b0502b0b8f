"""Results on disk: one directory holds every task of every sweep written into it.

Layout (other code reads it; the names are the contract)::

    OUT/manifest.json
    OUT/<scenario>/tasks/<method>/p<point>-s<seed>.parquet   per-step rows of one task
    OUT/<scenario>/tasks/<method>/p<point>-s<seed>.json      the task's marker; written LAST
    OUT/<scenario>/summary.csv                               one row per verified task

Every file is written atomically (temporary file in the same directory, flush, fsync,
``os.replace``) and a task's ``.json`` only after its ``.parquet`` is in place, so a crash or a
full disk never leaves a task that looks finished; a ``.parquet`` without its ``.json`` is
simply recomputed. Parquet files are written with fixed settings and no timestamps, so the same
task gives byte-identical files; the summary's ``wall_s`` is the only field that changes from
run to run.

Verification contract (results format 2). A task is *finished* only when its marker
*verifies*: the marker is the task's summary plus ``results_format``, the identity of the task
(``scenario``, ``method``, ``point``, ``seed``, ``task_id``, which must agree with where the
file lies), ``config_hash`` (the hash of the sweep point's configuration), ``parquet_size`` and
``parquet_sha256`` (of the parquet's bytes) and, as its last key, ``marker_sha256``: the SHA-256
of the canonical JSON (sorted keys, no spaces, ASCII) of every other key. The manifest carries
``manifest_sha256`` the same way. A truncated, swapped or edited file therefore no longer
verifies; the checksums catch damage and hand edits, not forgery (anyone can recompute them).
A sweep recomputes a task that does not verify, or whose ``config_hash`` is not its point's
hash now, and says which and why; :mod:`anchorcov.experiments.verify` does the checking, and the
figures and report refuse a directory with a damaged task. ``manifest.json`` records, per
scenario, the base configuration and its hash (a results directory never mixes
configurations), the methods, the seeds run so far, the sweep points (with their hashes) and
the start and end of every sweep. A damaged manifest is refused with one line (delete it, and
the next sweep rebuilds it from the task markers that verify and match its configuration; a
marker of another configuration makes that sweep refuse the directory instead). A directory of
results format 1 (no checksums) is still accepted by a sweep, which recomputes every task and
upgrades it; the figures and report refuse it until then.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import hashlib
import io
import json
import os
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import __version__
from .._files import read_regular
from ..errors import ResultsError
from ..sim.engine import RunResult
from ..sim.result_views import state_columns
from .config import Scenario, scenario_hash, scenario_to_dict

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = [
    "FORMAT",
    "LIST_COLUMNS",
    "MANIFEST_CHECKSUM",
    "MARKER_CHECKSUM",
    "MARKER_KEYS",
    "METHOD_ORDER",
    "SCALAR_COLUMNS",
    "STEP_SCHEMA",  # noqa: F822 (module __getattr__: built on first use)
    "PointInfo",
    "ResultsDir",
    "ResultsError",
    "ResultsFileError",
    "atomic_write_bytes",
    "canonical_sha256",
    "is_json",
    "parquet_bytes",
    "parse_json",
    "read_steps",
    "seal_problem",
    "sealed",
    "step_columns",
    "steps_table",
    "summary_csv_bytes",
    "task_id",
    "task_stem",
    "timestamp",
]

FORMAT = 2
# Formats a sweep can still read: format 1 had no checksums; its tasks are recomputed.
_READABLE_FORMATS = (1, 2)
# Rows of summary.csv and listings follow the paper's order of methods.
METHOD_ORDER = ("cvt", "aoc", "aoc-nc")
# Every results file is read only when it is a regular file (a FIFO planted in a results
# directory would block a rerun forever), and never beyond this size.
MAX_RESULT_BYTES = 1 << 40
_TMP_PREFIX = ".tmp-"
MANIFEST_CHECKSUM = "manifest_sha256"
MARKER_CHECKSUM = "marker_sha256"
# Keys a marker adds to the task's summary to make it verifiable; not part of summary.csv.
MARKER_KEYS = ("results_format", "parquet_size", "parquet_sha256", MARKER_CHECKSUM)

# The per-state columns of a task's parquet, in file order: one value per state, then one list
# per state with one entry per robot. Every column is float64 except these integer counts.
# Tasks written before the safety columns (min_distance, contacts) or the workspace centres
# (centre_error, max_centre_error; heading, centre_x, centre_y) lack them and still verify:
# readers take the columns a file has (experiments.reading).
SCALAR_COLUMNS = (
    "step",
    "time",
    "cost",
    "optimal",
    "regret",
    "cumulative_regret",
    "max_centroid_distance",
    "rounds",
    "radius_spread",
    "mean_radius",
    "anchor_x",
    "anchor_y",
    "min_distance",
    "contacts",
    "centre_error",
    "max_centre_error",
)
LIST_COLUMNS = ("x", "y", "radius", "angle", "heading", "centre_x", "centre_y")
_INT_COLUMNS = ("step", "rounds", "contacts")


# pyarrow is imported where a table is built, written or read, not with this module: a run
# that keeps no results (`anchorcov run` without --out, a robot, a world) would otherwise pay
# its import, about 0.1 s of CPU, at every start.
@functools.cache
def _step_schema() -> pa.Schema:
    import pyarrow as pa

    return pa.schema(
        [(name, pa.int64() if name in _INT_COLUMNS else pa.float64()) for name in SCALAR_COLUMNS]
        + [(name, pa.list_(pa.float64())) for name in LIST_COLUMNS]
    )


def __getattr__(name: str) -> object:
    """``STEP_SCHEMA``, the Arrow schema of a task's per-step table, built on first use."""
    if name == "STEP_SCHEMA":
        return _step_schema()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# Fixed writer settings: the same table always gives the same bytes (pyarrow stores no timestamp).
_PARQUET_OPTIONS: dict[str, Any] = {
    "compression": "zstd",
    "compression_level": 3,
    "use_dictionary": False,
    "write_statistics": True,
    "store_schema": True,
    "version": "2.6",
}
# Leading columns of summary.csv; the summary's own keys follow in the order they are written.
_CSV_LEAD = ("task_id", "scenario", "point", "point_label", "method", "seed")
_CSV_TAIL = ("overrides", "config_hash", "wall_s")
_SAFE_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")
# The file name (without suffix) of a task, exactly as task_stem writes it.
_MARKER_NAME = re.compile(r"p(?P<point>0|[1-9][0-9]*)-s(?P<seed>0|[1-9][0-9]*)")


class ResultsFileError(ResultsError, OSError):
    """A file of a results directory that cannot be read or does not verify (damaged, edited,
    of another format).

    Also an :class:`OSError`, as :class:`gzip.BadGzipFile` is: whoever reports unreadable files
    in one line reports these too. The message is one line, names the file and says what to do.
    """

    def __init__(self, message: str, path: Path | None = None, *, damaged: bool = False) -> None:
        super().__init__(message)
        self.path = path
        # True when the file is there and readable but its content does not verify.
        self.damaged = damaged


def timestamp() -> str:
    """The current UTC time as ISO 8601, to the second (manifest times)."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def _os_problem(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


# --- atomic files ---------------------------------------------------------------------------------


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that ``path`` is either absent/old or complete.

    The bytes go to a temporary file in the same directory (``os.replace`` is atomic only within
    one file system), are flushed and fsynced, then renamed over ``path``. On any failure,
    including KeyboardInterrupt, the temporary file is removed and the exception propagates.
    """
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f"{_TMP_PREFIX}{path.name}.")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(path.parent)


def _fsync_dir(folder: Path) -> None:
    # Makes the rename itself durable; not every platform can open a directory, which is harmless.
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _json_bytes(data: Any) -> bytes:
    return (json.dumps(data, indent=2) + "\n").encode("utf-8")


# --- self-verifying JSON --------------------------------------------------------------------------

_NOT_JSON = object()


def parse_json(raw: bytes) -> Any:
    """``raw`` parsed as JSON, or a sentinel that is no JSON value when it is not JSON."""
    try:
        return json.loads(raw)
    except (ValueError, RecursionError):  # bad bytes, bad text, absurd nesting or digits
        return _NOT_JSON


def is_json(value: Any) -> bool:
    """False for the sentinel :func:`parse_json` returns for bytes that are not JSON."""
    return value is not _NOT_JSON


def canonical_sha256(data: Any) -> str:
    """SHA-256 (hex) of ``data`` as canonical JSON: sorted keys, no spaces, ASCII.

    A JSON document read back gives the same canonical text as the data it was written from
    (floats print as their shortest round-trip form), so the digest survives any formatting.
    """
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def sealed(body: Mapping[str, Any], key: str) -> dict[str, Any]:
    """``body`` with ``key`` added last: the :func:`canonical_sha256` of ``body``."""
    data = {k: v for k, v in body.items() if k != key}
    return {**data, key: canonical_sha256(data)}


def seal_problem(data: Mapping[str, Any], key: str) -> str | None:
    """Why ``data`` does not verify against its own checksum under ``key``; None when it does."""
    recorded = data.get(key)
    if not isinstance(recorded, str):
        return "no checksum"
    try:
        digest = canonical_sha256({k: v for k, v in data.items() if k != key})
    except (ValueError, RecursionError):
        return "not canonical JSON"
    return None if recorded == digest else "checksum mismatch (edited or damaged)"


def _is_int(value: Any) -> bool:
    # JSON true is a Python int too; it is no index, seed or format.
    return isinstance(value, int) and not isinstance(value, bool)


def _shown(value: Any) -> str:
    """``repr(value)``, cut short: a damaged file's content must not flood a one-line error."""
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _is_name(value: Any) -> bool:
    return isinstance(value, str) and _SAFE_NAME.fullmatch(value) is not None


def _point_problem(where: str, point: Any) -> str | None:
    if not isinstance(point, dict):
        return f"{where}: must be a table"
    if not _is_int(point.get("index")) or point["index"] < 0:
        return f"{where}.index: must be an integer ≥ 0"
    if not isinstance(point.get("label", ""), str):
        return f"{where}.label: must be text"
    overrides = point.get("overrides", [])
    if not isinstance(overrides, list) or not all(
        isinstance(o, list) and len(o) == 2 and isinstance(o[0], str) for o in overrides
    ):
        return f"{where}.overrides: must be a list of [key, value] pairs"
    if not isinstance(point.get("hash"), str):
        return f"{where}.hash: must be text"
    return None


def _entry_problem(name: Any, entry: Any) -> str | None:
    if not _is_name(name):
        return f"scenarios: {_shown(name)} is no scenario name"
    where = f"scenarios.{name}"
    if not isinstance(entry, dict):
        return f"{where}: must be a table"
    if not isinstance(entry.get("config"), dict):
        return f"{where}.config: must be a table"
    if not isinstance(entry.get("hash"), str):
        return f"{where}.hash: must be text"
    methods = entry.get("methods")
    if not isinstance(methods, list) or not all(_is_name(m) for m in methods):
        return f"{where}.methods: must be a list of method names"
    seeds = entry.get("seeds")
    if not isinstance(seeds, list) or not all(_is_int(s) and s >= 0 for s in seeds):
        return f"{where}.seeds: must be a list of integers ≥ 0"
    points = entry.get("points")
    if not isinstance(points, list) or not points:
        return f"{where}.points: must be a non-empty list of sweep points"
    for i, point in enumerate(points):
        problem = _point_problem(f"{where}.points[{i}]", point)
        if problem is not None:
            return problem
    if len({p["index"] for p in points}) != len(points):
        return f"{where}.points: two points share an index"
    return None


def _manifest_problem(data: Any) -> str | None:
    """Why ``data`` is no usable manifest (the field and what is wrong); None when it is."""
    if not is_json(data):
        return "not JSON"
    if not isinstance(data, dict):
        return "not a JSON object"
    if not _is_int(data.get("format")) or data["format"] not in _READABLE_FORMATS:
        return f"format: {_shown(data.get('format'))}; allowed: an anchorcov results format"
    if data["format"] == FORMAT:
        problem = seal_problem(data, MANIFEST_CHECKSUM)
        if problem is not None:
            return problem
    for key in ("package_version", "created", "updated"):
        if not isinstance(data.get(key, ""), str):
            return f"{key}: must be text"
    scenarios = data.get("scenarios")
    if not isinstance(scenarios, dict):
        return "scenarios: must be a table of scenarios"
    for name, entry in scenarios.items():
        problem = _entry_problem(name, entry)
        if problem is not None:
            return problem
    runs = data.get("runs", [])
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
        return "runs: must be a list of runs"
    return None


# --- per-step table -------------------------------------------------------------------------------


def step_columns(result: RunResult) -> dict[str, np.ndarray]:
    """The per-state columns of one run, ``t = 0 … T`` (list columns as ``(T+1, N)`` arrays):
    :func:`anchorcov.sim.result_views.state_columns`, which defines them (docs/results.md)."""
    return state_columns(result)


def steps_table(columns: Mapping[str, np.ndarray]) -> pa.Table:
    """Arrow table of :data:`STEP_SCHEMA` from :func:`step_columns` output."""
    import pyarrow as pa

    schema = _step_schema()
    arrays = []
    for f in schema:
        values = np.asarray(columns[f.name])
        if f.name in LIST_COLUMNS:
            rows, width = values.shape
            offsets = pa.array(np.arange(0, rows * width + 1, width, dtype=np.int32))
            flat = pa.array(values.reshape(-1).astype(np.float64), type=pa.float64())
            arrays.append(pa.ListArray.from_arrays(offsets, flat, type=f.type))
        else:
            arrays.append(pa.array(values, type=f.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def parquet_bytes(table: pa.Table) -> bytes:
    """The table as a Parquet file, written with fixed settings (deterministic bytes)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **_PARQUET_OPTIONS)
    return sink.getvalue().to_pybytes()


def read_steps(path: Path) -> pa.Table:
    """Read one task's per-step table."""
    import pyarrow.parquet as pq

    return pq.read_table(path)


# --- names ----------------------------------------------------------------------------------------


def task_stem(point: int, seed: int) -> str:
    """``p<point>-s<seed>``: the file name of a task without its suffix."""
    return f"p{int(point)}-s{int(seed)}"


def task_id(scenario: str, method: str, point: int, seed: int) -> str:
    """``<scenario>/<method>/p<point>-s<seed>``."""
    return f"{scenario}/{method}/{task_stem(point, seed)}"


def _check_name(name: str) -> None:
    if not _SAFE_NAME.fullmatch(name) or name == "manifest.json":
        raise ResultsError(
            f"scenario name {name!r} cannot name a results folder; allowed: letters, digits, "
            "'_', '.' and '-' (set `name` in the scenario file)"
        )


def _pairs(overrides: object) -> list[list[Any]]:
    """A sweep point's overrides as ``[[key, value], …]`` (JSON-ready)."""
    if isinstance(overrides, Mapping):
        return [[str(k), v] for k, v in overrides.items()]
    out: list[list[Any]] = []
    for item in overrides or ():  # type: ignore[attr-defined]
        if isinstance(item, str):
            key, _, value = item.partition("=")
            out.append([key, value])
        else:
            key, value = item
            out.append([".".join(key) if isinstance(key, list | tuple) else str(key), value])
    return out


@dataclass(frozen=True)
class PointInfo:
    """What the manifest and the summaries say about one sweep point."""

    index: int
    label: str
    overrides: list[list[Any]]
    hash: str

    @classmethod
    def of(cls, point: Any) -> PointInfo:
        """From a ``SweepPoint(index, overrides, label, scenario)``."""
        return cls(
            int(point.index),
            str(point.label),
            _pairs(point.overrides),
            scenario_hash(point.scenario),
        )

    def as_json(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "label": self.label,
            "overrides": self.overrides,
            "hash": self.hash,
        }


# --- the directory --------------------------------------------------------------------------------


class ResultsDir:
    """One results directory (``--out``): its manifest, task files and summary tables."""

    def __init__(self, root: Path | str) -> None:
        self.root = Path(root)

    @property
    def manifest_path(self) -> Path:
        return self.root / "manifest.json"

    def task_dir(self, scenario: str, method: str) -> Path:
        return self.root / scenario / "tasks" / method

    def task_paths(self, scenario: str, method: str, point: int, seed: int) -> tuple[Path, Path]:
        """``(parquet, json)`` of one task."""
        stem = self.task_dir(scenario, method) / task_stem(point, seed)
        return stem.with_suffix(".parquet"), stem.with_suffix(".json")

    def marker_names(self, scenario: str) -> list[tuple[str, int, int]]:
        """``(method, point, seed)`` of every file in ``scenario``'s task folders named like a
        task's marker (whatever it holds), sorted."""
        found = []
        for marker in (self.root / scenario / "tasks").glob("*/p*-s*.json"):
            named = _MARKER_NAME.fullmatch(marker.stem)
            if named is not None and _is_name(marker.parent.name):
                found.append((marker.parent.name, int(named["point"]), int(named["seed"])))
        return sorted(found)

    # -- manifest ----------------------------------------------------------------------------------

    def read_manifest(self) -> dict[str, Any] | None:
        """The manifest, checked (shape, and its checksum from format 2 on), or None when the
        directory has none yet. Raises :class:`ResultsFileError` (one line naming the file) for
        a manifest that cannot be read, is damaged or edited, or is of an unknown format."""
        path = self.manifest_path
        try:
            raw = read_regular(path, MAX_RESULT_BYTES)
        except FileNotFoundError:
            return None
        except NotADirectoryError:
            raise ResultsFileError(
                f"cannot use {self.root} as a results directory: a parent is a file; "
                "choose another --out DIR",
                path,
            ) from None
        except OSError as exc:
            raise ResultsFileError(
                f"cannot read {path}: {_os_problem(exc)}; choose another --out DIR", path
            ) from None
        data = parse_json(raw)
        version = data.get("format") if isinstance(data, dict) else None
        if _is_int(version) and version not in _READABLE_FORMATS:
            raise ResultsFileError(
                f"{path}: results format {_shown(version)}, which this anchorcov cannot read "
                f"(it reads formats {', '.join(map(str, _READABLE_FORMATS))}); "
                "choose another --out DIR",
                path,
            )
        problem = _manifest_problem(data)
        if problem is not None:
            raise ResultsFileError(
                f"{path} is damaged ({problem}); delete it and rerun the same sweep to rebuild "
                "it from the task files, or choose another --out DIR",
                path,
                damaged=True,
            )
        return data

    def recorded_entry(self, name: str) -> dict[str, Any] | None:
        """What the manifest records of scenario ``name`` (config, hash, methods, seeds,
        points), or None when it records nothing of it (or there is no manifest)."""
        manifest = self.read_manifest()
        entry = (manifest or {}).get("scenarios", {}).get(name)
        return entry if isinstance(entry, dict) else None

    def recorded_config(self, name: str) -> dict[str, Any] | None:
        """The base configuration recorded for scenario ``name``, if any."""
        entry = self.recorded_entry(name)
        return entry["config"] if entry is not None else None

    def check(self, base: Scenario) -> dict[str, Any] | None:
        """Refuse (ResultsError) a scenario this directory cannot take; return the manifest.

        The directory must be usable and must not hold results of a scenario of the same name
        made with another configuration: mixing them would make every table and figure
        meaningless.
        """
        _check_name(base.name)
        manifest = self.read_manifest()
        entry = (manifest or {}).get("scenarios", {}).get(base.name)
        digest = scenario_hash(base)
        if isinstance(entry, dict) and entry.get("hash") != digest:
            raise ResultsError(
                f"{self.root} holds results of scenario {base.name!r} made with another "
                f"configuration (hash {str(entry.get('hash'))[:12]}, now {digest[:12]}); "
                "use another --out DIR for this one, or rerun the original configuration"
            )
        return manifest

    def register(
        self,
        base: Scenario,
        points: Sequence[PointInfo],
        methods: Sequence[str],
        seeds: Iterable[int],
    ) -> None:
        """Create the directory (if needed) and record a sweep of ``base`` in the manifest.

        Refuses as :meth:`check` does. The same configuration with more seeds is fine: the
        recorded seeds grow.
        """
        manifest = self.check(base)
        now = timestamp()
        if manifest is None:
            manifest = {
                "format": FORMAT,
                "package_version": __version__,
                "created": now,
                "updated": now,
                "scenarios": {},
                "runs": [],
            }
        digest = scenario_hash(base)
        scenarios = manifest.setdefault("scenarios", {})
        old = scenarios.get(base.name)
        known = set(old.get("seeds", ())) if old else set()
        scenarios[base.name] = {
            "config": scenario_to_dict(base),
            "hash": digest,
            "methods": list(methods),
            "seeds": sorted(known | {int(s) for s in seeds}),
            "points": [p.as_json() for p in points],
        }
        manifest["package_version"] = __version__
        manifest["updated"] = now
        self.write_manifest(manifest)

    def record_run(
        self,
        name: str,
        started: str,
        tasks_run: int,
        tasks_skipped: int,
        status: str = "complete",
    ) -> None:
        """Append one sweep's start and end to the manifest's ``runs``.

        ``status`` is ``"complete"``, ``"interrupted"`` (Ctrl-C) or ``"failed"``.
        """
        manifest = self.read_manifest()
        if manifest is None:
            return
        now = timestamp()
        manifest.setdefault("runs", []).append(
            {
                "scenario": name,
                "started": started,
                "finished": now,
                "tasks_run": int(tasks_run),
                "tasks_skipped": int(tasks_skipped),
                "status": status,
            }
        )
        manifest["updated"] = now
        self.write_manifest(manifest)

    def write_manifest(self, manifest: Mapping[str, Any]) -> None:
        """Write ``manifest`` in this format, sealed with its checksum (its last key)."""
        self._mkdir(self.root)
        body = {**manifest, "format": FORMAT}
        self._write(self.manifest_path, _json_bytes(sealed(body, MANIFEST_CHECKSUM)))

    # -- tasks -------------------------------------------------------------------------------------

    def prepare(self, scenario: str, methods: Iterable[str]) -> None:
        """Create the task folders and remove temporary files an earlier crash left behind.

        Refuses (ResultsError) a folder inside the directory that is a symbolic link: a sweep
        would write through it into whatever it points at (another results directory's tasks,
        say) and recompute, that is overwrite, what it finds there."""
        for method in methods:
            folder = self.task_dir(scenario, method)
            for inside in (self.root / scenario, folder.parent, folder):
                if inside.is_symlink():
                    raise ResultsError(
                        f"{inside} is a symbolic link; a sweep writes only inside its results "
                        "directory: replace the link with a folder, or choose another --out DIR"
                    )
            self._mkdir(folder)
            for stale in folder.glob(f"{_TMP_PREFIX}*"):
                with contextlib.suppress(OSError):
                    stale.unlink()

    def write_task(
        self,
        scenario: str,
        method: str,
        point: int,
        seed: int,
        table: pa.Table,
        summary: Mapping[str, Any],
    ) -> None:
        """Write a task's per-step table, then its marker (the sign that it is finished): the
        summary, the parquet's size and SHA-256, sealed with the marker's own checksum."""
        table_path, marker = self.task_paths(scenario, method, point, seed)
        self._mkdir(table_path.parent)
        # A stale marker must not vouch for a table that is about to be replaced.
        self._unlink(marker)
        data = parquet_bytes(table)
        body = {
            **{k: v for k, v in summary.items() if k not in MARKER_KEYS},
            "results_format": FORMAT,
            "parquet_size": len(data),
            "parquet_sha256": hashlib.sha256(data).hexdigest(),
        }
        self._write(table_path, data)
        self._write(marker, _json_bytes(sealed(body, MARKER_CHECKSUM)))

    def write_summary_csv(self, scenario: str, rows: Sequence[Mapping[str, Any]]) -> Path:
        """Write ``OUT/<scenario>/summary.csv`` from the verified tasks' summaries ``rows``
        (in the order of :func:`anchorcov.experiments.verify.check_recorded`)."""
        path = self.root / scenario / "summary.csv"
        self._mkdir(path.parent)
        self._write(path, summary_csv_bytes(rows))
        return path

    # -- guarded file system calls -----------------------------------------------------------------

    def _mkdir(self, folder: Path) -> None:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ResultsError(
                f"cannot create {folder}: {_os_problem(exc)}; choose another --out DIR"
            ) from None

    def _write(self, path: Path, data: bytes) -> None:
        try:
            atomic_write_bytes(path, data)
        except OSError as exc:
            raise ResultsError(
                f"cannot write {path}: {_os_problem(exc)}; free space or choose another --out DIR"
            ) from None

    def _unlink(self, path: Path) -> None:
        try:
            path.unlink(missing_ok=True)
        except OSError as exc:
            raise ResultsError(f"cannot remove {path}: {_os_problem(exc)}") from None


def summary_csv_bytes(rows: Sequence[Mapping[str, Any]]) -> bytes:
    """The text of a ``summary.csv``: one row per summary, the lead columns first, then the
    summaries' own keys in the order they are written, ``overrides``, ``config_hash`` and
    ``wall_s`` last; a marker's integrity keys are no part of it."""
    keys: dict[str, None] = dict.fromkeys(_CSV_LEAD)
    for row in rows:
        keys.update(dict.fromkeys(k for k in row if k not in _CSV_TAIL and k not in MARKER_KEYS))
    keys.update(dict.fromkeys(_CSV_TAIL))
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(keys)
    for row in rows:
        writer.writerow([_csv_cell(row.get(k)) for k in keys])
    return text.getvalue().encode("utf-8")


def _csv_cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple | dict):
        return json.dumps(value, separators=(",", ":"))
    return value
