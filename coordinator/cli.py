"""The ``animat`` command line: one sub-command a function, errors as one clear line."""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import NoReturn

import numpy as np

from coordinator.engines.mich1 import CREDITS
from coordinator.engines.registry import DEFAULT_ENGINE, ENGINES
from coordinator.evaluation import routing
from coordinator.evaluation.dispatch import EvaluationError
from coordinator.evaluation.evaluate import Interrupted
from coordinator.evaluation.launch import add_pool_arguments, add_router_arguments
from coordinator.flags import check_flags as _check_flags
from coordinator.flags import pool_options, timeouts_from
from coordinator.runs import experiment_cli
from shared import zenoh_config
from shared.maze import Maze
from shared.protocol import DEFAULT_NAMESPACE, MAX_REQUEST_BYTES, check_namespace, run_id_for
from shared.rules import random_rule_set
from shared.sim import run_trial
from worker.robot.cli import add_parsers as add_robot_parsers
from worker.serve import MAX_QUEUED, MAX_SECONDS
from worker.sim.backend import MAX_WORK

DEFAULT_MAZE = "corridor"
"""The maze of ``evolve``, ``trial`` and ``replay`` when none is given (config.RunSettings.maze)."""

DEFAULT_CAPACITY = 16
"""A worker's default batch bound: the coordinator sends at most this many candidates a request.
Batches of ~10 already amortize a query's round trip (benchmarks/distributed.py); more gains nothing."""


MAZE_HELP = (
    f"built-in maze name or maze JSON file (default: a run's rule set, its run's maze; else {DEFAULT_MAZE})"
)
RUN_DIR_HELP = "the directory of a running animat evolve: its network, namespace and run (no zenoh flags)"


def _version() -> str:
    try:
        return version("animat")
    except PackageNotFoundError:
        return "unknown"


def _trial_title(label: str, maze: Maze, start: str | None, result, dt: float) -> str:
    start = start or maze.default_start
    end = "collided" if result.collided else "no collision"
    return (
        f"{label}  {maze.name}/{start}\nfitness {result.fitness:.2f} m, D {result.distance:.2f} m, "
        f"{result.steps * dt:.1f} s survived ({end})"
    )


def cmd_trial(args: argparse.Namespace) -> int:
    """``trial`` and ``replay``: run a rule set (or a random one) on any maze and start.

    A rule set saved by a run is replayed with that run's robot, fuzzy system and trial length.
    """
    from coordinator.results.saved import load_saved

    _check_flags(args, positive=("rules",), non_negative=("seed",))

    maze = None if args.maze is None else Maze.resolve(args.maze)
    settings: dict = {}
    if args.random:
        rules, label = (
            random_rule_set(np.random.default_rng(args.seed), args.rules),
            f"random rule set {args.seed}",
        )
    elif args.rule_set:
        saved = load_saved(args.rule_set)
        rules, label = saved.rules, saved.name
        if saved.config is not None:
            c = saved.config
            settings = {"robot": c.robot, "fuzzy": c.fuzzy, "max_steps": c.trial.max_steps}
            maze = maze or c.maze
    else:
        raise ValueError("give a rule set file, or --random")
    maze = maze or Maze.resolve(DEFAULT_MAZE)
    start = args.start or maze.default_start
    result = run_trial(rules, maze, start=start, seed=args.seed, **settings)
    print(f"{maze.name}/{start}: {result.summary(settings.get('robot'))}")
    if args.output:
        from coordinator.results.figures import save_trial_figure

        robot = settings.get("robot")
        title = _trial_title(label, maze, start, result, robot.dt if robot else 0.1)
        print(f"wrote {save_trial_figure(maze, start, result, args.output, title, robot)}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from coordinator.results.figures import save_trial_figure
    from coordinator.results.saved import load_saved, step_strengths
    from shared.fuzzy import FuzzyController

    saved = load_saved(args.run, args.generation)
    if saved.config is None:
        raise ValueError(f"{args.run}: not a run directory (use 'animat replay' for a rule set file)")
    c = saved.config
    start = args.start or c.run.start
    result = saved.trial
    if result is None or not len(result.trajectory) or args.start not in (None, c.run.start):
        result = run_trial(
            saved.rules,
            c.maze,
            start=start,
            seed=result.seed if result else 0,
            robot=c.robot,
            fuzzy=c.fuzzy,
            max_steps=c.trial.max_steps,
        )
    activity = None
    if args.activity:
        activity = step_strengths(
            FuzzyController(saved.rules, c.fuzzy), c.maze, start, result.trajectory, c.robot
        )
    gen = "best" if saved.generation is None else f"generation {saved.generation}"
    title = _trial_title(f"{c.run.algorithm} {gen}", c.maze, start, result, c.robot.dt)
    out = args.output or f"{Path(args.run).name}-{args.generation}.png"
    path = save_trial_figure(c.maze, start, result, out, title, c.robot, rays=args.rays, activity=activity)
    print(f"wrote {path}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from coordinator.results.figures import fitness_labels, save_fitness_figure
    from coordinator.runs.rundir import RunDirectory

    runs, validations = {}, {}
    for label, run in zip(fitness_labels(args.runs), args.runs):
        records = RunDirectory(run).records()
        if not records:
            raise ValueError(f"{run}: no generations recorded (is it a run directory?)")
        runs[label] = records
        validations[label] = RunDirectory(run).validations()
    print(f"wrote {save_fitness_figure(runs, args.output, validations)}")
    return 0


def cmd_rules(args: argparse.Namespace) -> int:
    from coordinator.results.export import rule_words
    from coordinator.results.saved import load_saved
    from shared.fuzzy import FuzzySystem

    saved = load_saved(args.source, args.generation)
    system = saved.config.fuzzy if saved.config else FuzzySystem()
    activity = saved.trial.activity if saved.trial is not None else np.zeros(len(saved.rules))
    order = np.argsort(-activity, kind="stable")
    if saved.trial is None:
        print(f"# {saved.label}: no trial recorded, so no activity")
    else:
        print(f"# {saved.label}: activity = summed firing strength (>= cut-off) over its trial")
    shown = 0
    for r in order:
        if args.active_only and activity[r] <= 0:
            continue
        shown += 1
        print(f"{activity[r]:9.2f}  rule {r:>3}: {rule_words(saved.rules[r], system)}")
    print(f"# {shown} of {len(saved.rules)} rules shown")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from coordinator.results.export import to_fcl, to_fll
    from coordinator.results.saved import load_saved
    from shared.fuzzy import FuzzySystem

    saved = load_saved(args.source, args.generation)
    system = saved.config.fuzzy if saved.config else FuzzySystem()
    text = (to_fll if args.format == "fll" else to_fcl)(saved.rules, system)
    Path(args.output).write_text(text)
    print(f"wrote {args.output} ({args.format.upper()}, {len(saved.rules)} rules)")
    return 0


def cmd_maze_show(args: argparse.Namespace) -> int:
    from coordinator.results.figures import save_maze_figure

    maze = Maze.resolve(args.maze)
    print(f"wrote {save_maze_figure(maze, args.output)}")
    return 0


def _make_evaluator(
    args: argparse.Namespace, spec, stop, say, warn, run_dir, quarantine, evaluate_on="sim", reachable=None
):
    if args.in_process:
        from coordinator.evaluation.evaluate import InProcessEvaluator

        return InProcessEvaluator(spec)
    from coordinator.evaluation.launch import start_zenoh_evaluator

    return start_zenoh_evaluator(
        pool_options(args),
        spec,
        lambda: stop.requested,
        say,
        evaluate_on,
        reachable,
        warn=warn,
        quarantined=quarantine.known(),
        on_quarantine=quarantine,
        run_id=run_id_for(run_dir.path.name, zenoh_config.run_owner(args)),
    )


def cmd_evolve(args: argparse.Namespace) -> int:
    from coordinator.runs import config as run_config
    from coordinator.runs import session as run_session
    from coordinator.runs.evolve import StopFlag, evolve, open_run, trial_spec
    from coordinator.runs.progress import GenerationProgress
    from coordinator.runs.rundir import RunDirectory

    _check_flags(
        args,
        positive=(
            "workers",
            "batch_size",
            "timeout",
            "sim_timeout",
            "robot_timeout",
            "generations",
            "target_fitness",
            "validate_every",
        ),
        fractions=("verify_share",),
        non_negative=("wait_workers", "wait_router", "seed", "validate_wait"),
    )
    if args.resume:
        run_dir = RunDirectory(args.resume)
        _refuse_new_run_flags(args, run_config.from_dict(run_dir.config()))
        config, engine, totals = open_run(run_dir, None, generations=args.generations)
        done = _finished(config, engine, totals)
        if done:
            print(f"{run_dir.path}: {done}; nothing to resume", file=sys.stderr)
            return 0
        run_session.restore_network(run_dir.path, args, lambda message: print(message, file=sys.stderr))
        network = zenoh_config.uses_network(args)
        routing.check_reachable(config.run.evaluate_on, args.in_process, network, config.run.validate_on)
    else:
        overrides = {
            "algorithm": args.algorithm,
            "maze": args.maze,
            "start": args.start,
            "generations": args.generations,
            "seed": args.seed,
            "until_adequate": args.until_adequate or None,
            "target_fitness": args.target_fitness,
            "evaluate_on": args.evaluate_on,
            "validate_on": args.validate_on,
            "validate_every": args.validate_every,
        }
        config = run_config.load(args.config, overrides)
        if args.credit:
            config = run_config.with_credit(config, args.credit)
        s = config.run
        routing.check_reachable(
            s.evaluate_on, args.in_process, zenoh_config.uses_network(args), s.validate_on
        )
        start = s.start or config.maze.default_start
        stamp = time.strftime("%Y%m%d-%H%M%S")
        run_dir = RunDirectory(
            args.out or f"runs/{s.algorithm}-{config.maze.name}-{start}-seed{s.seed}-{stamp}"
        )
        run_dir.check_unused(probe=True)  # before any session or worker: refused at once
        engine = totals = None
    s = config.run
    start = s.start or config.maze.default_start
    first_generation = engine.generation if engine is not None else 0
    evaluator = publisher = validator = None
    endpoints: list[str] = []
    quarantine = run_session.Quarantine(run_dir, lambda: engine.generation)
    with run_session.stop_on_signals(StopFlag()) as stop:
        try:
            with GenerationProgress(s.generations, first_generation, args.quiet, args.json) as progress:

                def on_generation(record: dict) -> None:
                    progress(record)
                    if publisher is not None:
                        publisher.record(record)
                    if validator is not None:
                        validator.after_generation(record["generation"])

                try:
                    # the session first: a network that cannot be reached leaves no run directory behind
                    evaluator = _make_evaluator(
                        args,
                        trial_spec(config),
                        stop,
                        progress.say,
                        progress.warn,
                        run_dir,
                        quarantine,
                        s.evaluate_on,
                        endpoints.extend,
                    )
                    if engine is None:
                        config, engine, totals = open_run(run_dir, config)
                        run_session.record_network(run_dir.path, args)
                    progress.say(
                        f"{s.algorithm} on {config.maze.name}/{start}, seed {s.seed}: generations "
                        f"{engine.generation}..{s.generations - 1}, run directory {run_dir.path}"
                    )
                    if hasattr(evaluator, "session"):
                        from coordinator.evaluation.publish import RunPublisher

                        run_id = run_id_for(run_dir.path.name, zenoh_config.run_owner(args))
                        about = run_session.about(config)
                        publisher = RunPublisher(evaluator.session, args.namespace, run_id, about)
                        tls = {"tls": str(Path(args.tls).resolve())} if args.tls else {}  # its owner's bundle
                        run_dir.write_endpoint(
                            {"connect": endpoints, "namespace": args.namespace, "run": run_id, **tls}
                        )
                        quarantine.publish_to(publisher)
                        if s.validate_on is not None:
                            from coordinator.evaluation.validate import start_validator

                            validator = start_validator(
                                evaluator.session,
                                args.namespace,
                                trial_spec(config),
                                run_dir,
                                s.validate_on,
                                s.validate_every,
                                args.timeout,
                                timeouts_from(args),
                                lambda: stop.requested,
                                progress.say,
                                run_id,
                            )
                    outcome = evolve(run_dir, config, engine, totals, evaluator, stop, on_generation)
                    if validator is not None and outcome.reason != "stopped" and engine.generation > 0:
                        validator.after_generation(engine.generation - 1, last=True)
                except (Interrupted, zenoh_config.Stopped):
                    outcome = None
                except EvaluationError as exc:
                    if publisher is not None:
                        publisher.status("failed", error=str(exc))
                    raise
                if publisher is not None:
                    stopped = outcome is None or outcome.reason == "stopped"
                    publisher.status("stopped" if stopped else "finished", generation=engine.generation)
                if validator is not None:
                    finished = outcome is not None and outcome.reason != "stopped"
                    validator.close(args.validate_wait if finished else 0.0, lambda: stop.requested)
        finally:
            if validator is not None:
                validator.close(0.0)
            if publisher is not None:
                run_dir.clear_endpoint()
                publisher.close()
            if evaluator is not None:
                evaluator.close()
    if outcome is None or outcome.reason == "stopped":
        code = 128 + (stop.signal or signal.SIGINT)
        if engine is None:
            print("animat: stopped before the run started; nothing was written", file=sys.stderr)
            return code
        done = engine.generation
        print(
            f"animat: stopped after {done} generation{'s' * (done != 1)}; "
            f"resume with: animat evolve --resume {run_dir.path}",
            file=sys.stderr,
        )
        return code
    first = totals["first_adequate"]
    adequate = (
        f"first adequate at generation {first} ({run_dir.path / 'adequate.json'})"
        if first is not None
        else "no adequate rule set"
    )
    n, why = outcome.generation, run_session.STOP_REASONS[outcome.reason]
    print(
        f"{s.algorithm} {config.maze.name}/{start}: stopped by the {why} after {n} "
        f"generation{'s' * (n != 1)}, {totals['evaluations']} evaluations, {totals['elapsed']:.1f} s; "
        f"best fitness {outcome.best_fitness:.3f} m ({run_dir.path / 'best.json'}); {adequate}",
        file=sys.stderr if args.json else sys.stdout,
    )
    return 0


def _refuse_new_run_flags(args: argparse.Namespace, config) -> None:
    """With --resume, a flag that would define another run fails in one line (unless it repeats the
    run's own setting); --generations may extend the run."""
    saved = config.run
    for flag, given, kept in (
        ("--algorithm", args.algorithm, saved.algorithm),
        ("--maze", args.maze, saved.maze),
        ("--start", args.start, saved.start or config.maze.default_start),
        ("--seed", args.seed, saved.seed),
        ("--until-adequate", args.until_adequate or None, saved.until_adequate),
        ("--target-fitness", args.target_fitness, saved.target_fitness),
        ("--evaluate-on", args.evaluate_on, saved.evaluate_on),
        ("--validate-on", args.validate_on, saved.validate_on),
        ("--validate-every", args.validate_every, saved.validate_every),
        ("--credit", args.credit, getattr(config.engine, "credit", None)),
        ("--config", args.config, None),
        ("--out", args.out, None),
    ):
        if given is not None and given != kept:
            keeps = f" ({kept})" if kept is not None else ""
            raise ValueError(
                f"{flag} cannot change a resumed run: {args.resume} keeps its own settings{keeps}; "
                "drop the flag, or start a new run"
            )


def _finished(config, engine, totals: dict) -> str | None:
    """Why a run has nothing left to do, or None."""
    s = config.run
    if engine.generation >= s.generations:
        return (
            f"finished: {engine.generation} generations done, the limit is {s.generations} "
            "(a larger --generations goes on)"
        )
    if s.until_adequate and totals["first_adequate"] is not None:
        return f"stopped at its first adequate rule set (generation {totals['first_adequate']})"
    if s.target_fitness is not None and totals["best_fitness"] >= s.target_fitness:
        return f"reached its target fitness {s.target_fitness:g} m"
    return None


def cmd_worker(args: argparse.Namespace) -> int:
    from worker.cli import run_worker

    _check_flags(args, positive=("capacity", "max_request_bytes", "max_queued", "max_work", "max_seconds"))
    return run_worker(args)


def cmd_router(args: argparse.Namespace) -> int:
    from coordinator.evaluation.launch import run_router

    return run_router(args)


def _network_session(args: argparse.Namespace, what: str):
    """A session on the network the flags name; with none, the local router."""
    return zenoh_config.open_session(zenoh_config.config_or_local_router(args), wait=5, what=what)


def _from_run_directory(args: argparse.Namespace) -> None:
    """``monitor/workers RUN_DIR``: the network, namespace and run id a running run records there."""
    if args.run_dir is None:
        return
    from coordinator.runs.rundir import RunDirectory

    if zenoh_config.uses_network(args):
        raise ValueError(f"{args.run_dir}: a run directory names its own network: drop the zenoh flags")
    doc = RunDirectory(args.run_dir).endpoint()
    args.connect, args.namespace, args.tls = list(doc["connect"]), doc["namespace"], doc.get("tls")
    if getattr(args, "run", None) is None:
        args.run = doc["run"]


def cmd_monitor(args: argparse.Namespace) -> int:
    from coordinator.results.monitor import monitor

    _check_flags(args, positive=("give_up",))
    _from_run_directory(args)
    with _network_session(args, "monitor") as session:
        return monitor(session, args.namespace, args.run, args.give_up)


def cmd_workers(args: argparse.Namespace) -> int:
    import json

    from coordinator.evaluation.launch import list_workers

    _from_run_directory(args)
    with _network_session(args, "workers") as session:
        workers = list_workers(session, args.namespace)
    if args.json:
        for w in workers:
            print(json.dumps(w, allow_nan=False))
        return 0
    print(f"{'worker':<24} {'kind':<6} {'capacity':>8} {'host':<16} {'served':>8} {'busy':>5}  now")
    for w in workers:
        print(
            f"{w['worker_id']:<24} {w['kind']:<6} {w['capacity']:>8} {w['host']:<16} "
            f"{w.get('evaluations', '?'):>8} {str(w.get('busy', '?')):>5}  {routing.worker_activity(w)}"
        )
    print(f"{len(workers)} workers alive")
    for w in workers:
        for run, reason in sorted(w.get("quarantined", {}).items()):
            print(f"{w['worker_id']}: quarantined by run {run}: {reason}")
    return 0


def cmd_dashboard(args: argparse.Namespace) -> int:
    from coordinator.dashboard.serve import network_of, serve

    recorded = None if zenoh_config.uses_network(args) else network_of(args.directories)
    if recorded is not None:
        args.connect, args.namespace = recorded
    if args.directories and recorded is None and not zenoh_config.uses_network(args):
        return serve(args.directories, None, args.namespace, "no network", args.host, args.port, args.ros)
    network = ", ".join(args.connect or args.listen) or zenoh_config.LOCAL_ROUTER
    config = zenoh_config.config_or_local_router(args)
    return serve(args.directories, config, args.namespace, network, args.host, args.port, args.ros)


class _Parser(argparse.ArgumentParser):
    """Bad flags in one line naming the command and what is wrong (``-h`` shows the usage)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} -h)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="animat", description="Evolve fuzzy obstacle-avoidance controllers (Pitt1, Mich1).")
    parser.add_argument("--version", action="version", version=f"animat {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("trial", help="run one trial of a rule set and print its summary")
    p.add_argument("rule_set", nargs="?", help="rule set JSON file")
    p.add_argument("--random", action="store_true", help="use a random rule set (from --seed)")
    p.add_argument("--rules", type=int, default=50, help="rules in a random rule set (default 50)")
    p.add_argument("--maze", help=MAZE_HELP)
    p.add_argument("--start", help="named start (default: the maze's first)")
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the random rule set and sensor noise (default 0)"
    )
    p.add_argument("-o", "--output", help="also draw the trajectory to this image file")
    p.set_defaults(func=cmd_trial)

    p = sub.add_parser("evolve", help=f"evolve a rule base ({', '.join(ENGINES)})")
    p.add_argument(
        "--algorithm",
        choices=ENGINES,
        help=f"learning architecture (default {DEFAULT_ENGINE}): "
        + "; ".join(f"{name}, {e.summary}" for name, e in ENGINES.items()),
    )
    p.add_argument("--maze", help=f"built-in maze name or maze JSON file (default {DEFAULT_MAZE})")
    p.add_argument("--start", help="named start (default: the maze's first)")
    limits = ", ".join(f"{e.generations} for {name}" for name, e in ENGINES.items())
    p.add_argument("--generations", type=int, help=f"generation limit (default {limits})")
    p.add_argument("--seed", type=int, help="the run's seed (default 0)")
    p.add_argument("--config", help="TOML config file (docs/config.md); flags override its [run] keys")
    p.add_argument(
        "--out",
        help="run directory (default runs/ALGORITHM-MAZE-START-seedS-YYYYmmdd-HHMMSS, the start time)",
    )
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    p.add_argument(
        "--credit",
        choices=CREDITS,
        help="Mich1 credit assignment, replaces mich1.credit (default zcs; paper: the paper's activity × D)",
    )
    p.add_argument("--until-adequate", action="store_true", help="stop at the first adequate rule set")
    p.add_argument("--target-fitness", type=float, help="stop when a rule set reaches this fitness (m)")
    p.add_argument("--quiet", action="store_true", help="print only the final summary")
    p.add_argument("--json", action="store_true", help="print each generation's record as JSON on stdout")
    add_pool_arguments(p)
    routing.add_validation_arguments(p)
    p.set_defaults(func=cmd_evolve, own_signals=True)

    experiment_cli.add_parser(sub)

    p = sub.add_parser("worker", help="serve trial evaluations over zenoh")
    p.add_argument("--id", help="worker id, unique in the namespace (default HOST-PID)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default animat)")
    p.add_argument(
        "--capacity",
        type=int,
        default=DEFAULT_CAPACITY,
        help=f"most candidates in one request (default {DEFAULT_CAPACITY}); a worker runs its trials one "
        "at a time on one core, so start one worker per core",
    )
    p.add_argument("--exit-with-parent", type=int, metavar="PID", help=argparse.SUPPRESS)
    p.add_argument("--quiet", action="store_true", help="no lines on waiting, joining and leaving")
    p.add_argument(
        "--max-request-bytes",
        type=int,
        default=MAX_REQUEST_BYTES,
        help=f"largest request accepted (default {MAX_REQUEST_BYTES})",
    )
    p.add_argument(
        "--max-queued",
        type=int,
        default=MAX_QUEUED,
        help=f"most requests waiting; more get a retryable 'busy' reply (default {MAX_QUEUED})",
    )
    p.add_argument(
        "--max-work",
        type=float,
        default=MAX_WORK,
        help=f"most rule evaluations, and most ray-box tests, in one request (default {MAX_WORK:.0e})",
    )
    p.add_argument(
        "--max-seconds",
        type=float,
        default=MAX_SECONDS,
        metavar="S",
        help=f"abandon a request still running S s after it arrived (default {MAX_SECONDS:g})",
    )
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_worker, own_signals=True)

    p = sub.add_parser("router", help="run a zenoh router for runs that span hosts")
    add_router_arguments(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("monitor", help="follow live runs over zenoh: generations and workers")
    p.add_argument("run_dir", nargs="?", metavar="RUN_DIR", help=RUN_DIR_HELP)
    p.add_argument("--run", help="the run id (its directory name) to follow; exits when it ends")
    p.add_argument(
        "--give-up",
        type=float,
        default=60.0,
        metavar="S",
        help="with --run: exit 1 after S seconds with no news of the run (default 60)",
    )
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default animat)")
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_monitor)

    p = sub.add_parser("workers", help="list the workers alive now")
    p.add_argument("run_dir", nargs="?", metavar="RUN_DIR", help=RUN_DIR_HELP)
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default animat)")
    p.add_argument("--json", action="store_true", help="one JSON object per worker")
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_workers)

    p = sub.add_parser("dashboard", help="a live, read-only page of runs, workers, robots and experiments")
    p.add_argument("directories", nargs="*", metavar="DIR", help="run or experiment directories to show too")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8050, help="port to serve on (default 8050)")
    p.add_argument(
        "--ros",
        choices=("bridge", "rmw"),
        default="bridge",
        help="how robots' topics reach "
        "zenoh, for their live trial (default bridge; a robot on DDS alone is not drawn)",
    )
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default animat)")
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_dashboard)

    p = sub.add_parser("replay", help="run a saved rule set on any maze and start, and draw it")
    p.add_argument("rule_set", help="rule set JSON file (e.g. a run's best.json)")
    p.add_argument("--maze", help=MAZE_HELP)
    p.add_argument("--start", help="named start (default: the maze's first)")
    p.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    p.add_argument("-o", "--output", default="replay.png", help="image file (default replay.png)")
    p.set_defaults(func=cmd_trial, random=False, rules=50)

    p = sub.add_parser("show", help="draw a run's rule set and trajectory as the paper's figures")
    p.add_argument("run", help="run directory")
    p.add_argument("--generation", default="best", help="'best' (default) or a generation number")
    p.add_argument("--start", help="re-run the rule set from another start of the run's maze")
    p.add_argument("--rays", action="store_true", help="draw the five sensor rays at a few points")
    p.add_argument("--activity", action="store_true", help="colour the trajectory by the most active rule")
    p.add_argument("-o", "--output", help="image file, .png or .svg (default RUN-GENERATION.png)")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("plot", help="best / mean / worst fitness against generations and evaluations")
    p.add_argument("runs", nargs="+", help="one or more run directories, drawn on one figure")
    p.add_argument("-o", "--output", default="fitness.png", help="image file (default fitness.png)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("rules", help="a rule base in words, most active rule first")
    p.add_argument("source", help="run directory or rule set JSON file")
    p.add_argument("--generation", default="best", help="for a run: 'best' (default) or a generation")
    p.add_argument("--active-only", action="store_true", help="only rules that took part in the trial")
    p.set_defaults(func=cmd_rules)

    p = sub.add_parser("export", help="write a rule set as fuzzylite FLL or IEC 61131-7 FCL")
    p.add_argument("source", help="run directory or rule set JSON file")
    p.add_argument("--generation", default="best", help="for a run: 'best' (default) or a generation")
    p.add_argument(
        "--format",
        choices=("fll", "fcl"),
        required=True,
        help="fll: fuzzylite's FLL (carries the cut-off); fcl: IEC 61131-7 FCL (the cut-off as a comment)",
    )
    p.add_argument("-o", "--output", required=True, help="output file")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("maze", help="maze tools")
    maze_sub = p.add_subparsers(dest="maze_command", required=True, metavar="ACTION")
    p = maze_sub.add_parser("show", help="draw a maze with its starts")
    p.add_argument("maze", help="built-in maze name or maze JSON file")
    p.add_argument("-o", "--output", default="maze.png", help="image file (default maze.png)")
    p.set_defaults(func=cmd_maze_show)

    add_robot_parsers(sub)
    _describe(parser)
    return parser


def _describe(parser: argparse.ArgumentParser) -> None:
    """Give every sub-command's own help page its one-line summary as its description."""
    for action in parser._actions:  # argparse keeps the sub-command summaries only on the parent
        if isinstance(action, argparse._SubParsersAction):
            for summary in action._choices_actions:
                child = action.choices[summary.dest]
                child.description = child.description or summary.help
                _describe(child)


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if not getattr(args, "own_signals", False):  # else the command installs its handlers itself
            signal.signal(signal.SIGINT, signal.default_int_handler)
        if getattr(args, "namespace", None) is not None:
            check_namespace(args.namespace)
        return args.func(args)
    except BrokenPipeError:  # e.g. `animat rules RUN | head`: the reader left; not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ValueError, OSError, EvaluationError) as exc:
        print(f"animat: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    from coordinator import exit_on_interrupt

    signal.signal(signal.SIGINT, exit_on_interrupt)
    sys.exit(main())
