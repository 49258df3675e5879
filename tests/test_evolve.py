import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python < 3.11
    import tomli as tomllib

import msgpack
import numpy as np
import pytest

from coordinator.cli import build_parser
from coordinator.engines.registry import ENGINES
from coordinator.evaluation.evaluate import InProcessEvaluator
from coordinator.evaluation.launch import free_loopback_port
from coordinator.runs.config import RunConfig, RunSettings, from_dict, load
from coordinator.runs.evolve import evolve, open_run, trial_spec
from coordinator.runs.rundir import RunDirectory
from coordinator.runs.session import record_network, restore_network
from tests.helpers import animat, fitness_columns, spawn


def test_run_directory_holds_config_records_best_and_checkpoint(tmp_path):
    out = tmp_path / "run"
    proc = animat(
        "evolve",
        "--algorithm",
        "pitt1",
        "--maze",
        "corridor",
        "--generations",
        4,
        "--seed",
        1,
        "--out",
        out,
        "--in-process",
    )
    assert "best fitness" in proc.stdout
    config = json.loads((out / "config.json").read_text())
    assert config["run"]["algorithm"] == "pitt1" and config["pitt1"]["population"] == 40
    assert config["maze"]["size"] == [4.0, 4.0] and config["robot"]["speed"] == 0.1
    records = [json.loads(line) for line in (out / "generations.jsonl").read_text().splitlines()]
    assert [r["generation"] for r in records] == [0, 1, 2, 3]
    assert [r["evaluations"] for r in records] == [40, 80, 120, 160]
    for r in records:
        assert r["worst"] <= r["median"] <= r["best"] and r["worst"] <= r["mean"] <= r["best"]
        assert 0 <= r["collided"] <= 40 and r["wall_time"] > 0
    best = json.loads((out / "best.json").read_text())
    assert best["trial"]["fitness"] == max(r["best"] for r in records)
    trajectory = np.load(out / "best_trajectory.npy")
    assert trajectory.dtype == np.float32 and trajectory.shape == (best["trial"]["steps"], 3)
    assert len(best["rules"]) == 50
    for g in range(4):
        gen = json.loads((out / "generations" / f"{g:04d}.json").read_text())
        assert gen["trial"]["fitness"] == records[g]["best"]
        assert np.load(out / "generations" / f"{g:04d}.npy").shape == (gen["trial"]["steps"], 3)
    assert RunDirectory(out).read_checkpoint()["engine"]["generation"] == 4


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_same_seed_same_generations_and_json_output(tmp_path):
    a = animat(
        "evolve",
        "--algorithm",
        "mich1",
        "--generations",
        6,
        "--seed",
        3,
        "--out",
        tmp_path / "a",
        "--in-process",
        "--json",
    )
    animat(
        "evolve",
        "--algorithm",
        "mich1",
        "--generations",
        6,
        "--seed",
        3,
        "--out",
        tmp_path / "b",
        "--in-process",
        "--quiet",
    )
    assert fitness_columns(tmp_path / "a") == fitness_columns(tmp_path / "b")
    printed = [json.loads(line) for line in a.stdout.splitlines()]
    assert [r["generation"] for r in printed] == list(range(6))
    other = animat(
        "evolve",
        "--algorithm",
        "mich1",
        "--generations",
        6,
        "--seed",
        4,
        "--out",
        tmp_path / "c",
        "--in-process",
        "--quiet",
    )
    assert other.returncode == 0 and fitness_columns(tmp_path / "c") != fitness_columns(tmp_path / "a")


def wait_for_records(proc, n):
    for _ in range(n):
        line = proc.stdout.readline()
        assert line, proc.stderr.read()


@pytest.mark.slow  # multi-process (the quick loop has none)
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143), (signal.SIGKILL, -9)])
def test_stopped_run_resumes_identically(tmp_path, sig, code):
    args = [
        "evolve",
        "--algorithm",
        "pitt1",
        "--maze",
        "warehouse",
        "--start",
        "closed",
        "--seed",
        5,
        "--in-process",
    ]
    animat(*args, "--generations", 12, "--out", tmp_path / "whole", "--quiet")
    proc = spawn(*args, "--generations", 12, "--out", tmp_path / "cut", "--json")
    wait_for_records(proc, 3)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    if sig != signal.SIGKILL:
        assert f"resume with: animat evolve --resume {tmp_path / 'cut'}" in err
    done = len(fitness_columns(tmp_path / "cut"))
    assert 3 <= done < 12, "the signal should land mid-run"
    animat("evolve", "--resume", tmp_path / "cut", "--in-process", "--quiet")
    assert fitness_columns(tmp_path / "cut") == fitness_columns(tmp_path / "whole")


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.25])
def test_ctrl_c_while_the_command_loads_exits_quietly(tmp_path, delay):
    """Ctrl-C from the moment animat's own imports run (numpy is being mapped) until the run starts.

    Before that, Python itself is starting (site): its KeyboardInterrupt there is not animat's to
    catch, so the signal waits for numpy to appear in the process's memory map, then ``delay``.
    """
    script = Path(sys.executable).with_name("animat")  # the console script, as a user runs it
    proc = subprocess.Popen(
        [script, "evolve", "--in-process", "--generations", "300", "--out", tmp_path / "r", "--quiet"],
        stderr=subprocess.PIPE,
        text=True,
    )
    maps, deadline = Path(f"/proc/{proc.pid}/maps"), time.monotonic() + 60
    while "numpy" not in maps.read_text():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.001)
    time.sleep(delay)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err


def test_resume_drops_records_written_after_the_last_checkpoint(tmp_path):
    config = from_dict({"run": {"generations": 3, "seed": 2}})
    run_dir = RunDirectory(tmp_path / "run")
    config, engine, totals = open_run(run_dir, config)
    evaluator = InProcessEvaluator(trial_spec(config))
    evolve(run_dir, config, engine, totals, evaluator)
    reference = fitness_columns(run_dir.path)
    checkpoint = run_dir.checkpoint_path.read_bytes()
    config5 = from_dict(run_dir.config(), {"generations": 5})
    _, engine, totals = open_run(run_dir, None, generations=5)
    evolve(run_dir, config5, engine, totals, evaluator)
    run_dir.checkpoint_path.write_bytes(checkpoint)  # as if killed after writing records 3, 4
    config, engine, totals = open_run(run_dir, None, generations=5)
    assert len(fitness_columns(run_dir.path)) == 3
    evolve(run_dir, config, engine, totals, evaluator)
    whole = RunDirectory(tmp_path / "whole")
    c5 = RunConfig(run=RunSettings(generations=5, seed=2))
    _, e5, t5 = open_run(whole, c5)
    evolve(whole, c5, e5, t5, evaluator)
    assert fitness_columns(run_dir.path) == fitness_columns(whole.path)
    assert fitness_columns(run_dir.path)[:3] == reference


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_until_adequate_and_target_fitness_stop_early(tmp_path):
    proc = animat(
        "evolve",
        "--generations",
        30,
        "--seed",
        2,
        "--until-adequate",
        "--out",
        tmp_path / "a",
        "--in-process",
        "--quiet",
    )
    assert "stopped by the adequate rule set" in proc.stdout
    first = int(proc.stdout.split("first adequate at generation ")[1].split()[0])
    adequate = json.loads((tmp_path / "a" / "adequate.json").read_text())
    assert adequate["generation"] == first and not adequate["trial"]["collided"]
    assert adequate["trial"]["steps"] == 2000
    records = [json.loads(line) for line in (tmp_path / "a" / "generations.jsonl").read_text().splitlines()]
    assert records[-1]["adequate"] and not any(r["adequate"] for r in records[:-1])
    proc = animat(
        "evolve",
        "--generations",
        30,
        "--seed",
        2,
        "--target-fitness",
        3.0,
        "--out",
        tmp_path / "t",
        "--in-process",
        "--quiet",
    )
    records = [json.loads(line) for line in (tmp_path / "t" / "generations.jsonl").read_text().splitlines()]
    assert records[-1]["best"] >= 3.0 and all(r["best"] < 3.0 for r in records[:-1])


@pytest.mark.slow
def test_pitt1_learns_the_corridor_within_20_generations():
    found = []
    for seed in range(6):
        config = from_dict({"run": {"generations": 20, "seed": seed}})
        engine = config.make_engine()
        evaluator = InProcessEvaluator(trial_spec(config))
        found.append(_first_adequate(config, engine, evaluator))
    assert sum(g is not None for g in found) >= 5, found
    assert sum(g is not None and g > 0 for g in found) >= 2, f"learning, not luck: {found}"


def _first_adequate(config, engine, evaluator):
    from coordinator.engines.operators import trial_seeds
    from shared.sim import is_adequate

    for generation in range(config.run.generations):
        candidates = engine.ask()
        results = evaluator.evaluate(candidates, trial_seeds(config.run.seed, generation, len(candidates)))
        if any(is_adequate(r, config.maze) for r in results):
            return generation
        engine.tell(results)
    return None


@pytest.mark.parametrize("credit", ["zcs", "paper"])
def test_a_resumed_mich1_run_equals_an_unstopped_one(tmp_path, credit):
    doc = {"run": {"algorithm": "mich1", "seed": 3, "maze": "warehouse", "start": "closed"}}
    doc["mich1"] = {"credit": credit}

    def run(name, generations, resume=False):
        run_dir = RunDirectory(tmp_path / name)
        fresh = None if resume else from_dict(doc, {"generations": generations})
        config, engine, totals = open_run(run_dir, fresh, generations=generations if resume else None)
        evolve(run_dir, config, engine, totals, InProcessEvaluator(trial_spec(config)))
        return run_dir

    whole = run("whole", 12)
    run("cut", 5)
    cut = run("cut", 12, resume=True)
    assert fitness_columns(cut.path) == fitness_columns(whole.path)
    a, b = whole.read_checkpoint()["engine"], cut.read_checkpoint()["engine"]
    assert a == b and len(a["strength"]) == 200


@pytest.mark.parametrize("name", ENGINES)
def test_every_engine_runs_and_resumes_identically_in_process(tmp_path, name):
    small = {k: 6 for k in ("population", "rules") if k in ENGINES[name].settings}
    doc = {
        "run": {"algorithm": name, "seed": 5},
        name: {**small, **({"parents": 2} if name == "mich1" else {})},
    }

    def run(where, generations, resume=False):
        run_dir = RunDirectory(tmp_path / where)
        fresh = None if resume else from_dict(doc, {"generations": generations})
        config, engine, totals = open_run(run_dir, fresh, generations=generations if resume else None)
        evolve(run_dir, config, engine, totals, InProcessEvaluator(trial_spec(config)))
        return run_dir

    whole = run("whole", 2)
    run("cut", 1)
    cut = run("cut", 2, resume=True)
    assert fitness_columns(cut.path) == fitness_columns(whole.path) and len(fitness_columns(cut.path)) == 2
    assert whole.read_checkpoint()["engine"] == cut.read_checkpoint()["engine"]


@pytest.mark.slow
def test_mich1_improves_its_best_fitness_over_30_generations():
    from coordinator.engines.operators import trial_seeds

    improved = 0
    for seed in range(5):
        config = from_dict({"run": {"algorithm": "mich1", "seed": seed}})
        engine = config.make_engine()
        evaluator = InProcessEvaluator(trial_spec(config))
        fitness = []
        for generation in range(31):
            results = evaluator.evaluate(engine.ask(), trial_seeds(seed, generation, 1))
            fitness.append(results[0].fitness)
            engine.tell(results)
        improved += max(fitness[1:]) > fitness[0]
    assert improved >= 4


@pytest.mark.parametrize(
    "toml, message",
    [
        ("[pitt1]\npopsize = 4\n", "unknown key pitt1.popsize"),
        ("[pitt1]\npopulation = -3\n", "pitt1.population must be a positive integer"),
        ("[pitt1]\nmutation = 1.5\n", r"pitt1.mutation is a probability and must lie in \[0, 1\]"),
        ("[run]\nmaze = 'attic'\n", "attic: neither a built-in maze"),
        ("[run]\nmaze = 'warehouse'\nstart = 'roof'\n", "unknown start 'roof'"),
        ("[colour]\nx = 1\n", r"unknown section \[colour\]"),
        ("[robot]\nspeed = -1.0\n", "robot speed must be positive"),
        ("nonsense", "not valid TOML"),
        ("run = 3\n", r"\[run\] must be a table"),
        ("[run]\ntarget_fitness = 'far'\n", "run.target_fitness must be a number"),
        ("[run]\nmaze = 3\n", "run.maze must be a built-in maze name or a maze file path"),
        ("[mich1]\nparentz = 3\n", "unknown key mich1.parentz"),
    ],
)
def test_bad_config_fails_before_any_work(tmp_path, toml, message):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    proc = animat("evolve", "--config", path, "--out", tmp_path / "run", "--in-process", check=False)
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1 and str(path) in proc.stderr

    assert re.search(message, proc.stderr), proc.stderr
    assert not (tmp_path / "run").exists()


def test_documented_example_config_is_every_default():
    docs = Path(__file__).parents[1] / "docs"
    example = (docs / "example.toml").read_text()
    section = (docs / "config.md").read_text().split("## Complete example")[1]
    block = section.split("```toml\n")[1].split("```")[0]
    assert block in example  # config.md shows the file's text
    assert load(docs / "example.toml").to_dict() == RunConfig().to_dict()
    shown = tomllib.loads(block)
    engines = {name: from_dict({"run": {"algorithm": name}}).to_dict()[name] for name in ENGINES}
    defaults = {**RunConfig().to_dict(), **engines}
    for section in (*ENGINES, "robot", "fuzzy", "trial"):
        assert set(shown[section]) == set(defaults[section]), section  # every key, none left out
    unset = {k for k, v in defaults["run"].items() if v is None} | {"generations"}  # by algorithm: commented
    assert set(shown["run"]) == set(defaults["run"]) - unset


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_missing_config_and_existing_run_directory(tmp_path):
    proc = animat("evolve", "--config", tmp_path / "absent.toml", "--in-process", check=False)
    assert proc.returncode == 2 and "absent.toml: no such config file" in proc.stderr
    animat("evolve", "--generations", 1, "--out", tmp_path / "r", "--in-process", "--quiet")
    proc = animat("evolve", "--generations", 1, "--out", tmp_path / "r", "--in-process", check=False)
    assert proc.returncode == 2 and "already holds a run" in proc.stderr


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_an_unreachable_network_fails_in_one_line_within_seconds_and_leaves_no_directory(tmp_path):
    unreachable = f"tcp/127.0.0.1:{free_loopback_port()}"
    started = time.monotonic()
    proc = animat("evolve", "--connect", unreachable, "--out", tmp_path / "r", check=False)
    assert time.monotonic() - started < 15  # the default --wait-router is 5 s
    assert proc.returncode == 2 and proc.stderr.splitlines() == [
        f"animat: error: coordinator: nothing answers at {unreachable}: is a zenoh router there? "
        "(tried for 5 s; --wait-router S waits longer)"
    ]
    assert not (tmp_path / "r").exists()


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_a_start_that_failed_leaves_a_directory_the_next_try_reuses(tmp_path):
    (tmp_path / "r" / "generations").mkdir(parents=True)
    (tmp_path / "r" / "config.json").write_text("{}")  # as a first attempt killed before generation 0
    (tmp_path / "r" / "generations" / "0042.json").write_text("{}")  # might leave
    animat("evolve", "--generations", 2, "--out", tmp_path / "r", "--in-process", "--quiet")
    assert [c[0] for c in fitness_columns(tmp_path / "r")] == [0, 1]
    assert sorted(p.name for p in (tmp_path / "r" / "generations").iterdir()) == [
        "0000.json", "0000.npy", "0001.json", "0001.npy",
    ]  # fmt: skip


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_resume_refuses_a_lost_or_corrupt_checkpoint(tmp_path):
    animat("evolve", "--generations", 3, "--out", tmp_path / "r", "--in-process", "--quiet")
    checkpoint = tmp_path / "r" / "checkpoint.msgpack"
    good = checkpoint.read_bytes()
    checkpoint.write_bytes(good[:20])
    proc = animat("evolve", "--resume", tmp_path / "r", "--in-process", check=False)
    assert proc.returncode == 2
    assert (
        proc.stderr.strip()
        == f"animat: error: {checkpoint}: not a readable checkpoint (Unpack failed: incomplete input)"
    )
    checkpoint.write_bytes(msgpack.packb({"version": 1}))
    proc = animat("evolve", "--resume", tmp_path / "r", "--in-process", check=False)
    assert proc.returncode == 2 and "checkpoint version 1 not supported" in proc.stderr
    checkpoint.unlink()
    proc = animat("evolve", "--resume", tmp_path / "r", "--in-process", check=False)
    assert proc.returncode == 2 and f"{checkpoint} is missing" in proc.stderr
    assert len(fitness_columns(tmp_path / "r")) == 3  # nothing recorded was lost


def test_a_run_resumes_in_the_process_that_ran_it(tmp_path):
    config = from_dict({"run": {"generations": 2, "seed": 1}})
    config, engine, totals = open_run(RunDirectory(tmp_path / "r"), config)
    evaluator = InProcessEvaluator(trial_spec(config))
    evolve(RunDirectory(tmp_path / "r"), config, engine, totals, evaluator)
    again = RunDirectory(tmp_path / "r")  # a new object on the same path: the lock is this process's
    config, engine, totals = open_run(again, None, generations=3)
    evolve(again, config, engine, totals, evaluator)
    assert [c[0] for c in fitness_columns(tmp_path / "r")] == [0, 1, 2]


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_a_run_directory_in_use_is_refused(tmp_path):
    animat("evolve", "--generations", 1, "--out", tmp_path / "r", "--in-process", "--quiet")
    RunDirectory(tmp_path / "r").lock()  # as a coordinator running it would
    for args in (["--resume", tmp_path / "r"], ["--out", tmp_path / "r"]):
        proc = animat("evolve", *args, "--generations", 2, "--in-process", check=False)
        assert proc.returncode == 2 and f"{tmp_path / 'r'} is in use by another animat evolve" in proc.stderr
    assert len(fitness_columns(tmp_path / "r")) == 1


@pytest.mark.parametrize(
    "flag, message",
    [
        (["--workers", "-1"], "--workers must be positive"),
        (["--batch-size", "0"], "--batch-size must be positive"),
        (["--timeout", "0"], "--timeout must be positive"),
        (["--wait-workers", "-5"], "--wait-workers must be zero or more"),
    ],
)
def test_bad_numeric_flags_fail_at_once(tmp_path, flag, message):
    proc = animat("evolve", *flag, "--out", tmp_path / "run", check=False, timeout=60)
    assert proc.returncode == 2 and message in proc.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_credit_flag_picks_the_mich1_credit(tmp_path):
    animat("evolve", "--algorithm", "mich1", "--credit", "paper", "--generations", 2, "--out", tmp_path / "p",
           "--in-process", "--quiet")  # fmt: skip
    assert json.loads((tmp_path / "p" / "config.json").read_text())["mich1"]["credit"] == "paper"
    animat("evolve", "--algorithm", "mich1", "--generations", 2, "--out", tmp_path / "d",
           "--in-process", "--quiet")  # fmt: skip
    assert json.loads((tmp_path / "d" / "config.json").read_text())["mich1"]["credit"] == "zcs"
    proc = animat("evolve", "--credit", "paper", "--out", tmp_path / "x", "--in-process", check=False)
    assert proc.returncode == 2 and "--credit applies to mich1 only" in proc.stderr


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_resume_refuses_flags_that_define_another_run_and_a_finished_run_starts_nothing(tmp_path):
    run = tmp_path / "a-run-directory-with-a-name-long-enough-to-pass-the-eighty-columns-of-a-pipe"
    proc = animat("evolve", "--maze", "warehouse", "--generations", 2, "--out", run, "--in-process")
    assert f"run directory {run}\n" in proc.stderr  # piped: one line, not wrapped at 80 columns
    for flags, message in [
        (["--maze", "corridor"], "--maze cannot change a resumed run"),
        (["--seed", "3"], "--seed cannot change a resumed run"),
        (["--algorithm", "mich1"], "--algorithm cannot change a resumed run"),
        (["--out", tmp_path / "elsewhere"], "--out cannot change a resumed run"),
    ]:
        proc = animat("evolve", "--resume", run, *flags, "--in-process", check=False)
        assert proc.returncode == 2 and message in proc.stderr, proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    # the run's own settings repeated are fine; without --in-process: no worker is started for nothing
    proc = animat("evolve", "--resume", run, "--maze", "warehouse", "--start", "open", "--seed", 0)
    assert proc.stderr.strip().splitlines() == [
        f"{run}: finished: 2 generations done, the limit is 2 (a larger --generations goes on); "
        "nothing to resume"
    ]
    animat("evolve", "--resume", run, "--generations", 3, "--in-process", "--quiet")
    assert [c[0] for c in fitness_columns(run)] == [0, 1, 2]


def test_a_resume_given_network_flags_uses_them_over_the_recorded_network_and_says_so(tmp_path):
    started = build_parser().parse_args(["evolve", "--connect", "tcp/10.0.0.1:7447", "--namespace", "lab"])
    record_network(tmp_path, started)
    said: list[str] = []
    bare = build_parser().parse_args(["evolve", "--resume", str(tmp_path)])
    restore_network(tmp_path, bare, said.append)
    assert (bare.connect, bare.namespace) == (["tcp/10.0.0.1:7447"], "lab")
    other = build_parser().parse_args(["evolve", "--resume", str(tmp_path), "--connect", "tcp/10.0.0.2:7447"])
    restore_network(tmp_path, other, said.append)
    assert (other.connect, other.namespace) == (["tcp/10.0.0.2:7447"], "animat")
    assert said == [
        f"animat: resuming on the network {tmp_path} recorded: --connect tcp/10.0.0.1:7447 --namespace lab",
        f"animat: resuming on the network the flags name, not the one {tmp_path} recorded "
        "(--connect tcp/10.0.0.1:7447 --namespace lab)",
    ]
