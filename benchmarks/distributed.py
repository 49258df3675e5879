"""Zenoh dispatch overhead on this machine: 2 local workers vs 2 multiprocessing processes.

Usage: python benchmarks/distributed.py [--generations N] [--repeats K] [--via peer,router]
           [--mich1-generations M]
Workload: the candidates of the first N generations of a Pitt1 run on
warehouse/open (a realistic mix of early crashes and long survivors).
Prints, per network layout (--via: ``peer``, the coordinator listening and its
own local workers connecting to it, trusted, as ``animat evolve`` runs them;
``router``, all of them clients of an ``animat router``, as across hosts, every
result of a worker re-evaluated on the other; lines prefixed [router]):
- the generation wall time over zenoh divided by the same generation in a
  multiprocessing pool (no zenoh) for several batch sizes;
- the round trip of a one-candidate evaluation through the dispatcher, its
  check included (median, p99), beside the trial itself in this process;
- one query to one worker with no dispatcher and no check (the worker's
  request path and the wire), and a raw zenoh get of the same sizes answered
  by a process that does nothing else (the floor);
- what verification costs at the default batch: ms and trials a generation with
  the workers trusted, with --verify-share 0.05 and with every result checked;
- the first M generations of a Mich1 run (one candidate a generation) in this
  process and over zenoh with 1 and 2 workers, in ms a generation.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import subprocess
import sys
import time

import numpy as np

from coordinator.engines.operators import trial_seeds
from coordinator.evaluation.dispatch import ZenohEvaluator
from coordinator.evaluation.evaluate import InProcessEvaluator, TrialSpec
from coordinator.evaluation.launch import free_loopback_port, start_local_workers, stop_processes
from coordinator.runs.config import from_dict
from coordinator.runs.evolve import trial_spec
from shared import zenoh_config
from shared.protocol import RequestEncoder, decode_reply, eval_key
from shared.sim import run_trials

SPEC: TrialSpec | None = None
ECHO_KEY = "bench/echo"


def _init(spec: TrialSpec) -> None:
    global SPEC
    SPEC = spec
    _evaluate((np.ones((1, 1, 6), dtype=np.int64), np.zeros(1, dtype=np.int64)))


def _evaluate(batch):
    rule_sets, seeds = batch
    s = SPEC
    return run_trials(
        rule_sets,
        s.maze,
        s.start,
        seeds,
        robot=s.robot,
        fuzzy=s.fuzzy,
        max_steps=s.max_steps,
        credit=s.credit,
    )


def generations(n: int):
    config = from_dict({"run": {"maze": "warehouse", "start": "open", "seed": 3}})
    engine = config.make_engine()
    local = InProcessEvaluator(trial_spec(config))
    out = []
    for g in range(n):
        candidates = engine.ask()
        seeds = trial_seeds(3, g, len(candidates))
        out.append((candidates, seeds))
        engine.tell(local.evaluate(candidates, seeds))
    return trial_spec(config), out


def pool_generation(pool, candidates, seeds, batch):
    chunks = [(candidates[i : i + batch], seeds[i : i + batch]) for i in range(0, len(candidates), batch)]
    return [r for part in pool.imap(_evaluate, chunks) for r in part]


def timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def spread(ms: list[float]) -> str:
    ms = sorted(ms)
    return f"median {statistics.median(ms):.2f} ms, p99 {ms[int(0.99 * len(ms))]:.2f} ms"


def echo(endpoint: str, size: int) -> None:
    """A queryable that answers every query on ECHO_KEY with ``size`` bytes, until stdin closes."""
    session = zenoh_config.open_session(zenoh_config.build_config("client", connect=[endpoint]))
    reply = bytes(size)
    queryable = session.declare_queryable(ECHO_KEY, lambda q: q.reply(q.key_expr, reply))
    print("ready", flush=True)
    sys.stdin.read()
    queryable.undeclare()
    session.close()


def mich1_run(evaluator, generations: int) -> float:
    """s for the first ``generations`` of a Mich1 run on corridor (seed 1) through ``evaluator``."""
    config = from_dict({"run": {"algorithm": "mich1", "maze": "corridor", "seed": 1}})
    engine = config.make_engine()
    start = time.perf_counter()
    for g in range(generations):
        candidates = engine.ask()
        engine.tell(evaluator.evaluate(candidates, trial_seeds(1, g, len(candidates))))
    return time.perf_counter() - start


def layout(via: str, args, spec, gens, pool) -> None:
    """Every figure for one network layout."""
    tag = "" if via == "peer" else f"[{via}] "
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    procs: list[subprocess.Popen] = []
    if via == "router":
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "coordinator.cli", "router", "--listen", endpoint],
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
            )
        )
        config = zenoh_config.build_config("client", connect=[endpoint])
        session = zenoh_config.open_session(config, wait=10, what="router")
    else:
        session = zenoh_config.open_session(zenoh_config.build_config("peer", listen=[endpoint]))
    procs += start_local_workers(2, endpoint, "bench") + start_local_workers(1, endpoint, "bench1")
    echo_proc = subprocess.Popen(
        [sys.executable, __file__, "--echo", endpoint, "--echo-size", "1500"],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        echo_proc.stdout.readline()
        trust = via == "peer"  # the embedded default's own workers; across hosts, every result checked
        evaluator = ZenohEvaluator(session, spec, "bench", batch_size=None, trust_workers=trust)
        while len(evaluator.workers) < 2:
            evaluator.pump(0.1)
        trials = sum(r.steps for c, s in gens for r in evaluator.evaluate(c, s))
        print(f"{tag}workload: {len(gens)} Pitt1 generations of 40 trials, {trials} robot-steps")
        print(f"{tag}{'batch':>5} {'zenoh ms/gen':>13} {'mp ms/gen':>10} {'ratio':>6}")
        for batch in (None, 1, 2, 5, 8, 10, 20):
            evaluator.batch_size = batch
            size = batch or 10  # the dispatcher's default: 40 candidates / (2 workers x 2 in flight)
            zen = mpt = float("inf")
            for _ in range(args.repeats):  # alternated, the best of each: the machine's noise hits both
                zen = min(zen, timed(lambda: [evaluator.evaluate(c, s) for c, s in gens]))
                mpt = min(mpt, timed(lambda size=size: [pool_generation(pool, c, s, size) for c, s in gens]))
            n = len(gens)
            print(
                f"{tag}{batch or 'dflt':>5} {zen / n * 1e3:>13.1f} {mpt / n * 1e3:>10.1f} {zen / mpt:>6.2f}"
            )
        evaluator.batch_size = None
        verification(session, spec, gens, args.repeats, tag)

        one = gens[0][0][:1], gens[0][1][:1]
        local = InProcessEvaluator(spec)
        trial_ms = min(timed(lambda: local.evaluate(*one)) for _ in range(20)) * 1e3
        lat = [timed(lambda: evaluator.evaluate(*one)) * 1e3 for _ in range(args.queries)]
        print(
            f"{tag}one-candidate query round trip: {spread(lat)} "
            f"(the trial itself: {trial_ms:.2f} ms; "
            + ("no check: trusted workers)" if trust else "its check runs at once in this process)")
        )
        wid = sorted(evaluator.workers)[0]
        encoder = RequestEncoder(
            spec.maze, spec.start, spec.robot, spec.fuzzy, spec.max_steps, spec.blame_window, spec.credit
        )
        payload = encoder.encode(*one, trajectories=False, request_id="bench")
        sizes = []

        def query(key: str, payload: bytes) -> None:
            (reply,) = list(session.get(key, payload=payload, timeout=30))
            sizes.append(len(reply.ok.payload))

        (first,) = list(session.get(eval_key("bench", wid), payload=payload, timeout=30))
        decode_reply(first.ok.payload.to_bytes(), 1)  # a whole, valid result
        raw = [timed(lambda: query(eval_key("bench", wid), payload)) * 1e3 for _ in range(args.queries)]
        print(
            f"{tag}one query to one worker, no dispatcher, no check: {spread(raw)} "
            f"({len(payload)} B request, {sizes[-1]} B reply)"
        )
        floor = [timed(lambda: query(ECHO_KEY, payload)) * 1e3 for _ in range(args.queries)]
        print(f"{tag}raw zenoh get, a queryable that only answers: {spread(floor)}")
        evaluator.close()

        mspec = trial_spec(from_dict({"run": {"algorithm": "mich1", "maze": "corridor", "seed": 1}}))
        one_worker = ZenohEvaluator(session, mspec, "bench1", trust_workers=trust)
        two_workers = ZenohEvaluator(session, mspec, "bench", trust_workers=trust)
        while len(one_worker.workers) < 1 or len(two_workers.workers) < 2:
            one_worker.pump(0.05)
            two_workers.pump(0.05)
        here = InProcessEvaluator(mspec)
        g = args.mich1_generations
        best = {"in-process": float("inf"), "1 worker": float("inf"), "2 workers": float("inf")}
        for _ in range(args.repeats):
            for name, ev in (("in-process", here), ("1 worker", one_worker), ("2 workers", two_workers)):
                best[name] = min(best[name], mich1_run(ev, g) / g * 1e3)
        base = best["in-process"]
        print(
            f"{tag}Mich1 corridor, {g} generations: in-process {base:.2f} ms/gen; "
            f"zenoh 1 worker {best['1 worker']:.2f} ms/gen (+{best['1 worker'] - base:.2f}); "
            f"2 workers {best['2 workers']:.2f} ms/gen (+{best['2 workers'] - base:.2f})"
        )
        one_worker.close()
        two_workers.close()
    finally:
        echo_proc.stdin.close()
        echo_proc.wait(timeout=10)
        stop_processes(procs)
        session.close()


def verification(session, spec: TrialSpec, gens, repeats: int, tag: str) -> None:
    """ms and trials a generation at the default batch: workers trusted, a 5 % share checked, all."""
    modes = {"trusted": {"trust_workers": True}, "share 0.05": {"verify_share": 0.05}, "share 1": {}}
    evaluators = {name: ZenohEvaluator(session, spec, "bench", **options) for name, options in modes.items()}
    for ev in evaluators.values():
        while len(ev.workers) < 2:
            ev.pump(0.1)
    best = dict.fromkeys(modes, float("inf"))
    trials = dict.fromkeys(modes, 0)
    for _ in range(repeats):
        for name, ev in evaluators.items():

            def generations(ev=ev, name=name) -> None:
                trials[name] = 0
                for c, s in gens:
                    ev.evaluate(c, s)
                    trials[name] += ev.trials

            best[name] = min(best[name], timed(generations))
    n = len(gens)
    cells = "; ".join(
        f"{name} {best[name] / n * 1e3:.1f} ms/gen {trials[name] / n:.1f} trials/gen" for name in modes
    )
    print(f"{tag}verification, default batch: {cells}")
    for ev in evaluators.values():
        ev.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--generations", type=int, default=10)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--queries", type=int, default=500, help="one-candidate round trips timed")
    parser.add_argument("--mich1-generations", type=int, default=100)
    parser.add_argument("--via", default="peer", help="comma-separated network layouts: peer, router")
    parser.add_argument("--echo", help=argparse.SUPPRESS)
    parser.add_argument("--echo-size", type=int, default=1500, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.echo:
        return echo(args.echo, args.echo_size)
    spec, gens = generations(args.generations)
    pool = mp.get_context("spawn").Pool(2, initializer=_init, initargs=(spec,))
    try:
        for via in args.via.split(","):
            layout(via, args, spec, gens, pool)
    finally:
        pool.terminate()


if __name__ == "__main__":
    main()
