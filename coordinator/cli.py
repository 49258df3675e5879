"""The ``animat`` command line: one sub-command a function, errors as one clear line."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from importlib.metadata import PackageNotFoundError, version

import numpy as np

from coordinator.evaluate import Interrupted
from shared.maze import Maze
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


def _make_evaluator(args: argparse.Namespace, spec):
    if args.in_process:
        from coordinator.evaluate import InProcessEvaluator

        return InProcessEvaluator(spec)
    from coordinator.dispatch import start_zenoh_evaluator

    return start_zenoh_evaluator(args, spec)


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
            evaluator = _make_evaluator(args, trial_spec(config))
            try:
                outcome = evolve(run_dir, config, engine, totals, evaluator, stop, progress)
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
    print(
        f"{s.algorithm} {config.maze.name}/{start}: best fitness {outcome.best_fitness:.3f} m after "
        f"{outcome.generation} generations, {totals['evaluations']} evaluations, {totals['elapsed']:.1f} s "
        f"({why[outcome.reason]}); best rule set {run_dir.path / 'best.json'}",
        file=sys.stderr if args.json else sys.stdout,
    )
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
    p.set_defaults(func=cmd_evolve)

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
    except (ValueError, OSError) as exc:
        print(f"animat: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
