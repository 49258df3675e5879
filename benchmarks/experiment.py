"""Experiment throughput: N local workers against one core in-process, on the same runs.

Usage: python benchmarks/experiment.py [--seeds S] [--workers N] [--repeats K] [--jobs J] [--paper]
Workload: the ``paper`` spec's six arms (Pitt1 and Mich1 on corridor,
warehouse/open, warehouse/closed, paper generation limits) on seeds 1..S.
Prints: trials/s of ``animat experiment --in-process`` (one core, one run at a
time) and of ``--workers N`` (runs interleaved on the pool), best of K
alternated repeats, their ratio against the target 0.9 × N, and the load
average (a shared machine's other work shows there). With --paper: the wall
time of the whole ``animat experiment paper`` (120 runs) on N local workers.
Wall times are the command's own (from its summary line: pool start included,
interpreter start not).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from coordinator.runs.experiment_spec import BUILTIN_DIR

SUMMARY = re.compile(r"(\d+) runs in ([\d.]+) s \((\d+) trials")


def experiment(args: list[str], out: Path) -> tuple[float, int]:
    """Run ``animat experiment`` with ``args`` into ``out``; (wall s, trials) from its summary."""
    proc = subprocess.run(
        [sys.executable, "-m", "coordinator.cli", "experiment", *args, "--quiet", "--out", str(out)],
        capture_output=True,
        text=True,
        check=False,
    )
    match = SUMMARY.search(proc.stdout)
    if proc.returncode != 0 or not match:
        raise SystemExit(f"animat experiment failed ({proc.returncode}):\n{proc.stderr}")
    return float(match.group(2)), int(match.group(3))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2, help="seeds 1..S of the paper spec (default 2)")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="local workers (default: cores)")
    parser.add_argument("--repeats", type=int, default=2, help="alternated repeats, best kept (default 2)")
    parser.add_argument("--jobs", type=int, help="runs in flight on the workers (default: the command's)")
    parser.add_argument("--paper", action="store_true", help="also time the whole paper experiment")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        spec = tmp / "paper.toml"
        text = (BUILTIN_DIR / "paper.toml").read_text()
        spec.write_text(text.replace("seeds = 20", f"seeds = {args.seeds}"))
        modes = {
            "in-process, 1 core": ["--in-process"],
            f"{args.workers} local workers": ["--workers", str(args.workers)]
            + (["--jobs", str(args.jobs)] if args.jobs else []),
        }
        rates: dict[str, list[float]] = {m: [] for m in modes}
        load = os.getloadavg()
        print(f"paper spec, seeds 1..{args.seeds}: 6 arms x {args.seeds} seeds; load average {load}")
        for k in range(args.repeats):
            for mode, flags in modes.items():
                wall, trials = experiment([str(spec), *flags], tmp / f"{k}-{len(rates[mode])}-{flags[0]}")
                rates[mode].append(trials / wall)
                print(f"  {mode:<20} {trials} trials in {wall:6.1f} s: {trials / wall:7.1f} trials/s")
        one, many = (max(r) for r in rates.values())
        print(
            f"best: in-process {one:.1f} trials/s, {args.workers} workers {many:.1f} trials/s; "
            f"ratio {many / one:.2f} (target >= {0.9 * args.workers:.2f}); load average {os.getloadavg()}"
        )
        if args.paper:
            started = time.monotonic()
            wall, trials = experiment(["paper", "--workers", str(args.workers)], tmp / "paper")
            print(
                f"animat experiment paper on {args.workers} local workers: {wall:.0f} s "
                f"({wall / 60:.1f} min), "
                f"{trials} trials, {trials / wall:.0f} trials/s (wall {time.monotonic() - started:.0f} s "
                f"with interpreter start); load average {os.getloadavg()}"
            )


if __name__ == "__main__":
    main()
