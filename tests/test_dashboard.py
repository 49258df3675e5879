"""``animat dashboard``: its state without a browser, its bad input, and its page in headless Chromium.

The browser tests drive Debian's chromium through chromium-driver (selenium) and read what the page
shows from the browser's own Bokeh document and text; each saves a screenshot in its tmp_path. One
live run (resumed over a router, 2 workers) and one dashboard serve the live tests.
"""

from __future__ import annotations

import html
import json
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import zenoh

from coordinator.dashboard.state import Board, RecordTail, RobotView, directory_kind
from coordinator.evaluation.launch import free_loopback_port, stop_processes
from shared import zenoh_config
from shared.maze import Maze
from tests.conftest import wait_for_workers
from tests.helpers import animat, spawn
from tests.test_robot_chain import evaluate, request, start_chain

CHROMIUM, DRIVER = shutil.which("chromium"), shutil.which("chromedriver")

# Pitt1 on warehouse/closed, seed 3: its best improves at generations 4, 6, 9, 17, 21, 29, 31, 42, 48
# and 56 of 60.
LIVE = ["--algorithm", "pitt1", "--maze", "warehouse", "--start", "closed", "--seed", "3", "--quiet"]

SPEC = """
seeds = [1, 2]
[[arm]]
name = "pitt1-corridor"
algorithm = "pitt1"
maze = "corridor"
generations = 2
[arm.config]
pitt1 = { population = 4, rules = 10 }
"""


# -- state, without a browser ------------------------------------------------------------------


def test_record_tail_takes_whole_lines_and_starts_again_on_a_rewrite(tmp_path):
    log = tmp_path / "generations.jsonl"
    tail = RecordTail(tmp_path)
    assert tail.read() == []
    log.write_text('{"generation": 0}\n{"generation": 1}\n{"gener')
    assert [r["generation"] for r in tail.read()] == [0, 1]
    with log.open("a") as f:
        f.write('ation": 2}\n')
    assert [r["generation"] for r in tail.read()] == [2]
    log.write_text('{"generation": 0}\n')  # a resume kept fewer records
    assert [r["generation"] for r in tail.read()] == [0]


def test_board_keeps_a_vanished_worker_marked_gone_and_counts_changes():
    board = Board()
    info = {"worker_id": "w1", "kind": "sim", "host": "h", "capacity": 16, "evaluations": 3, "busy": False}
    board.take_workers([info, {**info, "worker_id": "w2"}])
    first = board.snapshot()
    assert board.snapshot() is first  # nothing changed: pages share one copy
    board.take_workers([info, {**info, "worker_id": "w2"}])
    assert board.snapshot() is first  # the same pool again: no page redraws
    board.take_workers([info])
    snap = board.snapshot()
    assert snap.version > first.version
    assert [(w.worker_id, w.gone, w.served, w.now) for w in snap.workers] == [
        ("w1", False, 3, "idle"),
        ("w2", True, 3, "idle"),
    ]


def test_run_state_from_publications_an_end_status_outlives_the_token():
    board = Board()
    board.take_status(
        {"run": "r", "algorithm": "mich1", "maze": "corridor", "start": "left", "state": "running"}
    )
    board.take_record("r", {"generation": 0, "best": 1.0, "best_distance": 1.0, "adequate": False})
    board.take_status({"run": "r", "state": "finished", "records": [{"generation": 1, "best_distance": 2.5}]})
    board.take_gone("r")
    (run,) = board.snapshot().runs
    assert (run.state, run.generation, run.best_distance, run.label) == (
        "finished",
        1,
        2.5,
        "mich1 corridor/left seed ?",
    )


def test_robot_path_stands_on_the_maze_start_and_starts_anew_after_a_reset():
    maze = Maze.builtin("corridor")
    x0, y0, heading = maze.start_pose()
    view = RobotView("r1", maze, (x0, y0, heading))
    assert view.add_pose(0.0, 0.0)
    assert not view.add_pose(0.0, 0.0)  # standing still: nothing new to draw
    assert view.add_pose(0.1, 0.0)  # 10 cm ahead along the start's heading
    assert view.x[1] == pytest.approx(x0 + 0.1 * np.cos(heading))
    assert view.y[1] == pytest.approx(y0 + 0.1 * np.sin(heading))
    view.add_pose(0.0, 0.0)  # back at the start: the robot was reset
    assert len(view.x) == 1
    view.add_pose(0.01, 0.0)
    view.add_pose(1.01, 0.0)  # a jump of 1 m: reset elsewhere
    assert len(view.x) == 1


def test_a_directory_that_is_neither_is_named(tmp_path):
    with pytest.raises(ValueError, match=f"{tmp_path}: not a run directory"):
        directory_kind(tmp_path)


# -- in real processes and a real browser --------------------------------------------------------


@pytest.mark.slow
def test_bad_input_is_one_line_a_directory_a_port_in_use_a_dead_endpoint(tmp_path):
    """A directory that is neither; a port in use (refused before the network, here a dead endpoint,
    is tried); a dead endpoint: after 5 s of trying, counted from when the first failed (its imports
    done: zenoh, numpy and Bokeh take seconds on a busy 2-core machine)."""

    def fails(*args: str) -> tuple[list[str], float]:
        started = time.monotonic()
        proc = animat("dashboard", *args, check=False, timeout=60)
        assert proc.returncode == 2
        return proc.stderr.strip().splitlines(), time.monotonic() - started

    lines, imports = fails(str(tmp_path), "--port", str(free_loopback_port()))
    assert lines == [
        f"animat: error: {tmp_path}: not a run directory (no config.json) nor an experiment "
        "(no experiment.json)"
    ]
    dead = f"tcp/127.0.0.1:{free_loopback_port()}"
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        lines, _ = fails("--port", str(port), "--connect", dead)
    assert lines == [f"animat: error: port {port} on 127.0.0.1 is in use: choose another with --port"]
    lines, took = fails("--port", str(free_loopback_port()), "--connect", dead)
    assert lines == [
        f"animat: error: dashboard: nothing answers at {dead}: is a zenoh router there? (tried for 5 s)"
    ]
    assert took < imports + 5 + 5  # 5 s of trying; a busy machine's imports vary by seconds


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module's tests."""
    if not (CHROMIUM and DRIVER):
        pytest.skip("no chromium and chromedriver: apt-get install chromium chromium-driver (.ci/run does)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is in the test extra")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,2600"):
        options.add_argument(arg)
    driver = webdriver.Chrome(options=options, service=Service(DRIVER))
    yield driver
    driver.quit()


def start_dashboard(*args: str, log: Path, host: str = "127.0.0.1") -> tuple[subprocess.Popen, str]:
    """``animat dashboard ARGS`` on a free port, its stderr to the file ``log`` (a pipe nobody reads
    would stop it once full): the process and its URL (its first line)."""
    command = ["dashboard", "--host", host, "--port", str(free_loopback_port()), *map(str, args)]
    with open(log, "w") as err:
        proc = subprocess.Popen(
            [sys.executable, "-m", "coordinator.cli", *command], stdout=subprocess.PIPE, stderr=err, text=True
        )
    line = proc.stdout.readline()
    assert f"http://{host}:" in line, log.read_text()
    return proc, line.split()[2]


def js(driver, script: str, *args):
    return driver.execute_script(script, *args)


def text_of(driver, name: str) -> str:
    """The text of the page's model ``name`` (a Div) in the browser."""
    return js(driver, "return Bokeh.documents[0].get_model_by_name(arguments[0]).text", name)


def data_of(driver, name: str) -> dict:
    """The columns of the page's source ``name`` in the browser."""
    return js(
        driver,
        "const d = Bokeh.documents[0].get_model_by_name(arguments[0]).data; const o = {};"
        "for (const [k, v] of (d instanceof Map ? d : Object.entries(d))) o[k] = Array.from(v); return o;",
        name,
    )


def shown_text(driver) -> str:
    """Every text node the page renders, into its shadow roots (Bokeh 3 draws in them)."""
    return js(
        driver,
        "function walk(n) { let t = ''; if (n.shadowRoot) t += walk(n.shadowRoot);"
        " for (const c of n.childNodes) if (c.nodeType === 3) t += c.textContent + ' ';"
        " else if (c.nodeType === 1 && c.tagName !== 'STYLE') t += walk(c); return t; }"
        " return walk(document.body);",
    )


def until(check, timeout: float, what: str, last=lambda: None):
    """Poll ``check()`` every 0.1 s until it is truthy; its value. ``last()`` says what was seen."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            value = check()
        except Exception:  # the page still loading: its models not there yet
            value = None
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"the page did not show {what} within {timeout:g} s (last seen: {last()})")


def load(driver, url: str) -> None:
    driver.get(url)
    until(lambda: js(driver, "return Bokeh.documents.length") > 0, 20, "its Bokeh document")
    js(driver, "window.notReloaded = true")


SELECT = "return Bokeh.documents[0].get_model_by_name('run_select').options"


def not_reloaded(driver) -> bool:
    return js(driver, "return window.notReloaded === true")


@pytest.mark.slow
def test_a_saved_run_and_an_experiment_open_with_no_network(tmp_path, browser):
    exp = tmp_path / "exp"
    (tmp_path / "spec.toml").write_text(SPEC)
    experiment = spawn("experiment", tmp_path / "spec.toml", "--in-process", "--out", exp)
    run = exp / "runs" / "pitt1-corridor-seed2"  # an ordinary run directory, named on its own too
    until(lambda: (run / "config.json").exists() or experiment.poll() is not None, 60, "the run's directory")
    # the page follows the experiment as it goes; served on another address than 127.0.0.1 (still this
    # host's loopback), which the dashboard warns of
    proc, url = start_dashboard(run, exp, log=tmp_path / "dashboard.log", host="127.0.0.2")
    try:
        load(browser, url)
        assert experiment.wait(timeout=120) == 0, experiment.stderr.read()
        records = [json.loads(line) for line in (run / "generations.jsonl").read_text().splitlines()]
        best = max(r["best_distance"] for r in records)
        until(lambda: run.name in js(browser, SELECT), 10, "the run among the runs")
        pick = f"Bokeh.documents[0].get_model_by_name('run_select').value = '{run.name}'"
        js(browser, pick)  # as a user picks it
        summary = f"<b>{run.name}</b>: pitt1 corridor/left seed 2 ({run}): generation <b>1</b> (limit 2)"
        until(lambda: text_of(browser, "summary").startswith(summary), 10, "the run's last generation")
        assert f"best D <b>{best:.3f}</b> m" in text_of(browser, "summary")
        assert "network: no network" in text_of(browser, "header")
        trajectory = np.load(run / "best_trajectory.npy")
        path = until(
            lambda: (p := data_of(browser, "best_path"))["x"] and len(p["x"]) == len(trajectory) + 1 and p,
            10,
            "the best trajectory: the start, then each step",
        )
        assert path["x"][-1] == pytest.approx(float(trajectory[-1, 0]))
        assert "IF front IS" in text_of(browser, "rules")
        finished = {"arm": ["pitt1-corridor"], "s1": ["finished"], "s2": ["finished"]}
        until(lambda: data_of(browser, "experiment_grid_source") == finished, 10, "the grid of finished runs")
        until(lambda: "data:image/png;base64," in text_of(browser, "report"), 10, "the report's figures")
        report = text_of(browser, "report")
        assert (exp / "report.md").read_text().splitlines()[0] in html.unescape(report)
        runs = data_of(browser, "runs_source")["run"]
        assert sorted(runs) == ["pitt1-corridor-seed1", "pitt1-corridor-seed2"]
        assert " finished " in shown_text(browser)
    finally:
        browser.save_screenshot(str(tmp_path / "dashboard.png"))
        stop_processes([proc])
    port = url.rsplit(":", 1)[1].strip("/")
    assert (tmp_path / "dashboard.log").read_text().splitlines() == [
        f"animat: dashboard: warning: listening on 127.0.0.2: anyone who reaches port {port} sees the runs"
    ]


@dataclass
class Live:
    """The shared live run: its directory, namespace, workers and resumed coordinator."""

    run: Path
    namespace: str
    workers: list[subprocess.Popen]
    coordinator: subprocess.Popen


@pytest.fixture(scope="module")
def live(router, browser, tmp_path_factory):
    """A Pitt1 run over a router with 2 workers: 3 generations first, then, with the page open on it,
    resumed to 60; one dashboard following that network and the run's directory."""
    namespace = f"t{uuid.uuid4().hex[:8]}"
    run = tmp_path_factory.mktemp("live") / "run"
    net = ("--connect", router, "--namespace", namespace)
    workers = [spawn("worker", *net, "--id", f"dash-w{i}", "--quiet") for i in range(2)]
    procs = list(workers)
    try:
        with zenoh.open(zenoh_config.build_config(connect=[router])) as session:
            wait_for_workers(session, namespace, 2)
        first = spawn("evolve", *LIVE, "--generations", "3", *net, "--out", run)
        procs.append(first)
        until(lambda: (run / "config.json").exists() or first.poll() is not None, 60, "the run's directory")
        # while the first 3 generations run
        dashboard, url = start_dashboard(*net, run, log=run.parent / "dashboard.log")
        procs.append(dashboard)
        assert first.wait(timeout=120) == 0, first.stderr.read()
        load(browser, url)
        until(lambda: "generation <b>2</b>" in text_of(browser, "summary"), 15, "the first 3 generations")
        coordinator = spawn("evolve", "--resume", run, "--generations", "60", *net, "--quiet")
        procs.append(coordinator)
        yield Live(run, namespace, workers, coordinator)
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGCONT)
        stop_processes(procs)


def shown_generation(driver) -> int | None:
    text = text_of(driver, "summary")
    return int(text.split("generation <b>")[1].split("<")[0]) if "generation <b>" in text else None


@pytest.mark.slow
def test_live_run_generation_count_rises_without_a_reload(live, browser, tmp_path):
    try:
        seen = []

        def look():
            seen.append((shown_generation(browser), data_of(browser, "runs_source")["state"][0]))
            return len({g for g, state in seen if state == "running"}) >= 3

        # 3, not more: on a loaded 2-core machine headless Chromium may fall seconds behind mid-run
        until(look, 30, "3 generations of the running run", lambda: sorted(set(seen)))
        numbers = [g for g, _ in seen]
        assert numbers == sorted(numbers) and numbers[-1] > 2
        assert not_reloaded(browser)
    finally:
        browser.save_screenshot(str(tmp_path / "dashboard.png"))


@pytest.mark.slow
def test_best_trajectory_is_drawn_and_redrawn_when_the_best_changes(live, browser, tmp_path):
    try:

        def path_now():
            d = data_of(browser, "best_path")
            return (len(d["x"]), d["x"][-1], d["y"][-1]) if d["x"] else None

        first = until(path_now, 10, "the best rule set's trajectory")
        until(lambda: path_now() != first, 40, "a new best trajectory")
        assert not_reloaded(browser)
    finally:
        browser.save_screenshot(str(tmp_path / "dashboard.png"))


@pytest.mark.slow
def test_worker_table_lists_both_workers_and_marks_a_killed_one_gone(live, browser, tmp_path):
    try:

        def states():
            d = data_of(browser, "workers_source")
            return dict(zip(d["worker"], d["state"]))

        until(lambda: states() == {"dash-w0": "alive", "dash-w1": "alive"}, 15, "both workers alive")
        live.workers[1].send_signal(signal.SIGKILL)
        until(lambda: states() == {"dash-w0": "alive", "dash-w1": "gone"}, 15, "dash-w1 gone")
        until(lambda: " dash-w1 " in shown_text(browser) and " gone " in shown_text(browser), 5, "'gone'")
        assert not_reloaded(browser)
    finally:
        browser.save_screenshot(str(tmp_path / "dashboard.png"))


@pytest.mark.slow
def test_page_numbers_equal_the_run_directory_at_the_end(live, browser, tmp_path):
    try:
        assert live.coordinator.wait(timeout=120) == 0, live.coordinator.stderr.read()
        records = [json.loads(line) for line in (live.run / "generations.jsonl").read_text().splitlines()]
        assert len(records) == 60
        best = max(r["best_distance"] for r in records)
        until(lambda: "state <b>finished</b>" in text_of(browser, "summary"), 15, "the run finished")
        summary = text_of(browser, "summary")
        assert f"generation <b>{records[-1]['generation']}</b>" in summary
        assert f"best D <b>{best:.3f}</b> m" in summary
        assert len(data_of(browser, "fitness")["generation"]) == 60
        trajectory = np.load(live.run / "best_trajectory.npy")
        until(lambda: len(data_of(browser, "best_path")["x"]) == len(trajectory) + 1, 10, "the final best")
        assert not_reloaded(browser)
    finally:
        browser.save_screenshot(str(tmp_path / "dashboard.png"))


@pytest.mark.slow
def test_a_lockstep_robot_trial_shows_its_path_growing(live, router, browser, tmp_path):
    robot = f"r{uuid.uuid4().hex[:6]}"
    procs: list = []
    try:
        start_chain(procs, router, live.namespace, robot, worker=("--arena", "corridor"))
        until(lambda: robot in data_of(browser, "workers_source")["worker"], 30, "the robot worker")
        until(lambda: f"robot <b>{robot}</b> in corridor" in text_of(browser, "robot_info"), 10, "the robot")
        assert len(data_of(browser, "robot_path_maze")["left"]) == 4 + len(Maze.builtin("corridor").obstacles)
        with zenoh.open(zenoh_config.build_config(connect=[router])) as session:
            outcome = []
            trial = threading.Thread(
                target=lambda: outcome.append(evaluate(session, live.namespace, robot, request(2000, seed=3)))
            )
            trial.start()
            lengths = [len(data_of(browser, "robot_path")["x"])]
            until(
                lambda: lengths.append(len(data_of(browser, "robot_path")["x"])) or len(set(lengths)) >= 3,
                30,
                "the robot's path growing",
            )
            trial.join(timeout=120)
        assert sorted(set(lengths)) == sorted(set(lengths), key=lengths.index)  # it only grew
        assert len(data_of(browser, "robot_ranges")["range"]) == 5
        assert outcome and not isinstance(outcome[0], str), outcome
        assert not_reloaded(browser)
    finally:
        browser.save_screenshot(str(tmp_path / "dashboard.png"))
        stop_processes(procs)
