"""The ``animat`` command line: one sub-command a function, errors as one clear line."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from coordinator.dispatch import EvaluationError
from coordinator.evaluate import Interrupted
from shared import zenoh_config
from shared.maze import Maze
from shared.protocol import DEFAULT_NAMESPACE, MAX_REQUEST_BYTES
from shared.rules import load_rule_set, random_rule_set
from shared.sim import run_trial


def _version() -> str:
    try:
        return version("animat")
    except PackageNotFoundError:
        return "unknown"


def cmd_trial(args: argparse.Namespace) -> int:
    maze = Maze.resolve(args.maze)
    if args.random:
        rules = random_rule_set(np.random.default_rng(args.seed), args.rules)
    elif args.rule_set:
        rules = load_rule_set(args.rule_set)
    else:
        raise ValueError("give a rule set file, or --random")
    result = run_trial(rules, maze, start=args.start, seed=args.seed)
    start = args.start or next(iter(maze.starts))
    print(f"{maze.name}/{start}: {result.summary()}")
    if args.output:
        from coordinator.figures import save_maze_figure

        print(f"wrote {save_maze_figure(maze, args.output, result.trajectory)}")
    return 0


def cmd_maze_show(args: argparse.Namespace) -> int:
    from coordinator.figures import save_maze_figure

    maze = Maze.resolve(args.maze)
    print(f"wrote {save_maze_figure(maze, args.output)}")
    return 0


def _make_evaluator(args: argparse.Namespace, spec, stop, say):
    if args.in_process:
        from coordinator.evaluate import InProcessEvaluator

        return InProcessEvaluator(spec)
    from coordinator.launch import start_zenoh_evaluator

    return start_zenoh_evaluator(args, spec, lambda: stop.requested, say)


def cmd_evolve(args: argparse.Namespace) -> int:
    from coordinator import config as run_config
    from coordinator.evolve import StopFlag, evolve, open_run, trial_spec
    from coordinator.progress import GenerationProgress
    from coordinator.rundir import RunDirectory

    if args.resume:
        run_dir = RunDirectory(args.resume)
        config, engine, totals = open_run(run_dir, None, generations=args.generations)
    else:
        overrides = {
            "algorithm": args.algorithm,
            "maze": args.maze,
            "start": args.start,
            "generations": args.generations,
            "seed": args.seed,
            "until_adequate": args.until_adequate or None,
            "target_fitness": args.target_fitness,
        }
        config = run_config.load(args.config, overrides)
        s = config.run
        out = (
            args.out or f"runs/{s.algorithm}-{config.maze.name}-seed{s.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
        )
        run_dir = RunDirectory(out)
        config, engine, totals = open_run(run_dir, config)
    s = config.run
    start = s.start or next(iter(config.maze.starts))
    stop = StopFlag()

    def on_signal(signum: int, _frame: object) -> None:
        stop.signal = signum

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    evaluator = None
    try:
        with GenerationProgress(s.generations, engine.generation, args.quiet, args.json) as progress:
            progress.say(
                f"{s.algorithm} on {config.maze.name}/{start}, seed {s.seed}: generations "
                f"{engine.generation}..{s.generations - 1}, run directory {run_dir.path}"
            )
            evaluator = _make_evaluator(args, trial_spec(config), stop, progress.say)
            publish = getattr(evaluator, "publish", None)

            def on_generation(record: dict) -> None:
                progress(record)
                if publish is not None:
                    publish(run_dir.path.name, record)

            try:
                outcome = evolve(run_dir, config, engine, totals, evaluator, stop, on_generation)
            except Interrupted:
                outcome = None
    finally:
        if evaluator is not None:
            evaluator.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    if outcome is None or outcome.reason == "stopped":
        done = engine.generation
        print(
            f"animat: stopped after {done} generations; resume with: animat evolve --resume {run_dir.path}",
            file=sys.stderr,
        )
        return 128 + (stop.signal or signal.SIGINT)
    why = {"generations": "generation limit", "adequate": "adequate rule set", "target": "target fitness"}
    first = totals["first_adequate"]
    adequate = (
        f"first adequate at generation {first} ({run_dir.path / 'adequate.json'})"
        if first is not None
        else "no adequate rule set"
    )
    n = outcome.generation
    print(
        f"{s.algorithm} {config.maze.name}/{start}: stopped by the {why[outcome.reason]} after {n} "
        f"generation{'s' * (n != 1)}, {totals['evaluations']} evaluations, {totals['elapsed']:.1f} s; "
        f"best fitness {outcome.best_fitness:.3f} m ({run_dir.path / 'best.json'}); {adequate}",
        file=sys.stderr if args.json else sys.stdout,
    )
    return 0


def cmd_worker(args: argparse.Namespace) -> int:
    from worker.run import run_worker

    if args.capacity < 1:
        raise ValueError(f"--capacity must be at least 1, got {args.capacity}")
    return run_worker(args)


def cmd_router(args: argparse.Namespace) -> int:
    from coordinator.launch import run_router

    return run_router(args)


def cmd_workers(args: argparse.Namespace) -> int:
    import json

    from coordinator.launch import list_workers

    if not zenoh_config.uses_network(args):
        args.connect = ["tcp/127.0.0.1:7447"]
    with zenoh_config.open_session(zenoh_config.config_from_args(args), wait=5, what="workers") as session:
        workers = list_workers(session, args.namespace)
    if args.json:
        for w in workers:
            print(json.dumps(w))
        return 0
    print(f"{'worker':<24} {'kind':<6} {'capacity':>8} {'host':<16} {'served':>8} {'busy':>5}")
    for w in workers:
        print(
            f"{w['worker_id']:<24} {w['kind']:<6} {w['capacity']:>8} {w['host']:<16} "
            f"{w.get('evaluations', '?'):>8} {str(w.get('busy', '?')):>5}"
        )
    print(f"{len(workers)} workers alive")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="animat", description="Evolve fuzzy obstacle-avoidance controllers (Pitt1, Mich1)."
    )
    parser.add_argument("--version", action="version", version=f"animat {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("trial", help="run one trial of a rule set and print its summary")
    p.add_argument("rule_set", nargs="?", help="rule set JSON file")
    p.add_argument("--random", action="store_true", help="use a random rule set (from --seed)")
    p.add_argument("--rules", type=int, default=50, help="rules in a random rule set (default 50)")
    p.add_argument("--maze", default="warehouse", help="built-in maze name or maze JSON file")
    p.add_argument("--start", help="named start (default: the maze's first)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random rule set and sensor noise")
    p.add_argument("-o", "--output", help="also draw the trajectory to this image file")
    p.set_defaults(func=cmd_trial)

    p = sub.add_parser("evolve", help="evolve a rule base with Pitt1 or Mich1")
    p.add_argument("--algorithm", choices=("pitt1", "mich1"), help="learning architecture (default pitt1)")
    p.add_argument("--maze", help="built-in maze name or maze JSON file (default corridor)")
    p.add_argument("--start", help="named start (default: the maze's first)")
    p.add_argument("--generations", type=int, help="generation limit (default 50 for pitt1, 200 for mich1)")
    p.add_argument("--seed", type=int, help="the run's seed (default 0)")
    p.add_argument("--config", help="TOML config file (docs/config.md); flags override its [run] keys")
    p.add_argument("--out", help="run directory (default runs/ALGORITHM-MAZE-seedS-TIME)")
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    p.add_argument("--until-adequate", action="store_true", help="stop at the first adequate rule set")
    p.add_argument("--target-fitness", type=float, help="stop when a rule set reaches this fitness (m)")
    p.add_argument("--in-process", action="store_true", help="evaluate inside this process (no zenoh)")
    p.add_argument("--quiet", action="store_true", help="print only the final summary")
    p.add_argument("--json", action="store_true", help="print each generation's record as JSON on stdout")
    p.add_argument(
        "--workers", type=int, help="local worker processes when no zenoh network is given (default: cores)"
    )
    p.add_argument(
        "--namespace", default=DEFAULT_NAMESPACE, help="key prefix shared with the workers (default animat)"
    )
    p.add_argument(
        "--wait-workers", type=float, metavar="S", help="fail after S seconds with no worker (default: wait)"
    )
    p.add_argument(
        "--wait-router",
        type=float,
        default=30.0,
        metavar="S",
        help="retry opening the zenoh session for S seconds (default 30)",
    )
    p.add_argument("--batch-size", type=int, help="candidates per query (default: the worker's capacity)")
    p.add_argument("--timeout", type=float, metavar="S", help="seconds per query (default: by worker kind)")
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_evolve)

    p = sub.add_parser("worker", help="serve trial evaluations over zenoh")
    p.add_argument("--id", help="worker id, unique in the namespace (default HOST-PID)")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default animat)")
    p.add_argument("--capacity", type=int, default=16, help="most candidates per request (default 16)")
    p.add_argument(
        "--max-request-bytes",
        type=int,
        default=MAX_REQUEST_BYTES,
        help=f"largest request accepted (default {MAX_REQUEST_BYTES})",
    )
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_worker)

    p = sub.add_parser("router", help="run a zenoh router for runs that span hosts")
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_router)

    p = sub.add_parser("workers", help="list the workers alive now")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default animat)")
    p.add_argument("--json", action="store_true", help="one JSON object per worker")
    zenoh_config.add_arguments(p)
    p.set_defaults(func=cmd_workers)

    p = sub.add_parser("maze", help="maze tools")
    maze_sub = p.add_subparsers(dest="maze_command", required=True, metavar="ACTION")
    p = maze_sub.add_parser("show", help="draw a maze with its starts")
    p.add_argument("maze", help="built-in maze name or maze JSON file")
    p.add_argument("-o", "--output", default="maze.png", help="image file (default maze.png)")
    p.set_defaults(func=cmd_maze_show)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, OSError, EvaluationError) as exc:
        print(f"animat: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
