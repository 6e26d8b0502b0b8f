"""``anchorcov export``: one task of a results directory as MCAP (docs/export.md).

A tiny sweep (``small`` cut to 4 steps: two methods, its two sweep points, two seeds) is written
once per module; the exported files are read back with the ``mcap`` reader and their protobuf
messages decoded from the schemas stored in the file (``mcap_protobuf``'s decoder, not the
classes that wrote them). Poses, frames and metrics must equal the parquet rows; the cells are
checked against the Voronoi property and the coverage cost H(t) (eq. (2)) the sweep stored,
by an independent polygon moment; the squares against each robot's stored ``(r_i, θ_i)``.
"""

from __future__ import annotations

import io
import json
import math
import os
import shutil
import subprocess
import sys
from collections import Counter, defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from anchorcov.experiments import load_scenario
from anchorcov.experiments.reading import load_results
from anchorcov.experiments.results import ResultsDir, ResultsFileError
from anchorcov.experiments.tasks import run_sweeps

Cli = Callable[..., subprocess.CompletedProcess[str]]

STEPS = 4
STATES = STEPS + 1
ROBOTS = 4  # the small scenario's team
SCHEMAS = {
    "/tf": ("foxglove.FrameTransforms", "protobuf", "protobuf"),
    "/robots": ("foxglove.PosesInFrame", "protobuf", "protobuf"),
    "/anchor": ("foxglove.PoseInFrame", "protobuf", "protobuf"),
    "/workspace": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/cells": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/squares": ("foxglove.SceneUpdate", "protobuf", "protobuf"),
    "/metrics": ("anchorcov.Metrics", "jsonschema", "json"),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``small``, 4 steps, no restarts, cvt and aoc, seeds 0 and 1, at both of its sweep points
    (p0: the nominal workspace, p1: the agreed one): 8 tasks."""
    scenario = load_scenario(
        "small", [f"steps={STEPS}", "metrics.restarts=0", "trials=2", 'methods=["cvt", "aoc"]']
    )
    out = tmp_path_factory.mktemp("results") / "out"
    run_sweeps([scenario], out, jobs=1)
    return out


def _table(results: Path, method: str, point: int, seed: int) -> dict[str, Any]:
    path = results / "small" / "tasks" / method / f"p{point}-s{seed}.parquet"
    return pq.read_table(path).to_pydict()


def _read(path: Path) -> dict[str, Any]:
    """Everything the file holds, read back with the mcap reader (chunk CRCs checked):
    schemas and channels by topic, decoded messages by topic, the summary and the metadata."""
    data = path.read_bytes()
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    decoders = DecoderFactory()
    messages: dict[str, list[tuple[Any, Any]]] = defaultdict(list)
    schemas: dict[str, tuple[str, str, str]] = {}
    for schema, channel, message in reader.iter_messages(log_time_order=False):
        assert schema is not None
        schemas[channel.topic] = (schema.name, schema.encoding, channel.message_encoding)
        if channel.message_encoding == "json":
            decoded = json.loads(message.data)
        else:
            decode = decoders.decoder_for(channel.message_encoding, schema)
            assert decode is not None
            decoded = decode(message.data)
        messages[channel.topic].append((message, decoded))
    summary = reader.get_summary()
    assert summary is not None
    return {
        "bytes": data,
        "header": reader.get_header(),
        "schemas": schemas,
        "json_schemas": {s.name: s.data for s in summary.schemas.values()},
        "messages": messages,
        "summary": summary,
        "metadata": {m.name: m.metadata for m in reader.iter_metadata()},
    }


def _export(cli: Cli, results: Path, out: Path, *args: str) -> dict[str, Any]:
    done = cli("export", str(results), *args, "-o", str(out))
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"{out}\n"
    return _read(out)


def _stamp_ns(stamp: Any) -> int:
    return stamp.seconds * 1_000_000_000 + stamp.nanos


def _polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _polar_moment(poly: np.ndarray, about: np.ndarray) -> float:
    """∫_V ‖q − p‖² dq over a counter-clockwise polygon: the sum over its edges (a, b),
    relative to p, of the triangles (p, a, b), each (a×b)/12 · (‖a‖² + a·b + ‖b‖²)."""
    a = poly - about
    b = np.roll(a, -1, axis=0)
    cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return float(np.sum(cross / 12.0 * (np.sum(a * a, 1) + np.sum(a * b, 1) + np.sum(b * b, 1))))


def _points(line: Any) -> np.ndarray:
    return np.array([[p.x, p.y] for p in line.points])


def test_the_file_reads_back_with_foxglove_schemas_and_the_stored_run(
    cli_here: Cli, results: Path, tmp_path: Path
) -> None:
    """aoc at sweep point 1 (the agreed workspace), seed 1: schemas, topics, counts, and every
    message against the parquet rows."""
    got = _export(
        cli_here, results, tmp_path / "run.mcap", "small", "--method", "aoc", "--point", "1",
        "--seed", "1",
    )  # fmt: skip
    row = _table(results, "aoc", 1, 1)
    task = load_results(results).scenarios["small"].task("aoc", 1, 1)
    assert task is not None
    assert got["schemas"] == SCHEMAS
    assert got["header"].library.startswith("anchorcov ")
    counts = Counter(
        {
            got["summary"].channels[c].topic: n
            for c, n in got["summary"].statistics.channel_message_counts.items()
        }
    )
    assert counts == dict.fromkeys(SCHEMAS, STATES)
    assert got["metadata"]["anchorcov"]["task_id"] == "small/aoc/p1-s1"
    assert got["metadata"]["anchorcov"]["headings"] == "recorded"
    assert got["metadata"]["anchorcov"]["square_centres"] == "recorded"

    times = [round(t * 1e9) for t in row["time"]]
    for topic, records in got["messages"].items():
        assert [m.log_time for m, _ in records] == times, topic
        assert [m.publish_time for m, _ in records] == times, topic
        assert [m.sequence for m, _ in records] == list(range(STATES)), topic

    # What Foxglove's JSON Schema reader takes: an object of number and integer fields.
    schema = json.loads(got["json_schemas"]["anchorcov.Metrics"])
    assert schema["type"] == "object"
    assert {p["type"] for p in schema["properties"].values()} <= {"number", "integer"}
    for k, (_, metrics) in enumerate(got["messages"]["/metrics"]):
        assert set(metrics) <= set(schema["properties"])
        for name in ("cost", "regret", "optimal", "cumulative_regret", "time", "step"):
            assert metrics[name] == row[name][k], name
        assert isinstance(metrics["step"], int)

    agreed = task.summary["target_radius"]  # what exact consensus reaches: the agreed r
    for k in range(STATES):
        xy = np.column_stack([row["x"][k], row["y"][k]])
        anchor = np.array([row["anchor_x"][k], row["anchor_y"][k]])
        _, poses = got["messages"]["/robots"][k]
        assert poses.frame_id == "world" and _stamp_ns(poses.timestamp) == times[k]
        assert [(p.position.x, p.position.y, p.position.z) for p in poses.poses] == [
            (x, y, 0.0) for x, y in xy
        ]
        # A turn about z by the recorded heading (test_headings_and_centres_come_from_…).
        assert all(p.orientation.x == 0 and p.orientation.y == 0 for p in poses.poses)
        _, tf = got["messages"]["/tf"][k]
        frames = {t.child_frame_id: t for t in tf.transforms}
        assert sorted(frames) == sorted([*(f"robot_{i}" for i in range(ROBOTS)), "anchor"])
        assert all(t.parent_frame_id == "world" for t in tf.transforms)
        for i in range(ROBOTS):
            t = frames[f"robot_{i}"]
            assert (t.translation.x, t.translation.y) == tuple(xy[i])
        assert (frames["anchor"].translation.x, frames["anchor"].translation.y) == tuple(anchor)
        _, pose = got["messages"]["/anchor"][k]
        assert (pose.pose.position.x, pose.pose.position.y) == tuple(anchor)

        _, scene = got["messages"]["/workspace"][k]
        entities = {e.id: e for e in scene.entities}
        assert sorted(entities) == ["anchor", "workspace"]
        q = _points(entities["workspace"].lines[0])
        np.testing.assert_allclose(q.mean(axis=0), anchor, atol=1e-12)
        np.testing.assert_allclose(np.ptp(q, axis=0), [2 * agreed] * 2, rtol=1e-12)

        _, cells = got["messages"]["/cells"][k]
        assert [e.id for e in cells.entities] == [f"cell_{i}" for i in range(ROBOTS)]
        polygons = [_points(e.lines[0]) for e in cells.entities]
        # A partition of Q into the robots' Voronoi cells: every vertex in Q and no nearer to
        # another robot; the areas add up to Q's; and H(t) = Σ ½ ∫_{V_i} ‖q − p_i‖² (φ = 1).
        assert sum(_polygon_area(c) for c in polygons) == pytest.approx(4 * agreed**2, rel=1e-12)
        for i, cell in enumerate(polygons):
            assert np.all(np.abs(cell - anchor) <= agreed * (1 + 1e-12))
            d = np.linalg.norm(cell[:, None, :] - xy[None, :, :], axis=-1)
            assert np.all(d[:, i] <= d.min(axis=1) + 1e-9)
        cost = sum(0.5 * _polar_moment(c, xy[i]) for i, c in enumerate(polygons))
        assert cost == pytest.approx(row["cost"][k], rel=1e-9)

        _, squares = got["messages"]["/squares"][k]
        assert [e.id for e in squares.entities] == [f"square_{i}" for i in range(ROBOTS)]
        for i, e in enumerate(squares.entities):
            corners = _points(e.lines[0])
            r, theta = row["radius"][k][i], row["angle"][k][i]
            centre = (row["centre_x"][k][i], row["centre_y"][k][i])
            np.testing.assert_allclose(corners.mean(axis=0), centre, atol=1e-12)
            edge = corners[1] - corners[0]
            assert np.hypot(*edge) == pytest.approx(2 * r, rel=1e-12)
            assert math.atan2(edge[1], edge[0]) == pytest.approx(theta, abs=1e-12)


def test_the_same_task_gives_the_same_bytes(cli_here: Cli, results: Path, tmp_path: Path) -> None:
    """Twice, and from a copy of the directory elsewhere: no path or wall-clock time inside."""
    copy = tmp_path / "elsewhere"
    shutil.copytree(results, copy)
    args = ("small", "--method", "cvt")
    first = _export(cli_here, results, tmp_path / "a.mcap", *args)["bytes"]
    second = _export(cli_here, results, tmp_path / "b.mcap", *args)["bytes"]
    third = _export(cli_here, copy, tmp_path / "c.mcap", *args)["bytes"]
    assert first == second == third
    other = _export(cli_here, results, tmp_path / "d.mcap", *args, "--seed", "1")["bytes"]
    assert other != first


def _turns_and_middles(got: dict[str, Any], k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """State ``k`` of an export: the robots' pose quaternions (x, y, z, w), their frames'
    rotations (z, w) and the middle of each robot's square."""
    _, poses = got["messages"]["/robots"][k]
    q = [(p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w) for p in poses.poses]
    _, tf = got["messages"]["/tf"][k]
    frames = {f.child_frame_id: f.rotation for f in tf.transforms}
    r = [(frames[f"robot_{j}"].z, frames[f"robot_{j}"].w) for j in range(ROBOTS)]
    _, squares = got["messages"]["/squares"][k]
    middles = [_points(e.lines[0]).mean(axis=0) for e in squares.entities]
    return np.array(q), np.array(r), np.array(middles)


def test_headings_and_centres_come_from_the_table_or_fall_back(
    cli_here: Cli, results: Path, tmp_path: Path
) -> None:
    """Poses and frames turn by the recorded ψ_i and squares sit at the recorded centres
    (docs/results.md: ``heading``, ``centre_x``, ``centre_y``); a table written before those
    columns (dropped here, through the results writer, so that it verifies) is exported with
    heading 0 and the true anchor as every centre, and says so."""
    got = _export(cli_here, results, tmp_path / "h.mcap", "small", "--method", "aoc")
    task = load_results(results).scenarios["small"].task("aoc", 0, 0)
    assert task is not None
    table = pq.read_table(task.table)
    heading = np.array(table["heading"].to_pylist())
    centres = np.stack(
        [np.array(table["centre_x"].to_pylist()), np.array(table["centre_y"].to_pylist())], -1
    )
    assert np.ptp(heading) > 0 and np.ptp(centres[..., 0]) > 0  # something to tell apart
    for k in range(STATES):
        half = heading[k] / 2
        quaternions = np.column_stack([np.zeros((ROBOTS, 2)), np.sin(half), np.cos(half)])
        q, r, middles = _turns_and_middles(got, k)
        np.testing.assert_allclose(q, quaternions, atol=1e-15)
        np.testing.assert_allclose(r, quaternions[:, 2:], atol=1e-15)
        np.testing.assert_allclose(middles, centres[k], atol=1e-12)

    copy = tmp_path / "old"
    shutil.copytree(results, copy)
    old = table.drop_columns(["heading", "centre_x", "centre_y"])
    ResultsDir(copy).write_task("small", "aoc", 0, 0, old, task.summary)
    done = cli_here("export", str(copy), "small", "--method", "aoc", "-o", str(tmp_path / "o.mcap"))
    assert done.returncode == 0, done.stderr
    assert len(done.stderr.splitlines()) == 1 and "heading" in done.stderr, done.stderr
    got = _read(tmp_path / "o.mcap")
    assert got["metadata"]["anchorcov"]["headings"] == "not recorded: heading 0"
    assert got["metadata"]["anchorcov"]["square_centres"] == "not recorded: the true anchor"
    anchor = np.column_stack([table["anchor_x"].to_numpy(), table["anchor_y"].to_numpy()])
    for k in range(STATES):
        q, _, middles = _turns_and_middles(got, k)
        np.testing.assert_allclose(q, np.tile([0.0, 0.0, 0.0, 1.0], (ROBOTS, 1)), atol=0)
        np.testing.assert_allclose(middles, np.tile(anchor[k], (ROBOTS, 1)), atol=1e-12)


def _damaged(results: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "damaged"
    shutil.copytree(results, copy)
    path = copy / "small" / "tasks" / "cvt" / "p0-s1.parquet"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    return copy


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("{missing}",), "no manifest.json"),
        (("{results}", "nosuch"), "holds no finished task of scenario 'nosuch'; allowed: small"),
        (("{results}",), "--method: small has tasks of 2 methods; name one: cvt, aoc"),
        (("{results}", "--method", "aoc-nc"), "no finished task of method 'aoc-nc'; allowed: cvt"),
        (("{results}", "--method", "aoc", "--point", "2"), "at sweep point 2; allowed: 0, 1"),
        (
            ("{results}", "--method", "aoc", "--seed", "5"),
            "of seed 5 at sweep point 0; allowed: 0, 1",
        ),
        (("{results}", "--method", "aoc", "--seed", "-1"), "--seed: must be an integer in [0,"),
        (("{damaged}", "--method", "aoc"), "p0-s1.parquet: "),
        (("{results}", "--method", "aoc", "-o", "{tmp}/run.bag"), "must end in .mcap"),
        (("{results}", "--method", "aoc", "-o", "{tmp}/dir.mcap"), "is a directory"),
        (("{results}", "--method", "aoc", "-o", "{tmp}/no/run.mcap"), "-o: no directory"),
        (("{results}", "--method", "aoc", "-o", "{tmp}/file/run.mcap"), "-o: no directory"),
    ],
)
def test_refusals_are_one_line_and_write_nothing(
    cli_here: Cli, results: Path, tmp_path: Path, args: tuple[str, ...], words: str
) -> None:
    (tmp_path / "dir.mcap").mkdir()
    (tmp_path / "file").write_text("a file, not a directory")
    names = {"results": results, "missing": tmp_path / "missing", "tmp": tmp_path}
    if any("{damaged}" in a for a in args):
        names["damaged"] = _damaged(results, tmp_path)
    argv = [a.format(**names) for a in args]
    if "-o" not in argv:
        argv += ["-o", str(tmp_path / "run.mcap")]
    before = sorted(p.name for p in tmp_path.iterdir())
    done = cli_here("export", *argv)
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.startswith("anchorcov: error: ") and done.stderr.count("\n") == 1
    assert words in done.stderr, done.stderr
    assert "Traceback" not in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_a_damaged_task_is_refused_as_the_report_refuses_it(
    cli_here: Cli, results: Path, tmp_path: Path
) -> None:
    """Another task than the one asked for is damaged: refused all the same, with the line
    the figures and the report print (their reader's, load_results)."""
    damaged = _damaged(results, tmp_path)
    with pytest.raises(ResultsFileError) as refused:
        load_results(damaged)
    done = cli_here("export", str(damaged), "--method", "aoc", "-o", str(tmp_path / "a.mcap"))
    assert done.returncode == 2
    assert done.stderr == f"anchorcov: error: {refused.value}\n"
    assert "rerun the same sweep" in done.stderr


def test_a_failed_write_leaves_the_old_file_and_no_partial_one(
    cli_here: Cli, results: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"an older export")

    def full(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    done = cli_here("export", str(results), "--method", "aoc", "-o", str(out))
    assert done.returncode == 2
    assert done.stderr == f"anchorcov: error: -o: cannot write {out}: No space left on device\n"
    assert out.read_bytes() == b"an older export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


@pytest.mark.parametrize(
    "module",
    [
        "mcap.writer",
        "zstandard",
        "mcap_protobuf.schema",
        "foxglove_schemas_protobuf.SceneUpdate_pb2",
    ],
)
def test_a_missing_extra_names_the_install_command(
    cli_here: Cli, results: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, module: str
) -> None:
    monkeypatch.setitem(sys.modules, module, None)  # `import` of it now raises ImportError
    done = cli_here("export", str(results), "--method", "aoc", "-o", str(tmp_path / "a.mcap"))
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == (
        f"anchorcov: error: export: writing MCAP needs the mcap extra ({module} is not "
        "installed); pip install 'anchorcov[mcap]'\n"
    )
    assert list(tmp_path.iterdir()) == []


def test_a_refusal_in_a_process_of_its_own_loads_nothing_of_the_extra(tmp_path: Path) -> None:
    """What only a fresh process shows: ``python -m anchorcov export`` on a directory that is
    no results directory exits 2 with its one line, having imported neither the mcap extra's
    packages nor matplotlib (printed at exit, the only output on stdout)."""
    heavy = ("mcap", "mcap_protobuf", "foxglove_schemas_protobuf", "zstandard", "matplotlib")
    argv = ["anchorcov", "export", str(tmp_path), "-o", str(tmp_path / "a.mcap")]
    code = (
        "import atexit, runpy, sys\n"
        f"heavy = {heavy!r}\n"
        "loaded = lambda: sorted(m for m in sys.modules if m.split('.')[0] in heavy)\n"
        "atexit.register(lambda: print(loaded()))\n"
        f"sys.argv = {argv!r}\n"
        "runpy.run_module('anchorcov', run_name='__main__', alter_sys=True)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 2
    assert done.stderr == (
        f"anchorcov: error: {tmp_path}: no manifest.json; allowed: a directory written by "
        "`anchorcov sweep`\n"
    )
    assert done.stdout == "[]\n"
    assert list(tmp_path.iterdir()) == []
