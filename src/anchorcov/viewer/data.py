"""What the viewer page shows, as data: one run's per-state arrays and the set-up to draw them.

A *track* is one run (a results task, or the live run of ``launch --view``): its set-up
(:func:`run_setup`: the robots, the graph and its range, ``max_age``, ``radius_min``, the
world's nominal workspace ``(r*, θ*)`` of that seed, the density raster, the extent to draw,
and what the page must say it cannot know) and its per-state columns, the rows of a task's
parquet file (docs/results.md). A static page carries every track's columns as one
gzip-compressed, base64 blob of little-endian float64 (exact: the page draws the very numbers
of the files); the live page receives rows over its websocket instead (:func:`live_row`). The
page's script (``viewer.js``) draws everything from these; nothing here is drawn.
"""

from __future__ import annotations

import base64
import gzip
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    from ..experiments.config import Scenario
    from ..experiments.reading import FinishedTask

__all__ = [
    "FORMAT",
    "OPTIONAL_ROBOT_COLUMNS",
    "ROBOT_COLUMNS",
    "SCALAR_COLUMNS",
    "encode_columns",
    "live_data",
    "live_row",
    "method_styles",
    "page_path_default",
    "read_task_columns",
    "run_setup",
    "task_track",
]

#: The page data's format (``viewer.js`` checks it).
FORMAT = 1
#: The per-state columns a track carries (a task parquet's names, docs/results.md).
SCALAR_COLUMNS = ("step", "time", "cost", "optimal", "regret", "anchor_x", "anchor_y", "rounds")
ROBOT_COLUMNS = ("x", "y", "radius", "angle")
#: Per-robot columns of newer results: each robot's heading, and the world-frame centre of the
#: workspace it used. Older files lack them; the page then draws every square about the true
#: anchor and says so.
OPTIONAL_ROBOT_COLUMNS = ("heading", "centre_x", "centre_y")
#: Density shading: a raster of this many cells a side over the drawn extent, and at most this
#: many rasters over a run whose density moves (the page shows the one nearest in time).
RASTER_CELLS = 64
MAX_DENSITY_FRAMES = 40
#: Margin around what a run visits, as a fraction of its extent.
_MARGIN = 0.08


def method_styles(methods: Sequence[str]) -> dict[str, dict[str, str]]:
    """The figures' colour and label of each method (:mod:`anchorcov._method_styles`), so that
    a method looks the same in the viewer as in the report."""
    from .._method_styles import method_color, method_label

    return {m: {"color": method_color(m), "label": method_label(m)} for m in methods}


# -- reading ---------------------------------------------------------------------------------------


def _list_column(table: pa.Table, name: str) -> np.ndarray:
    """A list column of one entry per robot as a ``(states, N)`` float64 array."""
    column = table.column(name).combine_chunks()
    rows = len(column)
    values = column.flatten().to_numpy(zero_copy_only=False).astype(np.float64, copy=False)
    return values.reshape(rows, -1) if rows else values.reshape(0, 0)


def read_task_columns(task: FinishedTask) -> dict[str, np.ndarray]:
    """A finished task's per-state columns: the scalar columns of ``task.series``
    (:mod:`anchorcov.experiments.reading`) and the per-robot list columns as ``(T+1, N)``,
    the optional ones (:data:`OPTIONAL_ROBOT_COLUMNS`) only where the file has them."""
    series = task.series
    names = set(pq.read_schema(task.table).names)
    wanted = [c for c in (*ROBOT_COLUMNS, *OPTIONAL_ROBOT_COLUMNS) if c in names]
    table = pq.read_table(task.table, columns=wanted)
    columns: dict[str, np.ndarray] = {c: series[c] for c in SCALAR_COLUMNS if c in series}
    columns.update({c: _list_column(table, c) for c in wanted})
    return columns


# -- the set-up of a run ---------------------------------------------------------------------------


def _extent(
    columns: Mapping[str, np.ndarray], radius: float, angle: float, radius_min: float
) -> list[float]:
    """``[xmin, xmax, ymin, ymax]``: every true position, the nominal workspace at every anchor
    position of the run and every robot's workspace square at every step (the rows from 1 on,
    which the frames draw; centred on the recorded centres, else the true anchor), with a
    margin."""
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * radius
    c, s = math.cos(angle), math.sin(angle)
    corners = corners @ np.array([[c, -s], [s, c]]).T
    anchor = np.column_stack([columns["anchor_x"], columns["anchor_y"]])
    xs = [np.ravel(columns["x"]), (anchor[:, None, 0] + corners[None, :, 0]).ravel()]
    ys = [np.ravel(columns["y"]), (anchor[:, None, 1] + corners[None, :, 1]).ravel()]
    if "radius" in columns and columns["radius"].shape[0] > 1:
        half = np.maximum(columns["radius"][1:], radius_min)
        theta = columns["angle"][1:]
        reach = half * (np.abs(np.cos(theta)) + np.abs(np.sin(theta)))
        if "centre_x" in columns and "centre_y" in columns:
            cx, cy = columns["centre_x"][1:], columns["centre_y"][1:]
        else:
            cx, cy = anchor[:-1, 0, None], anchor[:-1, 1, None]
        xs += [np.ravel(cx - reach), np.ravel(cx + reach)]
        ys += [np.ravel(cy - reach), np.ravel(cy + reach)]
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    x, y = x[np.isfinite(x)], y[np.isfinite(y)]
    x0, x1, y0, y1 = float(x.min()), float(x.max()), float(y.min()), float(y.max())
    pad = _MARGIN * max(x1 - x0, y1 - y0, 1e-9)
    return [x0 - pad, x1 + pad, y0 - pad, y1 + pad]


def _density_raster(scenario: Scenario, extent: Sequence[float], times: np.ndarray) -> dict:
    """The density to shade: ``{"kind": "uniform"}``, or rasters of φ over ``extent`` (cell
    centres, row 0 at y-min), one per frame time, scaled to the largest value of all frames
    and quantised to bytes (base64)."""
    from ..experiments.runner import build_density

    if scenario.density.kind == "uniform":
        return {"kind": "uniform"}
    density = build_density(scenario)
    if density.is_static:
        frame_times = np.array([0.0])
    else:
        stride = max(1, math.ceil(times.shape[0] / MAX_DENSITY_FRAMES))
        frame_times = np.asarray(times[::stride], dtype=np.float64)
    k = RASTER_CELLS
    x0, x1, y0, y1 = extent
    xs = x0 + (np.arange(k) + 0.5) * (x1 - x0) / k
    ys = y0 + (np.arange(k) + 0.5) * (y1 - y0) / k
    grid = np.stack(np.meshgrid(xs, ys), axis=-1)  # (k, k, 2), row 0 at y-min
    frames = np.stack([np.asarray(density.at(float(t)).value(grid)) for t in frame_times])
    top = float(np.max(frames)) if frames.size else 0.0
    scaled = frames / top if top > 0 and math.isfinite(top) else np.zeros_like(frames)
    quantised = np.clip(np.rint(scaled * 255.0), 0, 255).astype(np.uint8)
    return {
        "kind": scenario.density.kind,
        "cells": k,
        "times": frame_times.tolist(),
        "max": top,
        "frames": base64.b64encode(quantised.tobytes()).decode("ascii"),
    }


def run_setup(
    scenario: Scenario, method: str, seed: int, columns: Mapping[str, np.ndarray]
) -> dict[str, Any]:
    """Everything the page needs besides the columns to draw one run of ``scenario``: the world's
    nominal workspace of this seed (``metrics.workspace = "agreed"`` makes it the trial's
    weighted mean proposal, :func:`~anchorcov.experiments.runner.reference_boundary`), the graph
    the robots talked over, the gossip's ``max_age`` and the workspaces' ``radius_min`` (the
    own-frame view rebuilds what each robot knew from them), the extent to draw (from
    ``columns``: at least ``x``, ``y``, ``anchor_x``, ``anchor_y``), the density raster, and
    the notes on what the page cannot know."""
    from ..experiments.runner import reference_boundary, trial_start

    radius, angle = reference_boundary(scenario, trial_start(scenario, seed))
    radius_min = float(scenario.boundary.radius_min)
    extent = _extent(columns, radius, angle, radius_min)
    times = np.asarray(columns.get("time", np.zeros(1)), dtype=np.float64)
    notes = []
    if method != "cvt" and scenario.sensors.heading_sigma > 0:
        notes.append(
            f"heading noise (σ = {math.degrees(scenario.sensors.heading_sigma):g}°) is not "
            "recorded per robot: the own-frame view takes every heading reference as exact"
        )
    if scenario.network.drop > 0:
        notes.append(
            f"message loss (p = {scenario.network.drop:g}) is not recorded: the own-frame view "
            "takes every message within reach as delivered"
        )
    return {
        "method": method,
        "seed": int(seed),
        "n": int(scenario.robots.count),
        "dt": float(scenario.dt),
        "graph": scenario.network.graph,
        "range": scenario.network.range,
        "max_age": int(scenario.network.max_age),
        "radius_min": radius_min,
        "workspace": {"radius": float(radius), "angle": float(angle)},
        "extent": extent,
        "density": _density_raster(scenario, extent, times),
        "notes": notes,
    }


# -- the columns -----------------------------------------------------------------------------------


def encode_columns(columns: Mapping[str, np.ndarray]) -> tuple[dict[str, list[int]], str]:
    """Every column as float64, one after the other, gzip-compressed and base64-encoded, with
    each column's ``[offset (in values), rows, columns]`` in the decoded buffer."""
    layout: dict[str, list[int]] = {}
    parts = []
    offset = 0
    for name, values in columns.items():
        array = np.ascontiguousarray(values, dtype="<f8")
        rows = array.shape[0]
        width = array.shape[1] if array.ndim == 2 else 1
        layout[name] = [offset, rows, width]
        parts.append(array.tobytes())
        offset += array.size
    # mtime=0: the same run gives the same bytes. Level 6 costs ~0.1 s for a 1,000-step,
    # 50-robot run and halves its agreed radii and angles (the noisy columns barely shrink).
    packed = gzip.compress(b"".join(parts), compresslevel=6, mtime=0)
    return layout, base64.b64encode(packed).decode("ascii")


def task_track(task: FinishedTask, scenario: Scenario, label: str) -> dict[str, Any]:
    """One finished task as a track of the static page: its set-up, its columns (blob) and
    whether its results recorded the workspace centres (else the page uses the true anchor)."""
    columns = read_task_columns(task)
    track = run_setup(scenario, task.method, task.seed, columns)
    layout, blob = encode_columns(columns)
    track.update(
        point=int(task.point),
        label=label,
        states=int(columns["x"].shape[0]),
        steps=int(columns["x"].shape[0]) - 1,
        centres="recorded" if "centre_x" in columns and "centre_y" in columns else "anchor",
        heading="heading" in columns,
        layout=layout,
        blob=blob,
        summary={k: v for k, v in task.summary.items() if isinstance(v, int | float | str)},
    )
    return track


def live_row(
    step: int,
    dt: float,
    positions: np.ndarray,
    headings: np.ndarray,
    anchor: np.ndarray,
    cost: float,
    optimal: float,
    boundary: np.ndarray,
    rounds: int,
    heard_age: Sequence[float | None],
    centres: np.ndarray | None = None,
) -> dict[str, Any]:
    """One state of a live run, as the page's websocket carries it: the parquet row's columns
    (``x``, ``y``, ``radius``, ``angle``, ``heading``, ``centre_x``, ``centre_y``, ``cost``,
    …; ``boundary`` and ``centres`` are the ``(N, 2)`` (r, θ) and world-frame workspace
    centres of the step that led to this state, the centres left out before the first step)
    and ``heard_age``, how long ago (s) the world last heard from each robot (None: never).
    JSON floats round-trip exactly."""
    p = np.asarray(positions, dtype=np.float64)
    b = np.asarray(boundary, dtype=np.float64)
    placed = {}
    if centres is not None:
        c = np.asarray(centres, dtype=np.float64)
        placed = {"centre_x": c[:, 0].tolist(), "centre_y": c[:, 1].tolist()}
    return {
        **placed,
        "step": int(step),
        "time": step * float(dt),
        "cost": float(cost),
        "optimal": float(optimal),
        "regret": float(cost) - float(optimal),
        "anchor_x": float(anchor[0]),
        "anchor_y": float(anchor[1]),
        "rounds": int(rounds),
        "x": p[:, 0].tolist(),
        "y": p[:, 1].tolist(),
        "radius": b[:, 0].tolist(),
        "angle": b[:, 1].tolist(),
        "heading": np.asarray(headings, dtype=np.float64).tolist(),
        "heard_age": [None if a is None or not math.isfinite(a) else float(a) for a in heard_age],
    }


def live_data(scenario: Scenario, method: str, seed: int) -> dict[str, Any]:
    """The page data of a live run (``launch --view``): one track with its set-up and no
    states yet (they come over the websocket, :func:`live_row`); its extent from the robots'
    start, the anchor's path and the squares the team will use."""
    from ..agent.consensus import weighted_circular_mean
    from ..experiments.runner import CONSENSUS_METHODS, reference_boundary, trial_start

    start = trial_start(scenario, seed)
    path = np.asarray(scenario.anchor.path, dtype=np.float64).reshape(-1, 2)
    path = np.concatenate([path, path[-1:]])  # one state more than squares, as in a run
    # The squares the frames will draw, from the first step on: the agreed one with consensus
    # (the weighted mean of the proposals), each robot's proposal without, the world's for cvt.
    proposals = start.proposals
    if method == "cvt":
        proposals = np.tile(reference_boundary(scenario, start), (proposals.shape[0], 1))
    elif method in CONSENSUS_METHODS:
        target = weighted_circular_mean(proposals[:, 0], proposals[:, 1], start.weights)
        proposals = np.tile(np.asarray(target, dtype=np.float64), (proposals.shape[0], 1))
    widest = np.broadcast_to(proposals[:, 0], (path.shape[0], proposals.shape[0]))
    tilt = np.broadcast_to(proposals[:, 1], widest.shape)
    columns = {
        "x": start.poses[None, :, 0],
        "y": start.poses[None, :, 1],
        "anchor_x": path[:, 0],
        "anchor_y": path[:, 1],
        "radius": widest,
        "angle": tilt,
        "time": np.arange(scenario.steps + 1) * scenario.dt,
    }
    track = run_setup(scenario, method, seed, columns)
    track.update(
        point=0, label="live", states=0, centres="anchor", heading=True, steps=scenario.steps
    )
    return {
        "format": FORMAT,
        "mode": "live",
        "scenario": scenario.name,
        "source": "live",
        "methods": [method],
        "points": [{"index": 0, "label": "live"}],
        "styles": method_styles([method]),
        "tracks": [track],
    }


def page_path_default(results_dir: Path, scenario: str) -> Path:
    """Where ``anchorcov view`` writes by default: beside the scenario's results."""
    return results_dir / scenario / "view.html"
