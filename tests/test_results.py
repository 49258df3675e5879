"""Looking at results: show, plot, rules, replay, export (FLL through pyfuzzylite), monitor."""

import math
import signal
import time

import matplotlib.image
import numpy as np
import pytest

from coordinator.evaluation.launch import stop_processes
from coordinator.evaluation.publish import RunPublisher
from coordinator.results.export import rule_words, steering_words, to_fcl, to_fll
from shared.fuzzy import FuzzyController, FuzzySystem
from shared.protocol import run_key
from shared.rules import random_rule_set
from tests.helpers import animat, rest_of_output, spawn, write_rule_set


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "small"
    animat(
        "evolve",
        "--maze",
        "warehouse",
        "--generations",
        3,
        "--seed",
        4,
        "--in-process",
        "--quiet",
        "--out",
        out,
    )
    return out


def assert_image(path, min_px=300):
    image = matplotlib.image.imread(path)
    assert image.shape[0] >= min_px and image.shape[1] >= min_px
    assert image[..., :3].std() > 0.05, "blank image"


@pytest.mark.slow  # multi-process (the quick loop has none)
@pytest.mark.parametrize(
    "extra", [[], ["--rays"], ["--activity"], ["--generation", "1", "--start", "closed"]]
)
def test_show_draws_the_trajectory(tmp_path, run, extra):
    out = tmp_path / "show.png"
    assert "wrote" in animat("show", run, *extra, "-o", out).stdout
    assert_image(out)


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_show_writes_svg(tmp_path, run):
    out = tmp_path / "show.svg"
    animat("show", run, "-o", out)
    assert out.read_text().lstrip().startswith("<?xml") and "<svg" in out.read_text()


def test_plot_one_and_several_runs(tmp_path, run):
    out = tmp_path / "fitness.png"
    animat("plot", run, "-o", out)
    assert_image(out)
    other = tmp_path / "elsewhere" / run.name  # same directory name, a different run
    animat("evolve", "--algorithm", "mich1", "--generations", 5, "--in-process", "--quiet", "--out", other)
    from coordinator.results.figures import fitness_labels

    assert fitness_labels([str(run), str(other)]) == [str(run), str(other)]
    assert fitness_labels([str(run), str(tmp_path / "x")]) == [run.name, "x"]
    animat("plot", run, other, "-o", out)
    assert_image(out)
    proc = animat("plot", tmp_path, "-o", out, check=False)
    assert proc.returncode == 2 and "no generations recorded" in proc.stderr


def test_rules_in_words_name_the_right_mfs(tmp_path):
    system = FuzzySystem()
    words = rule_words(np.array([1, 2, 3, 1, 2, 13]), system)
    assert words == (
        "IF front IS near AND left45 IS medium AND left90 IS far AND right45 IS near AND right90 IS medium "
        "THEN steer π/2 right"
    )
    assert steering_words(0.0) == "straight"
    assert steering_words(-math.pi) == "steer π left"
    assert steering_words(3 * math.pi / 8) == "steer 3π/8 right"
    path = tmp_path / "rules.json"
    write_rule_set(path, [[1, 2, 3, 1, 2, 13], [3, 3, 3, 3, 3, 9]])
    out = animat("rules", path).stdout
    assert "rule   0: IF front IS near AND left45 IS medium" in out and "THEN straight" in out


def test_rules_of_a_run_most_active_first(run):
    lines = [
        line
        for line in animat("rules", run, "--active-only").stdout.splitlines()
        if "rule" in line and not line.startswith("#")
    ]
    activity = [float(line.split()[0]) for line in lines]
    assert activity == sorted(activity, reverse=True) and all(a > 0 for a in activity)


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_replay_a_saved_rule_set_elsewhere(tmp_path, run):
    out = tmp_path / "replay.png"
    proc = animat("replay", run / "best.json", "--maze", "corridor", "--seed", 2, "-o", out)
    assert proc.stdout.startswith("corridor/left: D=")
    assert_image(out)


def test_fll_round_trip_through_pyfuzzylite(tmp_path, run):
    """fuzzylite's Centroid integrates by the midpoint rule (resolution 10000 in our FLL); animat's
    centroid is exact. The residual is that quadrature error, about 2e-5 rad: tolerance 1e-4 rad.
    The cut-off τ maps to fuzzylite's Threshold activation, so sub-τ rules agree too.
    pyfuzzylite has an environment of its own (the `fll` extra pins numpy < 2): .ci/run runs it there."""
    fl = pytest.importorskip("fuzzylite")
    rng = np.random.default_rng(8)
    checked = steering = 0
    rule_sets = [random_rule_set(rng, int(rng.integers(1, 60))) for _ in range(8)]
    out = tmp_path / "best.fll"
    animat("export", run, "--format", "fll", "-o", out)
    rule_sets.append(np.array(__import__("json").loads((run / "best.json").read_text())["rules"]))
    for rules in rule_sets:
        text = out.read_text() if rules is rule_sets[-1] else to_fll(rules)
        engine = fl.FllImporter().from_string(text)
        ctl = FuzzyController(rules)
        for d in rng.uniform(-0.5, 5.5, (60, 5)):
            for variable, value in zip(engine.input_variables, d):
                variable.value = float(value)
            engine.process()
            theirs = float(np.asarray(engine.output_variables[0].value).item())
            ours = float(ctl.steer(d))
            assert theirs == pytest.approx(ours, abs=1e-4)
            checked += 1
            steering += ours != 0
    assert checked == 540 and steering > 200


def test_fcl_carries_the_controller():
    rules = np.array([[1, 2, 3, 1, 2, 13], [3, 3, 3, 3, 3, 1]])
    text = to_fcl(rules)
    assert text.startswith("FUNCTION_BLOCK animat") and text.rstrip().endswith("END_FUNCTION_BLOCK")
    assert text.count("FUZZIFY ") == 5 + 1 and "DEFUZZIFY steer" in text
    assert (
        "AND : PROD;" in text and "ACT : MIN;" in text and "ACCU : MAX;" in text and "METHOD : COG;" in text
    )
    assert "RULE 1 : IF front IS near AND left45 IS medium AND left90 IS far" in text
    assert "THEN steer IS mf13;" in text and "RULE 2 :" in text and "cut-off" in text
    assert "TERM near := (0.000000, 1) (2.500000, 0);" in text


def shown_generations(lines: list[str]) -> list[int]:
    """The generation numbers of the monitor's generation lines, in order."""
    return [int(line.split(" gen ")[1].split()[0]) for line in lines if " gen " in line]


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_monitor_follows_a_live_run(tmp_path, router, namespace, workers):
    workers(1)
    args = ["--maze", "warehouse", "--generations", "400", "--connect", router, "--namespace", namespace]
    coordinator = spawn("evolve", *args, "--json", "--out", tmp_path / "watched")
    monitor = None
    try:
        for _ in range(2):  # generations 0 and 1 are done before the monitor starts: it must ask for them
            assert coordinator.stdout.readline(), coordinator.stderr.read()
        monitor = spawn("monitor", "--run", "watched", "--connect", router, "--namespace", namespace)
        lines = []
        while len(lines) < 6:
            line = monitor.stdout.readline()
            assert line, monitor.stderr.read()
            lines.append(line)
        coordinator.send_signal(signal.SIGINT)
        assert coordinator.wait(timeout=60) == 130
        out, err = rest_of_output(monitor, timeout=60)
        assert monitor.returncode == 0, (err, out)
    finally:
        stop_processes([p for p in (coordinator, monitor) if p is not None])
    lines += out.splitlines()
    generations = shown_generations(lines)
    assert generations == list(range(len(generations))), lines  # history then live: no gaps, no repeats
    assert len(generations) >= 6 and lines[-1].strip() == "watched  stopped"
    # only the monitor's own lines: zenoh's log (to stdout, e.g. an "Unknown token" ERROR as a run's
    # token goes) once landed here, after the last line, about once in 45 runs
    assert all(line.startswith("watched  ") for line in lines), lines


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_monitor_reports_a_run_whose_coordinator_was_killed(tmp_path, router, namespace, workers):
    workers(1)
    args = ["--maze", "warehouse", "--generations", "400", "--connect", router, "--namespace", namespace]
    coordinator = spawn("evolve", *args, "--quiet", "--out", tmp_path / "killed")
    monitor = spawn(
        "monitor", "--run", "killed", "--give-up", "600", "--connect", router, "--namespace", namespace
    )
    try:
        while " gen    2 " not in (line := monitor.stdout.readline()):
            assert line, monitor.stderr.read()
        coordinator.kill()
        out, err = rest_of_output(monitor, timeout=60)  # long before --give-up
    finally:
        stop_processes([coordinator, monitor])
    assert monitor.returncode == 1, err
    assert out.splitlines()[-1] == "killed  gone (its coordinator left without an end status)"


def _record(generation: int) -> dict:
    return {
        "generation": generation,
        "evaluations": 40 * (generation + 1),
        "best": 1.0 + generation,
        "mean": 0.5,
        "worst": 0.0,
        "collided": 3,
        "adequate": False,
        "wall_time": 0.02,
    }


@pytest.mark.parametrize("kept", [True, False], ids=["end-status-fills-the-gap", "gap-named"])
def test_monitor_recovers_records_its_subscription_missed(router, namespace, session, kept):
    """Generations 3..5 never reach the monitor live and the run's history is gone when it notices:
    the end status carries them; if it does not, the monitor says which are missing."""
    publisher = RunPublisher(session, namespace, "lost", {"algorithm": "pitt1"})
    for g in range(3):
        publisher.record(_record(g))
    monitor = spawn("monitor", "--run", "lost", "--connect", router, "--namespace", namespace)
    try:
        for g in range(3):  # from the history
            assert f" gen    {g} " in monitor.stdout.readline(), monitor.stderr.read()
        live = session.declare_publisher(run_key(namespace, "lost", "generation"))
        deadline = time.monotonic() + 30
        while not live.matching_status.matching:  # the monitor's subscription has reached this session
            assert time.monotonic() < deadline
            time.sleep(0.05)
        live.undeclare()
        publisher.records.extend(_record(g) for g in range(3, 6))  # published while nobody listened
        publisher.close()
        if not kept:
            del publisher.records[3:6]
        publisher.record(_record(6))
        publisher.status("stopped", generation=7)
        out, err = rest_of_output(monitor, timeout=60)
    finally:
        stop_processes([monitor])
    assert monitor.returncode == 0, err
    shown = shown_generations(out.splitlines())
    assert shown == ([3, 4, 5, 6] if kept else [6]) and out.splitlines()[-1] == "lost  stopped"
    assert ("generations 3..5 missed" in err) == (not kept)


def test_export_and_rules_errors(tmp_path):
    proc = animat(
        "export", tmp_path / "nothing.json", "--format", "fll", "-o", tmp_path / "x.fll", check=False
    )
    assert proc.returncode == 2 and "no such rule set file" in proc.stderr


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_results_of_a_run_with_four_input_mfs(tmp_path):
    config = tmp_path / "four.toml"
    config.write_text("[fuzzy]\ninput_centres = [0.0, 1.0, 2.5, 5.0]\n[pitt1]\nn_input_mfs = 4\n")
    run = tmp_path / "four"
    animat("evolve", "--config", config, "--generations", 2, "--in-process", "--quiet", "--out", run)
    assert "IS mf" in animat("rules", run).stdout  # four input MFs have no near/medium/far names
    animat("show", run, "-o", tmp_path / "four.png")
    animat("export", run, "--format", "fll", "-o", tmp_path / "four.fll")
    assert "term: mf4 Ramp" in (tmp_path / "four.fll").read_text()
    assert animat("replay", run / "best.json", "--maze", "corridor", "-o", tmp_path / "r.png").returncode == 0
