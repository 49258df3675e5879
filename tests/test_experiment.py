"""``animat experiment`` and ``animat report``: the spec format, the runs, resume, failure, statistics."""

from __future__ import annotations

import json
import math
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest

from coordinator.results.report import small_sample_warnings
from coordinator.results.stats import proportion_ci, quantiles
from coordinator.results.summary import ArmFigures, RunSummary
from coordinator.runs import experiment_spec
from tests.conftest import wait_for_workers
from tests.helpers import animat, rest_of_output, spawn

TIMING = {"wall_time", "elapsed"}

SMALL = """
seeds = [1, 2]
[[arm]]
name = "pitt1-corridor"
algorithm = "pitt1"
maze = "corridor"
generations = 3
[arm.config]
pitt1 = { population = 6, rules = 20 }
[[arm]]
name = "mich1-corridor"
algorithm = "mich1"
maze = "corridor"
generations = 6
[arm.config]
mich1 = { rules = 40, parents = 10 }
"""


def write_spec(tmp_path: Path, text: str = SMALL, name: str = "small.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def report(path: Path) -> dict:
    return json.loads((path / "report.json").read_text())


def without_timing(path: Path) -> object:
    """A run-directory file's content with its timing fields dropped."""
    if path.suffix == ".npy":
        return np.load(path).tolist()
    if path.name == "generations.jsonl":
        return [
            {k: v for k, v in json.loads(line).items() if k not in TIMING}
            for line in path.read_text().splitlines()
        ]
    if path.suffix == ".msgpack":
        state = msgpack.unpackb(path.read_bytes(), raw=False)
        state.get("totals", {}).pop("elapsed", None)
        return state
    return path.read_bytes()


def run_files(run: Path) -> dict[str, object]:
    return {
        str(p.relative_to(run)): without_timing(p)
        for p in sorted(run.rglob("*"))
        if p.is_file() and p.name != ".lock"
    }


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "seeds = 2\nsed = 1\n[[arm]]\nname = 'a'\n",
            "s.toml: unknown key sed (known: name, seeds, compare, arm)",
        ),
        ("seeds = 2\n[[arm]]\nname = 'a'\nmaz = 'corridor'\n", "s.toml: arm a: unknown key maz (known: "),
        (
            "seeds = 2\n[[arm]]\nname = 'a'\n[arm.config]\npitt1 = { populaton = 4 }\n",
            "s.toml: arm a: unknown key pitt1.populaton (known: ",
        ),
        (
            "seeds = 2\n[[arm]]\nname = 'a'\n[[arm]]\nname = 'a'\n",
            "s.toml: arm a: the name is used by 2 arms",
        ),
        ("seeds = 2\n[[arm]]\nname = 'A b'\n", "s.toml: arm 1: name must match [a-z0-9-]+, got 'A b'"),
        ("seeds = 0\n[[arm]]\nname = 'a'\n", "s.toml: seeds must be a positive count"),
        ("seeds = [1, 1]\n[[arm]]\nname = 'a'\n", "s.toml: seeds repeat: [1, 1]"),
        ("seeds = 3\n", "s.toml: no arms"),
        ("[[arm]]\nname = 'a'\n", "s.toml: no seeds"),
        ("seeds = 2\n[[arm]]\nname = 'a'\nmaze = 'nowhere'\n", "s.toml: arm a: "),
        ("seeds = 2\n[[arm]]\nname = 'a'\nstart = 'moon'\n", "s.toml: arm a: "),
        ("seeds = 2\n[[arm]]\nname = 'a'\n[arm.config.run]\nseed = 4\n", "s.toml: arm a: config run.seed"),
        ("seeds = 2\ncompare = [['a', 'b']]\n[[arm]]\nname = 'a'\n", "s.toml: compare: no arm 'b'"),
    ],
)
def test_bad_spec_is_one_line_naming_spec_arm_and_key(text, message):
    with pytest.raises(ValueError) as err:
        experiment_spec.parse(text, "s.toml")
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_bad_spec_fails_before_any_work(tmp_path):
    spec = write_spec(tmp_path, "seeds = 2\n[[arm]]\nname = 'a'\nmaz = 'corridor'\n")
    proc = animat("experiment", spec, "--in-process", "--out", tmp_path / "x", check=False)
    assert proc.returncode == 2
    assert (
        proc.stderr.startswith(f"animat: error: {spec}: arm a: unknown key maz")
        and proc.stderr.count("\n") == 1
    )
    assert not (tmp_path / "x").exists()


def test_builtin_specs_hold_the_papers_arms():
    paper = experiment_spec.load("paper")
    assert paper.seeds == tuple(range(1, 21)) and len(paper.arms) == 12
    limits = {a.name: a.config(1).run.generations for a in paper.arms}
    assert limits["pitt1-corridor"] == 50 and limits["mich1-warehouse-closed"] == 200
    credits = {a.name: a.config(1).engine.credit for a in paper.arms if a.name.startswith("mich1")}
    assert sorted(credits.values()) == ["paper"] * 3 + ["zcs"] * 3
    assert credits["mich1-paper-credit-warehouse-closed"] == "paper" and credits["mich1-corridor"] == "zcs"
    assert paper.arm("mich1-warehouse-open").config(3).run.start == "open"
    for maze in ("corridor", "warehouse-open", "warehouse-closed"):  # random search on Pitt1's budget
        pitt1, random = (paper.arm(f"{alg}-{maze}").config(1) for alg in ("pitt1", "random"))
        assert pitt1.run.generations * pitt1.engine.trials_per_generation == 2000
        assert random.run.generations * random.engine.trials_per_generation == 2000
        assert (f"pitt1-{maze}", f"random-{maze}") in paper.compare
    params = experiment_spec.load("paper-params")
    engines = {a.name: a.config(1).engine for a in params.arms}
    assert sorted(e.population for n, e in engines.items() if n.startswith("pitt1-p")) == [10, 40, 200]
    assert engines["mich1-parents-25"].parents == 25 and engines["mich1-rules-400"].rules == 400
    assert {a.config(1).maze.name for a in params.arms} == {"warehouse"}


def test_an_arm_that_validates_on_a_robot_is_refused_in_one_line_before_any_work(tmp_path):
    spec = write_spec(
        tmp_path, "seeds = 2\n[[arm]]\nname = 'a'\n[arm.config]\nrun = { validate_on = 'robot' }\n"
    )
    proc = animat("experiment", spec, "--in-process", "--out", tmp_path / "x", check=False)
    assert proc.returncode == 2
    assert proc.stderr.startswith("animat: error: arm a: run.validate_on: an experiment does not validate")
    assert proc.stderr.count("\n") == 1 and not (tmp_path / "x").exists()


@pytest.mark.slow
def test_an_experiment_quarantines_a_liar_and_resumed_on_its_network_gives_it_no_more_work(
    tmp_path, router, namespace, workers, session, rogues
):
    spec = write_spec(
        tmp_path,
        "seeds = [1]\n[[arm]]\nname = 'p'\nalgorithm = 'pitt1'\nmaze = 'corridor'\ngenerations = 8\n"
        "[arm.config]\npitt1 = { population = 6, rules = 20 }\n",
    )
    workers(1)
    rogues("liar", "lie")
    wait_for_workers(session, namespace, 2)
    out, run = tmp_path / "e", tmp_path / "e/runs/p-seed1"
    proc = spawn("experiment", spec, "--connect", router, "--namespace", namespace, "--out", out)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (run / "quarantine.jsonl").exists():
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = rest_of_output(proc, 60)
    assert proc.returncode == 130, err
    (liar,) = [json.loads(line) for line in (run / "quarantine.jsonl").open()]
    assert liar["worker"] == "liar"
    stopped_at = len((run / "generations.jsonl").read_text().splitlines())
    resumed = animat("experiment", "--resume", out)  # no network flags: the recorded network
    assert (
        f"resuming on the network {out} recorded: --connect {router} --namespace {namespace}"
        in resumed.stderr
    )
    assert len((run / "quarantine.jsonl").read_text().splitlines()) == 1  # not given work, not caught again
    records = [json.loads(line) for line in (run / "generations.jsonl").open()]
    assert len(records) == 8 and all("liar" not in r["evaluated_by"] for r in records[stopped_at:])


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_each_run_is_the_run_animat_evolve_makes(tmp_path):
    spec = write_spec(tmp_path)
    animat("experiment", spec, "--in-process", "--out", tmp_path / "exp")
    config = tmp_path / "c.toml"
    config.write_text("[mich1]\nrules = 40\nparents = 10\n")
    animat(
        "evolve", "--config", config, "--algorithm", "mich1", "--maze", "corridor", "--generations", "6",
        "--seed", "2", "--in-process", "--out", tmp_path / "evolve",
    )  # fmt: skip
    mine, theirs = run_files(tmp_path / "exp/runs/mich1-corridor-seed2"), run_files(tmp_path / "evolve")
    assert mine.keys() == theirs.keys() and "checkpoint.msgpack" in mine
    assert mine == theirs


@pytest.mark.slow  # learning runs
def test_a_random_search_arm_has_pitt1s_budget_and_is_compared_with_it(tmp_path):
    random_arm = SMALL.split("[[arm]]")[1].replace("pitt1", "random")
    text = SMALL.split('[[arm]]\nname = "mich1')[0] + "[[arm]]" + random_arm
    animat("experiment", write_spec(tmp_path, text), "--in-process", "--out", tmp_path / "exp")
    doc = report(tmp_path / "exp")
    a, b = doc["arms"]["pitt1-corridor"], doc["arms"]["random-corridor"]
    assert (b["algorithm"], b["runs"], b["trial_budget"]) == ("random", 2, a["trial_budget"])
    assert [(c["a"], c["b"]) for c in doc["comparisons"]] == [("pitt1-corridor", "random-corridor")]


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_report_has_the_keys_and_animat_report_rebuilds_it(tmp_path):
    spec = write_spec(tmp_path)
    animat("experiment", spec, "--in-process", "--out", tmp_path / "exp")
    doc = report(tmp_path / "exp")
    for arm in ("pitt1-corridor", "mich1-corridor"):
        a = doc["arms"][arm]
        for key in ("runs", "adequate_runs", "median_generations_to_adequate", "median_trials_to_adequate"):
            assert key in a
        assert a["runs"] == 2 and a["state"] == "ok"
        assert a["median_best_distance"] == pytest.approx(
            float(np.median([r["best_distance"] for r in a["per_run"].values()]))
        )
    assert [(c["a"], c["b"]) for c in doc["comparisons"]] == [("pitt1-corridor", "mich1-corridor")]
    (tmp_path / "exp/report.json").unlink()
    out = animat("report", tmp_path / "exp").stdout
    assert "report.json" in out and report(tmp_path / "exp") == doc
    for figure in ("best_distance.png", "trials_to_adequate.png"):
        assert (tmp_path / "exp" / figure).stat().st_size > 10_000
    md = (tmp_path / "exp/report.md").read_text()
    assert "| pitt1-corridor | pitt1 | corridor/left | 3 | 6 | 18 | 2/2 |" in md
    assert "| mich1-corridor | mich1, credit zcs | corridor/left | 6 | 1 | 6 | 2/2 |" in md
    assert "**Too few runs.**" in md and "no test can reach p < 0.05" in md


@pytest.mark.slow
def test_same_report_in_process_on_local_workers_and_over_a_router(tmp_path, router, namespace, workers):
    spec = write_spec(tmp_path)
    animat("experiment", spec, "--in-process", "--out", tmp_path / "a")
    animat("experiment", spec, "--workers", "2", "--out", tmp_path / "b")
    workers(2)
    animat("experiment", spec, "--connect", router, "--namespace", namespace, "--out", tmp_path / "c")
    assert report(tmp_path / "a") == report(tmp_path / "b") == report(tmp_path / "c")


@pytest.mark.slow
def test_stopped_experiment_resumes_keeping_finished_runs(tmp_path):
    text = SMALL.replace("generations = 6", "generations = 60")
    spec = write_spec(tmp_path, text)
    animat("experiment", spec, "--in-process", "--out", tmp_path / "whole")
    proc = spawn("experiment", spec, "--in-process", "--jobs", "1", "--out", tmp_path / "part")
    state = tmp_path / "part/experiment.json"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (state.exists() and json.loads(state.read_text())["runs"]):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = rest_of_output(proc, 60)
    assert proc.returncode == 130, err
    assert "resume with: animat experiment --resume" in err
    ended = json.loads(state.read_text())["runs"]
    assert list(ended) == ["pitt1-corridor-seed1"]
    kept = (tmp_path / "part/runs/pitt1-corridor-seed1/generations.jsonl").stat().st_mtime_ns
    animat("experiment", "--resume", tmp_path / "part", "--in-process")
    assert (tmp_path / "part/runs/pitt1-corridor-seed1/generations.jsonl").stat().st_mtime_ns == kept
    assert report(tmp_path / "part") == report(tmp_path / "whole")


@pytest.mark.slow
def test_an_arm_whose_runs_fail_is_reported_failed_and_the_others_go_on(tmp_path, router, namespace, workers):
    text = SMALL.replace("rules = 40, parents = 10", "rules = 400, parents = 10")
    spec = write_spec(tmp_path, text)
    workers(1, "--max-request-bytes", "8000")  # a 400-rule request is larger
    proc = animat(
        "experiment",
        spec,
        "--connect",
        router,
        "--namespace",
        namespace,
        "--out",
        tmp_path / "e",
        "--wait-workers",
        5,  # the refusing worker is quarantined; with no other worker the run fails after 5 s
        check=False,
    )
    assert proc.returncode == 1
    assert "animat: arm mich1-corridor failed:" in proc.stderr
    doc = report(tmp_path / "e")
    assert doc["arms"]["pitt1-corridor"]["runs"] == 2 and doc["arms"]["pitt1-corridor"]["state"] == "ok"
    failed = doc["arms"]["mich1-corridor"]
    assert failed["state"] == "failed" and failed["runs"] == 0 and "bytes" in failed["error"]
    assert "failed: " in (tmp_path / "e/report.md").read_text()


def test_quantiles_treat_never_as_infinite_and_ci_is_clopper_pearson():
    assert quantiles([1, 2, 3, 4, math.inf]) == [2, 3, 4]
    assert quantiles([1, math.inf, math.inf]) == [None, None, None]
    assert quantiles([1, 2, math.inf]) == [1.5, 2, None]
    lo, hi = proportion_ci(0, 2)
    assert lo == 0 and hi == pytest.approx(1 - 0.025**0.5)  # exact: 1 - (α/2)^(1/n)
    lo, hi = proportion_ci(16, 20)
    assert (lo, hi) == pytest.approx((0.5634, 0.9427), abs=1e-4)


def _runs(n: int) -> tuple[RunSummary, ...]:
    return tuple(RunSummary(f"r{i}", i, (1.0,)) for i in range(n))


def _figures(name: str, n: int) -> ArmFigures:
    return ArmFigures(name, "pitt1", "corridor", "left", 50, 40, 2.26, 5.66, runs=_runs(n))


@pytest.mark.parametrize(
    "n_a, n_b, warned", [(3, 3, True), (2, 3, True), (2, 20, False), (4, 4, False), (20, 20, False)]
)
def test_small_sample_warning_where_no_test_can_reach_significance(n_a, n_b, warned):
    arms = {"a": _figures("a", n_a), "b": _figures("b", n_b)}
    warnings = small_sample_warnings(arms, (("a", "b"),))
    assert bool(warnings) == warned
    if warned:
        assert warnings[0].startswith(f"a against b: with {n_a} and {n_b} runs no test can reach p < 0.05")


@pytest.mark.slow
def test_paper_claims_are_judged_on_real_runs_for_both_mich1_credits(tmp_path):
    from coordinator.evaluation.evaluate import InProcessEvaluator
    from coordinator.results.report import write_report
    from coordinator.runs.evolve import StopFlag, trial_spec
    from coordinator.runs.experiment import Experiment, run_all

    small = (
        (experiment_spec.BUILTIN_DIR / "paper.toml")
        .read_text()
        .replace("seeds = 20", "seeds = 2")
        .replace('"pitt1"\n', '"pitt1"\ngenerations = 2\n')
        .replace('algorithm = "mich1"\n', 'algorithm = "mich1"\ngenerations = 46\n')
    )
    exp = Experiment.create(tmp_path / "exp", experiment_spec.parse(small, "paper.toml"))
    run_all(exp, lambda c, run, quarantine: InProcessEvaluator(trial_spec(c)), 1, StopFlag())
    write_report(exp.path, figures=False)
    doc = report(exp.path)
    rows = {(c["key"], c["credit"]): c for c in doc["claims"]}
    assert ("C2", "zcs") in rows and ("C2", "paper") in rows and ("C1c", None) in rows
    assert rows[("C2", "paper")]["arms"]["mich1"] == "mich1-paper-credit-corridor"
    assert not any(c["measured"].startswith("missing arm") for c in doc["claims"])
    assert rows[("C4c", None)]["verdict"] == "untested"  # 2 generations: no generation 8
    open_runs = doc["arms"]["mich1-warehouse-open"]["per_run"].values()
    assert all(isinstance(r["closed_start_adequate"], bool) for r in open_runs)  # replayed from closed
    assert doc["warnings"]
    md = (exp.path / "report.md").read_text()
    assert "| C2 | abstract, §6 | “In simpler environments Mich1" in md and "| paper |" in md


def test_report_md_uses_one_number_format_and_full_rows():
    from coordinator.results.numbers import count, metres, spread
    from coordinator.results.report_text import arms_table

    assert spread(2, [1.5, 2.5]) == "2 (1.5–2.5)" and spread(14, [11, 16.5]) == "14 (11–16.5)"
    assert spread(12.4, [11.9, 12.8], metres) == "12.40 (11.90–12.80)" and count(5.75) == "5.75"
    assert spread(None, [3, None]) == "never (3–never)"
    failed = {
        "algorithm": "mich1", "credit": "paper", "maze": "corridor", "start": "left", "generation_limit": 50,
        "trials_per_generation": 1, "trial_budget": 50, "state": "failed", "error": "a | b", "runs": 0,
    }  # fmt: skip
    header, rule, row = arms_table({"m": failed})
    assert row.startswith("| m | mich1, credit paper | corridor/left | 50 | 1 | 50 | failed: a \\| b |")
    assert row.replace("\\|", "").count("|") == header.count("|") == rule.count("|")
