"""The ``animat`` command line: one sub-command a function, errors as one clear line."""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import PackageNotFoundError, version

import numpy as np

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
