"""Two revisions' benchmarks side by side, in one sitting: each figure for both and their ratio.

Usage: python benchmarks/compare.py REF [REF2] [--repeats N] [--only NAME[,NAME]] [--quick]
           [--args NAME=FLAGS]
A is REF (e.g. the commit a change starts from); B is REF2, or without it this repository's
working tree, uncommitted changes included. A revision runs from a temporary
``git worktree add --detach`` (removed at the end, also on an error or Ctrl-C), its
benchmark scripts as ``python benchmarks/<name>.py`` with cwd and PYTHONPATH at that tree, so
they import that revision's ``shared``, ``coordinator`` and ``worker``. The repeats alternate
per benchmark, A B in one round and B A in the next, so the machine's noise hits both and
neither always goes first. Prints a Markdown table (to paste into closing notes): each figure's
median [min-max] over the repeats for A and B, and B/A as the median [min-max] of the
per-round ratios, with the direction that is better; then the load average (/proc/loadavg)
at start and end. Progress goes to stderr.

Benchmarks (default: trials, engine, distributed, robot; limits and experiment on request
with --only): the flags passed are small workloads (a full default comparison takes
~5-10 min on a 2-core machine); --quick passes the smallest (a smoke test, not a
measurement); --args trials="--repeats 5" replaces a benchmark's flags. A flag the
revision's script does not accept (per its --help) is dropped and said so; a script one
revision lacks is reported as missing. A bad revision or a benchmark that fails exits
non-zero with one line (the benchmark's last stderr line).
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

HIGHER, LOWER, INFO = "higher is better", "lower is better", "workload, not a speed"

Figures = dict[str, tuple[float, str]]
"""Figure name -> (value, direction)."""


def number(text: str) -> float:
    return float(text.replace(",", ""))


def parse_trials(out: str) -> Figures:
    pats = [
        (
            r"^first call \(kernel compile or cache load\): ([\d.]+) s",
            "first call (kernel compile or cache load) s",
            LOWER,
        ),
        (r"^40 random rule sets of 50 rules: (\d+) robot-steps", "workload robot-steps", INFO),
        (r"^batched run_trials:\s*([\d,]+) robot-steps/s", "batched run_trials robot-steps/s", HIGHER),
        (r"^one-by-one run_trial:\s*([\d,]+) robot-steps/s", "one-by-one run_trial robot-steps/s", HIGHER),
        (r"^one Pitt1 generation \(40 trials, batched\): ([\d.]+) ms", "one Pitt1 generation ms", LOWER),
        (
            r"^long trials, one kernel call:\s*([\d,]+) robot-steps/s",
            "long trials unbroken robot-steps/s",
            HIGHER,
        ),
        (r"^long trials, \d+ chunks:\s*([\d,]+) robot-steps/s", "long trials chunked robot-steps/s", HIGHER),
        (r"^long trials, \d+ chunks:.*\(ratio ([\d.]+)\)", "long trials chunked/unbroken", HIGHER),
    ]
    return by_patterns(out, pats)


def parse_engine(out: str) -> Figures:
    pats = [
        (
            r"^\w+, corridor, \d+ generations in-process, \d+ repeats: median ([\d.]+) s wall",
            "run wall s",
            LOWER,
        ),
        (r"^engine share of the run: median ([\d.]+) %", "engine share of the run %", LOWER),
        (r"^per generation: engine median ([\d.]+) ms", "engine ms per generation", LOWER),
        (r"^per generation: .*trials median ([\d.]+) ms", "trials ms per generation", LOWER),
    ]
    return by_patterns(out, pats)


def parse_distributed(out: str) -> Figures:
    """Lines prefixed [router] (from --via router) are that layout's; unprefixed ones the peer's."""
    figures: Figures = {}
    row = r"^(?:\[(\w+)\] )?\s*(dflt|\d+)\s+([\d.]+)\s+([\d.]+)\s+([\d.]+)\s*$"
    for m in re.finditer(row, out, re.M):
        tag = f"[{m[1]}] " if m[1] else ""
        batch = tag + ("default batch" if m[2] == "dflt" else f"batch {m[2]}")
        if m[2] == "dflt":
            figures[f"{batch} zenoh ms/gen"] = (number(m[3]), LOWER)
            figures[f"{batch} multiprocessing ms/gen"] = (number(m[4]), LOWER)
        figures[f"{batch} zenoh/multiprocessing"] = (number(m[5]), LOWER)
    lines = [
        (
            r"one-candidate query round trip: median ([\d.]+) ms, p99 ([\d.]+) ms "
            r"\(the trial itself: ([\d.]+) ms",
            (
                "one-candidate round trip median ms",
                "one-candidate round trip p99 ms",
                "one-candidate trial itself ms",
            ),
        ),
        (
            r"one query to one worker, no dispatcher, no check: median ([\d.]+) ms, p99 ([\d.]+) ms",
            ("one query, no dispatcher, median ms", "one query, no dispatcher, p99 ms"),
        ),
        (
            r"raw zenoh get, a queryable that only answers: median ([\d.]+) ms, p99 ([\d.]+) ms",
            ("raw zenoh get median ms", "raw zenoh get p99 ms"),
        ),
        (
            r"verification, default batch: trusted ([\d.]+) ms/gen ([\d.]+) trials/gen; share 0.05 ([\d.]+) "
            r"ms/gen ([\d.]+) trials/gen; share 1 ([\d.]+) ms/gen ([\d.]+) trials/gen",
            (
                "trusted workers ms/gen",
                "trusted workers trials/gen",
                "verify share 0.05 ms/gen",
                "verify share 0.05 trials/gen",
                "verify every result ms/gen",
                "verify every result trials/gen",
            ),
        ),
        (
            r"Mich1 corridor, \d+ generations: in-process ([\d.]+) ms/gen; zenoh 1 worker ([\d.]+) ms/gen "
            r"\(\+[\d.]+\); 2 workers ([\d.]+) ms/gen",
            ("Mich1 in-process ms/gen", "Mich1 zenoh 1 worker ms/gen", "Mich1 zenoh 2 workers ms/gen"),
        ),
    ]
    for pattern, names in lines:
        for m in re.finditer(r"^(?:\[(\w+)\] )?" + pattern, out, re.M):
            tag = f"[{m[1]}] " if m[1] else ""
            for name, value in zip(names, m.groups()[1:]):
                figures[tag + name] = (number(value), LOWER)
    return figures


def parse_robot(out: str) -> Figures:
    """Before --ros (345223b) the lines had no [mode] prefix: that was the bridge."""
    figures: Figures = {}
    for m in re.finditer(r"^(?:\[([\w-]+)\] )?robot-sim --rate on one core.*: (\d+)x real time", out, re.M):
        figures[f"[{m[1] or 'bridge'}] robot-sim speed-up x real time"] = (number(m[2]), HIGHER)
    step = r"^(?:\[([\w-]+)\] )?robot worker control step .*p50 ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms"
    for m in re.finditer(step, out, re.M):
        for name, value in zip(("p50", "p99", "max"), m.groups()[1:]):
            figures[f"[{m[1] or 'bridge'}] control step {name} ms"] = (number(value), LOWER)
    return dict(sorted(figures.items(), key=lambda kv: kv[0].split("]")[0] != "[bridge"))


def parse_limits(out: str) -> Figures:
    figures: Figures = {}
    maze = r"^maze of\s+(\d+) obstacles: validated in\s+([\d.]+) ms CPU; .* validated in\s+([\d.]+) ms CPU"
    for m in re.finditer(maze, out, re.M):
        figures[f"maze of {m[1]} obstacles validation ms CPU"] = (number(m[2]), LOWER)
        figures[f"request with {m[1]} obstacles decode+validation ms CPU"] = (number(m[3]), LOWER)
    m = re.search(r"^SIGTERM to exit mid-request.*: median ([\d.]+) s, worst ([\d.]+) s", out, re.M)
    if m:
        figures["SIGTERM to exit median s"] = (number(m[1]), LOWER)
        figures["SIGTERM to exit worst s"] = (number(m[2]), LOWER)
    for m in re.finditer(r"^peak RSS (\d+) MiB at rest, (\d+) MiB after an? (valid|\d+ MiB)", out, re.M):
        what = "a valid long request" if m[3] == "valid" else "an oversize payload"
        figures["peak RSS at rest MiB"] = (number(m[1]), LOWER)
        figures[f"peak RSS after {what} MiB"] = (number(m[2]), LOWER)
    return figures


def parse_experiment(out: str) -> Figures:
    m = re.search(
        r"^best: in-process ([\d.]+) trials/s, (\d+) workers ([\d.]+) trials/s; ratio ([\d.]+)", out, re.M
    )
    if not m:
        return {}
    return {
        "in-process trials/s": (number(m[1]), HIGHER),
        f"{m[2]} local workers trials/s": (number(m[3]), HIGHER),
        "workers/in-process": (number(m[4]), HIGHER),
    }


def by_patterns(out: str, patterns: list[tuple[str, str, str]]) -> Figures:
    figures: Figures = {}
    for pattern, name, direction in patterns:
        m = re.search(pattern, out, re.M)
        if m:
            figures[name] = (number(m[1]), direction)
    return figures


@dataclass(frozen=True)
class Bench:
    parse: Callable[[str], Figures]
    flags: str
    """Default flags: small workloads (~5-10 min for the default set, 3 repeats, 2 trees)."""
    quick: str
    """The smallest workloads: a smoke test."""


BENCHES = {
    "trials": Bench(parse_trials, "--repeats 3", "--repeats 1"),
    "engine": Bench(parse_engine, "--repeats 3", "--generations 2 --repeats 1"),
    "distributed": Bench(
        parse_distributed,
        "--generations 2 --repeats 2 --queries 300 --mich1-generations 30 --via peer,router",
        "--generations 1 --repeats 1 --queries 20 --mich1-generations 3",
    ),
    "robot": Bench(
        parse_robot, "--seconds 2 --trials 3 --ros bridge,dds", "--seconds 0.5 --trials 1 --ros bridge"
    ),
    "limits": Bench(parse_limits, "--repeats 3 --oversize-mb 100", "--repeats 1 --oversize-mb 1"),
    "experiment": Bench(parse_experiment, "--seeds 1 --repeats 1", "--seeds 1 --repeats 1"),
}
DEFAULT = ("trials", "engine", "distributed", "robot")


class Failed(Exception):
    """A one-line reason to stop."""


class Interrupted(Exception):
    pass


@dataclass
class Tree:
    label: str
    path: Path
    temporary: bool
    accepted: dict[str, set[str]] = field(default_factory=dict)

    def env(self) -> dict[str, str]:
        return {**os.environ, "PYTHONPATH": str(self.path)}

    def script(self, name: str) -> Path | None:
        path = self.path / "benchmarks" / f"{name}.py"
        return path if path.exists() else None


def git(repo: Path, *args: str) -> str:
    proc = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["failed"])[-1]
        raise Failed(f"git {' '.join(args)}: {last}")
    return proc.stdout.strip()


def commit_of(repo: Path, ref: str) -> str:
    proc = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "--verify", "--quiet", f"{ref}^{{commit}}"],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0 or not proc.stdout.strip():
        raise Failed(f"not a git revision: {ref!r}")
    return proc.stdout.strip()


def short(repo: Path, commit: str) -> str:
    return git(repo, "rev-parse", "--short", commit)


def worktree(repo: Path, ref: str, tmp: Path, trees: list[Tree]) -> Tree:
    commit = commit_of(repo, ref)
    path = tmp / f"{short(repo, commit)}-{len(trees)}"
    git(repo, "worktree", "add", "--detach", "--quiet", str(path), commit)
    tree = Tree(short(repo, commit), path, temporary=True)
    trees.append(tree)
    return tree


def working_tree(repo: Path) -> Tree:
    dirty = bool(git(repo, "status", "--porcelain"))
    label = short(repo, "HEAD") + (" + working tree" if dirty else "")
    return Tree(label, repo, temporary=False)


def remove(repo: Path, trees: list[Tree]) -> None:
    for tree in trees:
        if tree.temporary:
            subprocess.run(
                ["git", "-C", str(repo), "worktree", "remove", "--force", str(tree.path)],
                capture_output=True,
                check=False,
            )
            shutil.rmtree(tree.path, ignore_errors=True)
    subprocess.run(["git", "-C", str(repo), "worktree", "prune"], capture_output=True, check=False)


def run(tree: Tree, args: list[str], timeout: float) -> subprocess.CompletedProcess:
    """``python *args`` in ``tree``, in a process group of its own: a Ctrl-C or SIGTERM here
    is passed on as SIGINT (so the benchmark stops its workers), then SIGKILL after 10 s."""
    proc = subprocess.Popen(
        [sys.executable, *args],
        cwd=tree.path,
        env=tree.env(),
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    except BaseException as e:
        stop(proc)
        if isinstance(e, subprocess.TimeoutExpired):
            raise Failed(f"{' '.join(args)} at {tree.label}: no end within {timeout:.0f} s") from None
        raise
    return subprocess.CompletedProcess(args, proc.returncode, out, err)


def stop(proc: subprocess.Popen) -> None:
    for sig, wait in ((signal.SIGINT, 10), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
            proc.communicate(timeout=wait)
            return
        except (ProcessLookupError, subprocess.TimeoutExpired):
            continue
        except OSError:
            return


def accepted_flags(tree: Tree, name: str) -> set[str]:
    if name not in tree.accepted:
        proc = run(tree, [f"benchmarks/{name}.py", "--help"], timeout=120)
        if proc.returncode != 0:
            raise Failed(f"benchmarks/{name}.py --help at {tree.label} failed: {last_line(proc.stderr)}")
        tree.accepted[name] = set(re.findall(r"(?<![\w-])(--[\w][\w-]*)", proc.stdout))
    return tree.accepted[name]


def split_flags(text: str) -> list[list[str]]:
    """'--a 1 --b --c x y' -> [['--a', '1'], ['--b'], ['--c', 'x', 'y']]."""
    groups: list[list[str]] = []
    for token in shlex.split(text):
        if token.startswith("--") or not groups:
            groups.append([token])
        else:
            groups[-1].append(token)
    return groups


def flags_for(tree: Tree, name: str, text: str) -> tuple[list[str], list[str]]:
    """The flags of ``text`` that ``tree``'s script accepts, and those dropped."""
    ok = accepted_flags(tree, name)
    kept, dropped = [], []
    for group in split_flags(text):
        (kept if group[0].split("=")[0] in ok else dropped).extend(group)
    return kept, dropped


def last_line(text: str) -> str:
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1].strip() if lines else "(no stderr)"


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())


def decimals(v: float) -> int:
    a = abs(v)
    return 0 if a >= 100 else 1 if a >= 10 else 2 if a >= 1 else 3


def spread(values: list[float], places: int | None = None) -> str:
    """Median [min-max], all three to the median's precision (or ``places``)."""
    if not values:
        return "—"
    mid = statistics.median(values)
    p = decimals(mid) if places is None else places
    form = lambda v: f"{v:,.{p}f}"  # noqa: E731
    return form(mid) if len(values) == 1 else f"{form(mid)} [{form(min(values))}–{form(max(values))}]"


def say(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def compare(repo: Path, args: argparse.Namespace, trees: list[Tree], tmp: Path) -> None:
    names = args.only
    overrides = dict(args.args)
    for ref in filter(None, (args.ref, args.ref2)):
        commit_of(repo, ref)  # both revisions checked before any worktree is made
    a = worktree(repo, args.ref, tmp, trees)
    b = worktree(repo, args.ref2, tmp, trees) if args.ref2 else working_tree(repo)
    for tree in (a, b):
        probe = run(tree, ["-c", "import shared; print(shared.__file__)"], timeout=60)
        if probe.returncode != 0 or not Path(probe.stdout.strip()).is_relative_to(tree.path):
            raise Failed(f"{tree.label} does not import its own shared package: {probe.stdout.strip()}")
    start_load = loadavg()
    loads = [start_load]
    say(f"compare: A = {a.label} ({a.path}), B = {b.label} ({b.path}); load average {start_load}")

    present = {n: [t for t in (a, b) if t.script(n)] for n in names}
    flags: dict[tuple[str, str], list[str]] = {}
    notes: list[str] = []
    for name in names:
        text = overrides.get(name, BENCHES[name].quick if args.quick else BENCHES[name].flags)
        for tree in present[name]:
            kept, dropped = flags_for(tree, name, text)
            flags[(name, tree.label)] = kept
            if dropped:
                notes.append(f"{name} at {tree.label}: not accepted, dropped: {' '.join(dropped)}")
    if not args.quick:  # compile or load each tree's kernels before anything is timed
        for tree in (a, b):
            if tree.script("trials"):
                say(f"warming {tree.label}'s compiled kernels (trials.py --repeats 1)")
                check(run(tree, ["benchmarks/trials.py", "--repeats", "1"], args.timeout), "trials", tree)

    # results[name][label] = one Figures per round
    results: dict[str, dict[str, list[Figures]]] = {n: {t.label: [] for t in present[n]} for n in names}
    for r in range(args.repeats):
        order = (a, b) if r % 2 == 0 else (b, a)
        for name in names:
            for tree in order:
                if tree not in present[name]:
                    continue
                say(f"round {r + 1}/{args.repeats}: {name} at {tree.label} (load average {loadavg()})")
                proc = run(tree, [f"benchmarks/{name}.py", *flags[(name, tree.label)]], args.timeout)
                check(proc, name, tree)
                results[name][tree.label].append(BENCHES[name].parse(proc.stdout))
                loads.append(loadavg())
    report(a, b, names, present, results, flags, notes, args, start_load, loads)


def check(proc: subprocess.CompletedProcess, name: str, tree: Tree) -> None:
    if proc.returncode != 0:
        raise Failed(
            f"benchmarks/{name}.py at {tree.label} exited {proc.returncode}: {last_line(proc.stderr)}"
        )


def report(a, b, names, present, results, flags, notes, args, start_load, loads) -> None:
    mode = "quick workloads (a smoke test, not a measurement)" if args.quick else "small workloads"
    print(
        f"Benchmarks compared: A = {a.label}, B = {b.label}; {args.repeats} round(s), "
        f"alternated (A then B, B then A the next round); {mode}."
    )
    print(f"Load average (/proc/loadavg, 1/5/15 min) at start: {start_load}")
    print()
    print(
        f"| figure | A = {a.label}: median [min–max] | B = {b.label}: median [min–max] "
        "| B/A: median [min–max] |"
    )
    print("|---|---|---|---|")
    for name in names:
        if not present[name]:
            print(f"| {name}: missing in both (no benchmarks/{name}.py) | — | — | — |")
            continue
        rounds_a = results[name].get(a.label, [])
        rounds_b = results[name].get(b.label, [])
        figures: dict[str, str] = {}
        for rounds in (rounds_a, rounds_b):
            for figs in rounds:
                for fig, (_, direction) in figs.items():
                    figures.setdefault(fig, direction)
        if not figures:
            print(f"| {name}: no figures recognised in its output | — | — | — |")
        missing = {t.label: f"missing (no benchmarks/{name}.py)" for t in (a, b) if t not in present[name]}
        for fig, direction in figures.items():
            va = [f[fig][0] for f in rounds_a if fig in f]
            vb = [f[fig][0] for f in rounds_b if fig in f]
            ratios = [fb[fig][0] / fa[fig][0] for fa, fb in zip(rounds_a, rounds_b)
                      if fig in fa and fig in fb and fa[fig][0]]  # fmt: skip
            cell_a = missing.get(a.label) or spread(va)
            cell_b = missing.get(b.label) or spread(vb)
            print(f"| {name}: {fig} ({direction}) | {cell_a} | {cell_b} | {spread(ratios, 3)} |")
    print()
    print(f"Load average at end: {loadavg()} (1-min between runs: {min_max_load(loads)})")
    for name in names:
        for tree in present[name]:
            command = shlex.join([f"benchmarks/{name}.py", *flags[(name, tree.label)]])
            print(f"- {name} at {tree.label}: python {command}")
    for note in notes:
        print(f"- {note}")


def min_max_load(loads: list[str]) -> str:
    ones = [float(x.split()[0]) for x in loads]
    return f"{min(ones):.2f}–{max(ones):.2f}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("ref", metavar="REF", help="revision A (e.g. the commit a change starts from)")
    parser.add_argument("ref2", metavar="REF2", nargs="?", help="revision B (default: the working tree)")
    parser.add_argument("--repeats", type=int, default=3, help="rounds, each running A and B (default 3)")
    parser.add_argument(
        "--only",
        type=lambda s: [n.strip() for n in s.split(",") if n.strip()],
        default=list(DEFAULT),
        help=f"benchmarks, comma-separated, of {', '.join(BENCHES)} (default {','.join(DEFAULT)})",
    )
    parser.add_argument("--quick", action="store_true", help="the smallest workloads (a smoke test)")
    parser.add_argument(
        "--args",
        action="append",
        default=[],
        metavar="NAME=FLAGS",
        type=lambda s: tuple(s.split("=", 1)) if "=" in s else parser.error(f"--args {s!r}: NAME=FLAGS"),
        help='flags for a benchmark in place of the defaults, e.g. trials="--repeats 5"',
    )
    parser.add_argument("--timeout", type=float, default=900, help="s a benchmark run may take (default 900)")
    args = parser.parse_args()
    unknown = [n for n in [*args.only, *(k for k, _ in args.args)] if n not in BENCHES]
    if unknown or args.repeats < 1:
        parser.error(f"unknown benchmark {unknown[0]!r}" if unknown else "--repeats must be >= 1")

    repo = Path(__file__).resolve().parent.parent
    trees: list[Tree] = []

    def terminate(signum, frame):
        raise Interrupted

    signal.signal(signal.SIGTERM, terminate)
    try:
        with tempfile.TemporaryDirectory(prefix="animat-compare-") as tmp:
            try:
                compare(repo, args, trees, Path(tmp))
            finally:
                remove(repo, trees)
    except Failed as e:
        print(f"compare: {e}", file=sys.stderr)
        return 1
    except (KeyboardInterrupt, Interrupted):
        print("compare: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
