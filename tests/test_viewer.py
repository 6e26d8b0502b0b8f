"""The viewer (``anchorcov view``, ``launch --view``) in a real browser: Debian's headless Chromium
driven by selenium with its own chromium-driver (``.ci/run`` installs both; without them these
tests fail, they never skip).

What the page draws is read back from what it exposes (``window.anchorcovView.state()``, filled
by the drawing code with what it drew) and, for the robots, from the canvas's pixels, and is
checked against independent computations: the parquet files, the geometry kernel's Voronoi
cells, and each robot's own view as the agent itself computed it in its own frame (observed
during a run of the per-agent reference path), up to the rigid motion between that frame and
the page's. One browser and one results directory serve the file's tests; one launch serves
the live view's.
"""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from anchorcov.experiments import load_scenario, simulate
from anchorcov.experiments.reading import load_results
from anchorcov.experiments.results import MARKER_KEYS, ResultsDir, step_columns, steps_table
from anchorcov.experiments.tasks import run_sweeps
from anchorcov.geometry import Square, voronoi_cells
from anchorcov.sim.network import neighbours
from anchorcov.viewer import export_view, page_html
from anchorcov.viewer.browser import headless_chromium, wait_ready

pytestmark = pytest.mark.xdist_group("viewer")

REPO = Path(__file__).resolve().parents[1]
#: Screenshots kept for a person to look at (git ignores the folder).
ARTIFACTS = REPO / "test-artifacts"
#: Five robots on a disk graph whose range leaves some of them two hops apart: the own view
#: must rebuild what each robot knew from the gossip of positions, not only its neighbours.
SETS = [
    "steps=30",
    "trials=2",
    "robots.count=5",
    "network.graph=disk",
    "network.range=1.3",
    "methods=['cvt', 'aoc']",
]
PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd"]


class _OwnViews:
    """Every robot's own view at every step, as the agent computed it in its own frame, and
    the world-frame centre of its workspace (``c_i = p_i − o_i``, its true position less the
    anchor-relative offset it sent: exact where headings are, as here)."""

    def __init__(self) -> None:
        self.views: list[list[tuple[np.ndarray, list[int], np.ndarray, np.ndarray]]] = []
        self.centres: list[np.ndarray] = []

    def __call__(self, step: int, world: Any, agents: Any) -> None:
        p = world.positions
        self.centres.append(
            np.array([p[i] - np.array(a.anchor_relative_pose()[:2]) for i, a in enumerate(agents)])
        )
        views = []
        for a in agents:
            points, _, ids = a.team_in_own_frame()
            views.append((points.copy(), list(ids), a.workspace().vertices.copy(), a.cell.copy()))
        self.views.append(views)


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A results directory: cvt and aoc, two sweep points, seeds 0 and 1. The task aoc/p0-s0
    is rewritten from a run of the per-agent path observed step by step, whose recorded
    ``centre_x``, ``centre_y`` are checked here against the agents' own offsets; every other
    task is rewritten without the columns ``heading``, ``centre_x``, ``centre_y`` (as files
    written before them are)."""
    root = tmp_path_factory.mktemp("viewer") / "results"
    scenario = load_scenario("small", SETS)
    run_sweeps([scenario], root, jobs=1)
    data = load_results(root).scenarios["small"]
    own = _OwnViews()
    run = simulate(data.point(0).scenario(), "aoc", 0, observer=own, batched=False)
    columns = step_columns(run)
    centres = np.array(own.centres)  # (T, N, 2): step t's, the parquet's row t + 1
    recorded = np.stack([columns["centre_x"], columns["centre_y"]], axis=-1)
    np.testing.assert_allclose(recorded, np.concatenate([centres[:1], centres]), atol=1e-12)
    store = ResultsDir(root)

    def rewrite(method: str, point: int, seed: int, table: pa.Table) -> None:
        marker = json.loads(store.task_paths("small", method, point, seed)[1].read_text())
        summary = {k: v for k, v in marker.items() if k not in MARKER_KEYS}
        store.write_task("small", method, point, seed, table, summary)

    for method, point, seed in [(m, p, s) for m in ("cvt", "aoc") for p in (0, 1) for s in (0, 1)]:
        if (method, point, seed) != ("aoc", 0, 0):
            task = data.task(method, point, seed)
            assert task is not None
            older = pq.read_table(task.table).drop_columns(["heading", "centre_x", "centre_y"])
            rewrite(method, point, seed, older)
    rewrite("aoc", 0, 0, steps_table(columns))
    page = export_view(root)
    return {"root": root, "page": page, "run": run, "own": own, "columns": columns}


@pytest.fixture(scope="module")
def browser() -> Any:
    with headless_chromium() as driver:
        yield driver


@pytest.fixture(scope="module")
def page(browser: Any, results: dict[str, Any]) -> Any:
    browser.get(results["page"].resolve().as_uri())
    ready = wait_ready(browser)
    assert "error" not in ready, ready
    return browser


def _state(driver: Any) -> dict[str, Any]:
    return driver.execute_script("return window.anchorcovView.state();")


def _choose(driver: Any, element: str, value: object) -> dict[str, Any]:
    """Pick ``value`` in the page's ``<select id=element>`` as a person would (its change
    event), and wait for the page to draw it."""
    from selenium.webdriver.support.ui import Select

    Select(driver.find_element("id", element)).select_by_value(str(value))
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        state = _state(driver)
        if str((state.get("selection") or {}).get(element)) == str(value):
            return state
        time.sleep(0.02)
    raise AssertionError(f"the page did not show {element} = {value}")


def _slide(driver: Any, step: int) -> dict[str, Any]:
    """Move the time slider to ``step`` (its input event, as a drag sends)."""
    driver.execute_script(
        "const s = document.getElementById('slider'); s.value = arguments[0];"
        "s.dispatchEvent(new Event('input', {bubbles: true}));",
        step,
    )
    state = _state(driver)
    assert state["step"] == step
    return state


def _pixel(driver: Any, canvas: str, x: float, y: float) -> list[int]:
    return driver.execute_script(
        "const c = document.getElementById(arguments[0]).getContext('2d');"
        "return Array.from(c.getImageData(Math.round(arguments[1]), Math.round(arguments[2]),"
        " 1, 1).data);",
        canvas,
        x,
        y,
    )


def _rgb(colour: str) -> list[int]:
    return [int(colour[k : k + 2], 16) for k in (1, 3, 5)]


def _area(poly: np.ndarray) -> float:
    x, y = np.asarray(poly, dtype=np.float64).T
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def _centroid(poly: np.ndarray) -> np.ndarray:
    p = np.asarray(poly, dtype=np.float64)
    q = np.roll(p, -1, axis=0)
    cross = p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]
    return ((p + q) * cross[:, None]).sum(axis=0) / (3.0 * cross.sum())


def _hausdorff(a: np.ndarray, b: np.ndarray) -> float:
    d = np.linalg.norm(np.asarray(a)[:, None, :] - np.asarray(b)[None, :, :], axis=2)
    return float(max(d.min(axis=1).max(), d.min(axis=0).max()))


def _rigid(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rotation and translation taking ``src`` onto ``dst`` (least squares, Kabsch)."""
    cs, cd = src.mean(axis=0), dst.mean(axis=0)
    u, _, vt = np.linalg.svd((src - cs).T @ (dst - cd))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, d]) @ u.T
    return rot, cd - cs @ rot.T


# -- the static page -------------------------------------------------------------------------------


def test_the_page_is_one_offline_file(results: dict[str, Any]) -> None:
    text = results["page"].read_text("utf-8")
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", text)
    assert "<script src" not in text and "<link" not in text
    assert "Content-Security-Policy" in text
    script = (REPO / "src/anchorcov/viewer/static/viewer.js").read_text()
    assert "</script" not in script.lower()
    # The data can never end its script element early, whatever text it holds.
    assert "</script><b>" not in page_html({"format": 1, "x": "</script><b>"}, "t")


def test_the_slider_draws_the_parquet_positions(page: Any, results: dict[str, Any]) -> None:
    """At each step the slider moves to, the robots drawn are the parquet's positions, bit for
    bit, and each robot's disc on the canvas is where the page says it drew it."""
    _choose(page, "method", "aoc")
    _choose(page, "seed", 0)
    columns = results["columns"]
    for step in (0, 7, 30):
        state = _slide(page, step)
        assert (
            state["positions"] == np.column_stack([columns["x"][step], columns["y"][step]]).tolist()
        )
        assert state["cost"] == columns["cost"][step]
        assert state["regret"] == columns["regret"][step]
        for i, (px, py) in enumerate(state["pixels"]):
            got = _pixel(page, "world", px, py)
            assert got[:3] == _rgb(PALETTE[i]) and got[3] == 255, (step, i, got)


def test_the_true_cells_are_the_kernels_voronoi_cells(page: Any, results: dict[str, Any]) -> None:
    """The world view's cells (clipped in the page) against the geometry kernel's exact cells of
    the same true positions in the nominal workspace."""
    state = _slide(page, 12)
    run = results["run"]
    region = Square(run.anchor[12], *run.nominal_boundary)
    np.testing.assert_allclose(state["nominal"], region.vertices, rtol=0, atol=1e-12)
    want = voronoi_cells(run.positions[12], region)
    assert len(state["cells"]) == len(want)
    for got, cell in zip(state["cells"], want, strict=True):
        assert _area(got) == pytest.approx(_area(cell), rel=1e-9)
        np.testing.assert_allclose(_centroid(got), _centroid(cell), rtol=0, atol=1e-9)


@pytest.mark.parametrize("robot", [1, 3])
def test_a_robots_own_view_is_what_it_computed(
    page: Any, results: dict[str, Any], robot: int
) -> None:
    """The own view the page rebuilds from the results (the robots it knew, by gossip age, at
    the positions it believed; its square; its cell) is the agent's own, computed in its own
    frame during the run, moved rigidly into the page's frame; and it heard its neighbours of
    the disk graph of that state."""
    _choose(page, "robot", robot)
    run, own = results["run"], results["own"]
    relayed = 0
    for step in (0, 4, 17, 29):
        state = _slide(page, step)
        view = state["own"]
        points, ids, square, cell = own.views[step][robot]
        assert [b["id"] for b in view["believed"]] == ids
        believed = np.array([[b["x"], b["y"]] for b in view["believed"]])
        rot, shift = _rigid(points, believed)
        assert np.linalg.det(rot) == pytest.approx(1.0)
        np.testing.assert_allclose(points @ rot.T + shift, believed, rtol=0, atol=1e-9)
        np.testing.assert_allclose(square @ rot.T + shift, view["square"], rtol=0, atol=1e-9)
        assert _area(view["cell"]) == pytest.approx(_area(cell), rel=1e-9)
        assert _hausdorff(cell @ rot.T + shift, np.array(view["cell"])) < 1e-9
        indptr, indices = neighbours("disk", run.positions[step], 1.3)
        assert view["heard"] == indices[indptr[robot] : indptr[robot + 1]].tolist()
        relayed += sum(b["age"] > 0 for b in view["believed"])
    assert relayed > 0  # some robot it knew only second-hand: the gossip was rebuilt


def test_switching_method_and_seed_shows_where_centres_come_from(
    page: Any, results: dict[str, Any]
) -> None:
    """The task with centres draws each square about the recorded centre of that step; the
    tasks without fall back to the true anchor and say so; a screenshot is kept."""
    _choose(page, "method", "aoc")
    _choose(page, "seed", 0)
    state = _slide(page, 9)
    columns = results["columns"]  # the task's table: step 9 is its row 10
    assert state["centres"] == "recorded"
    for i, square in enumerate(state["squares"]):
        assert square["centre"] == [columns["centre_x"][10][i], columns["centre_y"][10][i]]
        assert square["radius"] == columns["radius"][10][i]
    _choose(page, "method", "cvt")
    state = _state(page)
    assert state["selection"]["method"] == "cvt" and state["centres"] == "anchor"
    assert any("no workspace centres" in note for note in state["notes"])
    assert all(q["centre"] == state["anchor"] for q in state["squares"])
    _choose(page, "point", 1)
    _choose(page, "method", "aoc")
    state = _choose(page, "seed", 1)
    assert {k: state["selection"][k] for k in ("point", "method", "seed")} == {
        "point": 1,
        "method": "aoc",
        "seed": 1,
    }
    task = load_results(results["root"]).scenarios["small"].task("aoc", 1, 1)
    assert task is not None
    rows = task.robots()
    step = state["step"]
    assert state["positions"] == np.column_stack([rows["x"][step], rows["y"][step]]).tolist()
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "viewer-static.png"
    page.save_screenshot(str(shot))
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 20_000


def test_hover_names_the_robot_and_play_advances(page: Any) -> None:
    from selenium.webdriver.common.action_chains import ActionChains

    state = _slide(page, 3)
    canvas = page.find_element("id", "world")
    ratio = page.execute_script("return window.devicePixelRatio || 1;")
    px, py = state["pixels"][2]
    size = canvas.size
    ActionChains(page).move_to_element_with_offset(
        canvas, px / ratio - size["width"] / 2, py / ratio - size["height"] / 2
    ).perform()
    tip = page.find_element("id", "tooltip")
    assert tip.is_displayed()
    text = tip.text
    assert text.startswith("robot 2") and "agreed (r, θ)" in text and "last message" in text
    page.find_element("id", "play").click()
    # Two frames at least (one state a frame), which the frame timer needs; a starved browser on
    # a busy host may draw them slowly, hence the generous limit (no time is asserted).
    deadline = time.monotonic() + 60
    while _state(page)["step"] < 5 and time.monotonic() < deadline:
        time.sleep(0.02)
    # Pause, unless the page already reached the last state and paused itself (a starved
    # browser catches up in one burst): a click then would start it again from state 0. The
    # test and the click run as one script, so no frame falls between them.
    page.execute_script(
        "if (window.anchorcovView.state().playing) document.getElementById('play').click();"
    )
    after = _state(page)
    assert after["step"] >= 5 and not after["playing"] and after["fps"] > 0, after["step"]


# -- refusals --------------------------------------------------------------------------------------


def test_view_refuses_bad_input_in_one_line(results: dict[str, Any], cli_here: Any) -> None:
    root = str(results["root"])
    cases = [
        (["view", "/nonexistent/results"], "no manifest.json"),
        (["view", root, "other"], "holds no finished task of scenario 'other'; allowed: small"),
        (["view", root, "--method", "aoc-nc"], "no finished task of method 'aoc-nc'"),
        (["view", root, "--seed", "7"], "--seed: "),
        (["view", root, "--point", "4"], "allowed: 0, 1"),
        (["view", root, "-o", "/nonexistent/dir/page.html"], "-o: no directory /nonexistent/dir"),
    ]
    for args, needle in cases:
        out = cli_here(*args)
        assert out.returncode == 2, (args, out)
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("anchorcov: error: "), (args, out.stderr)
        assert needle in lines[0], (args, lines[0])
        assert out.stdout == ""


def test_launch_view_refuses_a_port_in_use_before_starting(cli_here: Any) -> None:
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen()
        port = held.getsockname()[1]
        out = cli_here("launch", "small", "--view", "--port", str(port), "--set", "steps=2")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        f"anchorcov: error: --port: 127.0.0.1:{port} is in use; allowed: a free port, or "
        "--port 0 for any free one"
    ]
    out = cli_here("launch", "small", "--port", "9000")
    assert out.returncode == 2 and "only with --view" in out.stderr


# -- the live view -------------------------------------------------------------------------------


def _get(url: str, host: str | None = None) -> int:
    request = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(request, timeout=10) as reply:
            return reply.status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_the_live_view_streams_the_world(tmp_path: Path, browser: Any) -> None:
    """One launch with a team key and ``--view``: the address with its token is printed once;
    without the token the page and the websocket are refused; a websocket client sees every
    state, in order, each the simulator's own (the runtime world is the simulator's run,
    tests/test_runtime.py); a headless page sees the steps advance and ends on the last state."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    key = tmp_path / "team.key"
    key.write_bytes(b"a-shared-team-key-of-some-length\n")
    key.chmod(0o600)
    sets = ["steps=25", "robots.count=3"]
    args = ["launch", "small", *(f"--set={s}" for s in sets), "--view", "--port", "0"]
    # Steps of at least 0.2 s: the run lasts past the page's loading, whatever the machine's
    # load (the robots' start-up, 1.5 s each before the fork server, used to give that time).
    args += ["--step-period", "0.2"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "anchorcov", *args, "--key-file", str(key), "--json"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    err: list[str] = []
    try:
        assert proc.stderr is not None
        url = None
        for line in proc.stderr:
            err.append(line)
            found = re.search(r"live view at (http://\S+)", line)
            if found:
                url = found.group(1)
                break
        assert url is not None, "".join(err)
        token = url.split("token=")[1]
        base = url.split("?")[0]
        ws_url = base.replace("http://", "ws://") + "ws"
        pump = threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True)
        pump.start()
        # Without the token, or through another host name (a DNS-rebinding page's), nothing.
        assert _get(base) == 403 and _get(f"{base}?token=wrong") == 403
        assert _get(url, host="attacker.example:80") == 403
        with pytest.raises(InvalidStatus):
            connect(ws_url).close()
        rows: list[dict[str, Any]] = []
        ended: list[dict[str, Any]] = []

        def listen() -> None:
            with connect(f"{ws_url}?token={token}") as client:
                for message in client:
                    data = json.loads(message)
                    if data["type"] == "states":
                        rows.extend(data["rows"])
                    else:
                        ended.append(data["summary"])

        listener = threading.Thread(target=listen, daemon=True)
        listener.start()
        browser.get(url)
        seen: list[int] = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            state = _state(browser)
            if not seen or state["states"] != seen[-1]:
                seen.append(state["states"])
            if state["connection"] in ("ended", "closed"):
                break
            time.sleep(0.05)
        assert proc.stdout is not None
        out = proc.stdout.read()
        proc.wait(timeout=60)
        pump.join(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(err)
    listener.join(timeout=10)
    summary = json.loads(out.strip().splitlines()[-1])
    assert (out + "".join(err)).count(token) == 1  # printed once
    assert [r["step"] for r in rows] == list(range(26)) and ended
    assert ended[0]["final_positions"] == summary["final_positions"]
    truth = simulate(load_scenario("small", sets), "aoc", None)
    for row in rows:
        got = np.column_stack([row["x"], row["y"]])
        np.testing.assert_allclose(got, truth.positions[row["step"]], rtol=0, atol=1e-9)
        # The workspace centres of the step that led to the state, none before the first.
        assert ("centre_x" in row) == (row["step"] > 0), row["step"]
        if row["step"] > 0:
            centres = np.column_stack([row["centre_x"], row["centre_y"]])
            np.testing.assert_allclose(centres, truth.centres[row["step"] - 1], atol=1e-9)
    assert np.column_stack([rows[-1]["x"], rows[-1]["y"]]).tolist() == summary["final_positions"]
    state = _state(browser)
    assert state["connection"] == "ended" and state["states"] == 26 and state["step"] == 25
    assert state["positions"] == np.column_stack([rows[-1]["x"], rows[-1]["y"]]).tolist()
    assert len(set(seen)) >= 3, seen  # the page drew the run as it went, not only its end
    ARTIFACTS.mkdir(exist_ok=True)
    browser.save_screenshot(str(ARTIFACTS / "viewer-live.png"))


def test_the_bench_rows_of_the_viewer_say_size_and_frame_rate() -> None:
    from anchorcov.bench import TARGETS, VIEW_ROBOTS, _record, table_rows

    export = _record("view-export", VIEW_ROBOTS, "gaussian_mixture", [0.4, 0.5, 0.6])
    export.update(size_mb=3.2, target_mb=20.0)
    fps = _record("view-fps", VIEW_ROBOTS, "gaussian_mixture", [1 / 60, 1 / 50, 1 / 20])
    fps["fps"] = 40.0
    rows = table_rows({"cases": [export, fps], "slopes": []})
    assert rows[0][-1] == "≤ 5.00 s, 3.2 MB ≤ 20 MB ✓"
    assert rows[1][-1] == "≤ 33.33 ms (40 frames/s, ≥ 30) ✓"
    assert TARGETS[("view-fps", VIEW_ROBOTS, "gaussian_mixture")] == pytest.approx(1 / 30)
