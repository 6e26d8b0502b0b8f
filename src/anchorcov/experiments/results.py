"""Results on disk: one directory holds every task of every sweep written into it.

Layout (other code reads it; the names are the contract)::

    OUT/manifest.json
    OUT/<scenario>/tasks/<method>/p<point>-s<seed>.parquet   per-step rows of one task
    OUT/<scenario>/tasks/<method>/p<point>-s<seed>.json      the task's summary; written LAST
    OUT/<scenario>/summary.csv                               one row per finished task

A task is *finished* when its ``.json`` exists (next to its ``.parquet``). Every file is written
atomically (temporary file in the same directory, flush, fsync, ``os.replace``) and the ``.json``
only after the ``.parquet`` is in place, so a crash or a full disk never leaves a task that looks
finished; a ``.parquet`` without its ``.json`` is simply recomputed. Parquet files are written
with fixed settings and no timestamps, so the same task gives byte-identical files; the summary's
``wall_s`` is the only field that changes from run to run.

``manifest.json`` records, per scenario, the base configuration and its hash (a results directory
never mixes configurations), the methods, the seeds run so far, the sweep points and the start
and end of every sweep.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .. import __version__
from ..sim.engine import RunResult
from .config import Scenario, scenario_hash, scenario_to_dict

__all__ = [
    "FORMAT",
    "METHOD_ORDER",
    "STEP_SCHEMA",
    "PointInfo",
    "ResultsDir",
    "ResultsError",
    "atomic_write_bytes",
    "parquet_bytes",
    "read_steps",
    "step_columns",
    "steps_table",
    "task_id",
    "task_stem",
    "timestamp",
]

FORMAT = 1
# Rows of summary.csv and listings follow the paper's order of methods.
METHOD_ORDER = ("cvt", "aoc", "aoc-nc")
_TMP_PREFIX = ".tmp-"

_LIST = pa.list_(pa.float64())
STEP_SCHEMA = pa.schema(
    [
        ("step", pa.int64()),
        ("time", pa.float64()),
        ("cost", pa.float64()),
        ("optimal", pa.float64()),
        ("regret", pa.float64()),
        ("cumulative_regret", pa.float64()),
        ("max_centroid_distance", pa.float64()),
        ("rounds", pa.int64()),
        ("radius_spread", pa.float64()),
        ("mean_radius", pa.float64()),
        ("anchor_x", pa.float64()),
        ("anchor_y", pa.float64()),
        ("x", _LIST),
        ("y", _LIST),
        ("radius", _LIST),
        ("angle", _LIST),
    ]
)
_LIST_COLUMNS = ("x", "y", "radius", "angle")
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


class ResultsError(Exception):
    """A results directory that cannot be used: unwritable, full, or made by another config.

    The message is one line and says what to do (usually: choose another ``--out``)."""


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


# --- per-step table -------------------------------------------------------------------------------


def step_columns(result: RunResult) -> dict[str, np.ndarray]:
    """The per-state columns of one run, ``t = 0 … T`` (list columns as ``(T+1, N)`` arrays).

    ``rounds``, ``radius``, ``angle``, ``radius_spread`` and ``mean_radius`` at state ``t ≥ 1``
    describe the step that led to it; at ``t = 0`` they describe the boundaries the robots start
    from: the proposals ``(r_i, θ_i)``, except for ``cvt`` whose robots start from (and keep) the
    nominal ``(r*, θ*)``, and 0 rounds.
    """
    n_states = result.cost.shape[0]
    n_robots = result.positions.shape[1]
    if result.method == "cvt":
        initial = np.tile(np.asarray(result.nominal_boundary, dtype=np.float64), (n_robots, 1))
    else:
        initial = np.asarray(result.proposals, dtype=np.float64)
    boundary = np.concatenate([initial[None], result.boundary], axis=0)
    radius, angle = boundary[:, :, 0], boundary[:, :, 1]
    step = np.arange(n_states, dtype=np.int64)
    return {
        "step": step,
        "time": step * float(result.dt),
        "cost": np.asarray(result.cost, dtype=np.float64),
        "optimal": np.asarray(result.optimal, dtype=np.float64),
        "regret": np.asarray(result.regret, dtype=np.float64),
        "cumulative_regret": np.asarray(result.cumulative_regret, dtype=np.float64),
        "max_centroid_distance": np.asarray(result.centroid_distance, dtype=np.float64).max(axis=1),
        "rounds": np.concatenate([[0], np.asarray(result.rounds)]).astype(np.int64),
        "radius_spread": np.ptp(radius, axis=1),
        "mean_radius": radius.mean(axis=1),
        "anchor_x": np.asarray(result.anchor[:, 0], dtype=np.float64),
        "anchor_y": np.asarray(result.anchor[:, 1], dtype=np.float64),
        "x": np.asarray(result.positions[:, :, 0], dtype=np.float64),
        "y": np.asarray(result.positions[:, :, 1], dtype=np.float64),
        "radius": np.ascontiguousarray(radius),
        "angle": np.ascontiguousarray(angle),
    }


def steps_table(columns: Mapping[str, np.ndarray]) -> pa.Table:
    """Arrow table of :data:`STEP_SCHEMA` from :func:`step_columns` output."""
    arrays = []
    for f in STEP_SCHEMA:
        values = np.asarray(columns[f.name])
        if f.name in _LIST_COLUMNS:
            rows, width = values.shape
            offsets = pa.array(np.arange(0, rows * width + 1, width, dtype=np.int32))
            flat = pa.array(values.reshape(-1).astype(np.float64), type=pa.float64())
            arrays.append(pa.ListArray.from_arrays(offsets, flat, type=f.type))
        else:
            arrays.append(pa.array(values, type=f.type))
    return pa.Table.from_arrays(arrays, schema=STEP_SCHEMA)


def parquet_bytes(table: pa.Table) -> bytes:
    """The table as a Parquet file, written with fixed settings (deterministic bytes)."""
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **_PARQUET_OPTIONS)
    return sink.getvalue().to_pybytes()


def read_steps(path: Path) -> pa.Table:
    """Read one task's per-step table."""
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

    def is_finished(self, scenario: str, method: str, point: int, seed: int) -> bool:
        """True when the task's summary marker and its per-step table are both in place."""
        table, marker = self.task_paths(scenario, method, point, seed)
        return marker.is_file() and table.is_file()

    # -- manifest ----------------------------------------------------------------------------------

    def read_manifest(self) -> dict[str, Any] | None:
        """The manifest, or None when the directory has none yet."""
        try:
            raw = self.manifest_path.read_bytes()
        except FileNotFoundError:
            return None
        except NotADirectoryError:
            raise ResultsError(
                f"cannot use {self.root} as a results directory: a parent is a file; "
                "choose another --out DIR"
            ) from None
        except OSError as exc:
            raise ResultsError(
                f"cannot read {self.manifest_path}: {_os_problem(exc)}; choose another --out DIR"
            ) from None
        try:
            data = json.loads(raw)
        except (UnicodeDecodeError, json.JSONDecodeError):
            data = None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            raise ResultsError(
                f"{self.manifest_path} is not an anchorcov results manifest (format {FORMAT}); "
                "choose another --out DIR"
            )
        return data

    def recorded_config(self, name: str) -> dict[str, Any] | None:
        """The base configuration recorded for scenario ``name``, if any."""
        manifest = self.read_manifest()
        entry = (manifest or {}).get("scenarios", {}).get(name)
        return entry.get("config") if isinstance(entry, dict) else None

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
        self._write_manifest(manifest)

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
        self._write_manifest(manifest)

    def _write_manifest(self, manifest: Mapping[str, Any]) -> None:
        self._mkdir(self.root)
        self._write(self.manifest_path, _json_bytes(manifest))

    # -- tasks -------------------------------------------------------------------------------------

    def prepare(self, scenario: str, methods: Iterable[str]) -> None:
        """Create the task folders and remove temporary files an earlier crash left behind."""
        for method in methods:
            folder = self.task_dir(scenario, method)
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
        """Write a task's per-step table, then its summary (the marker that it is finished)."""
        table_path, marker = self.task_paths(scenario, method, point, seed)
        self._mkdir(table_path.parent)
        # A stale marker must not vouch for a table that is about to be replaced.
        self._unlink(marker)
        self._write(table_path, parquet_bytes(table))
        self._write(marker, _json_bytes(dict(summary)))

    def summaries(self, scenario: str) -> list[dict[str, Any]]:
        """Summaries of every finished task of ``scenario``, in (point, method, seed) order."""
        tasks = self.root / scenario / "tasks"
        rows = []
        for marker in sorted(tasks.glob("*/p*-s*.json")):
            if not marker.with_suffix(".parquet").is_file():
                continue
            try:
                rows.append(json.loads(marker.read_bytes()))
            except OSError as exc:
                raise ResultsError(f"cannot read {marker}: {_os_problem(exc)}") from None
            except (UnicodeDecodeError, json.JSONDecodeError):
                raise ResultsError(
                    f"{marker} is not a task summary (edited by hand?); delete it to recompute"
                ) from None

        def order(row: Mapping[str, Any]) -> tuple[int, int, str, int]:
            method = str(row.get("method", ""))
            rank = METHOD_ORDER.index(method) if method in METHOD_ORDER else len(METHOD_ORDER)
            return int(row.get("point", 0)), rank, method, int(row.get("seed", 0))

        return sorted(rows, key=order)

    def write_summary_csv(self, scenario: str) -> Path:
        """Rebuild ``OUT/<scenario>/summary.csv`` from the finished tasks on disk."""
        rows = self.summaries(scenario)
        keys: dict[str, None] = dict.fromkeys(_CSV_LEAD)
        for row in rows:
            keys.update(dict.fromkeys(k for k in row if k not in _CSV_TAIL))
        keys.update(dict.fromkeys(_CSV_TAIL))
        text = io.StringIO()
        writer = csv.writer(text, lineterminator="\n")
        writer.writerow(keys)
        for row in rows:
            writer.writerow([_csv_cell(row.get(k)) for k in keys])
        path = self.root / scenario / "summary.csv"
        self._mkdir(path.parent)
        self._write(path, text.getvalue().encode("utf-8"))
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


def _csv_cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple | dict):
        return json.dumps(value, separators=(",", ":"))
    return value
