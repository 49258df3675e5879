"""Where the time goes: the parts of one robot-step, and the phases of one candidate's round trip.

Usage: python benchmarks/breakdown.py [--part step,round-trip] [--workers N]
step: the kernel's pieces (shared/kernel.py) timed alone, in ns per robot-step, over the
poses and readings of the trials.py workload (warehouse, 'open', 40 random 50-rule sets),
beside the whole trial loop: sensing (5 rays, with and without skipping the boxes
beyond the reach), memberships, rule strengths, the centroid, the move, the collision
check. The pieces overlap in the CPU, so they need not add up to the whole.
round-trip: one candidate evaluated through the dispatcher with N local workers
(default 2), the median of 50 traces: when each phase began and ended (ms from the
call): sends, the zenoh reply callbacks, reply handling, the check, the judge.
docs/performance.md reads these figures.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numba
import numpy as np

from shared import kernel
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.rules import random_rule_set
from shared.sim import Robot, run_trials

MAZE = Maze.builtin("warehouse")
FUZZY, ROBOT = FuzzySystem(), Robot()
ANGLES = np.array(ROBOT.sensor_angles)
INPUT, OUTPUT = np.array(FUZZY.input_centres), np.array(FUZZY.output_centres)
BOXES = MAZE._boxes
W, H = MAZE.size
MAX_RANGE, RADIUS, CUTOFF = ROBOT.max_range, ROBOT.radius, FUZZY.cutoff  # plain floats for numba


@numba.njit
def _rays(poses, out, skip):
    near = np.zeros(BOXES.shape[0])
    for i in range(poses.shape[0]):
        x, y, p = poses[i, 0], poses[i, 1], poses[i, 2]
        if skip:
            kernel.box_gaps(x, y, -1.0, BOXES, near)
        for s in range(ANGLES.shape[0]):
            out[i, s] = kernel.ray_distance(x, y, p + ANGLES[s], W, H, BOXES, near, MAX_RANGE)


@numba.njit
def _memberships(readings):
    mu = np.empty((readings.shape[1], INPUT.shape[0]))
    for i in range(readings.shape[0]):
        for s in range(readings.shape[1]):
            kernel.memberships(readings[i, s], INPUT, mu[s])


@numba.njit
def _rules(rule_sets, which, readings, aggregates):
    n_sensors, n_mfs = readings.shape[1], INPUT.shape[0]
    mu = np.empty((n_sensors, n_mfs))
    flat = mu.reshape(n_sensors * n_mfs)
    idx = np.empty(rule_sets.shape, np.int64)
    for b in range(rule_sets.shape[0]):
        idx[b] = kernel.rule_indices(rule_sets[b], n_mfs)
    act, w = np.zeros(rule_sets.shape[1]), np.empty(rule_sets.shape[1])
    for i in range(readings.shape[0]):
        for s in range(n_sensors):
            kernel.memberships(readings[i, s], INPUT, mu[s])
        kernel._strengths(idx[which[i]], flat, CUTOFF, act, aggregates[i], w)


@numba.njit
def _centroids(aggregates, out):
    for i in range(aggregates.shape[0]):
        out[i] = kernel.centroid(aggregates[i], OUTPUT)


@numba.njit
def _moves(poses, thetas):
    total = 0.0
    for i in range(poses.shape[0]):
        x, y, _ = kernel.move(poses[i, 0], poses[i, 1], poses[i, 2], thetas[i], 0.1, 0.1, 0.5)
        total += math.hypot(x - 1.0, y - 2.0)
    return total


@numba.njit
def _collisions(poses):
    near = np.empty(BOXES.shape[0])
    hits = 0
    for i in range(poses.shape[0]):
        x, y = poses[i, 0], poses[i, 1]
        hits += min(min(x, W - x), min(y, H - y)) <= RADIUS or kernel.box_gaps(x, y, RADIUS, BOXES, near)
    return hits


def best_ns(fn, n: int, repeats: int = 9) -> float:
    fn()
    return min(_timed(fn) for _ in range(repeats)) / n * 1e9


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def step() -> None:
    rule_sets = random_rule_set(np.random.default_rng(1), 50, size=(40,))
    seeds = np.arange(40)
    results = run_trials(rule_sets, MAZE, start="open", seeds=seeds)
    poses = np.concatenate([r.trajectory for r in results]).astype(np.float64)
    which = np.concatenate([np.full(r.steps, i) for i, r in enumerate(results)])
    n = len(poses)
    readings = np.empty((n, len(ANGLES)))
    _rays(poses, readings, True)
    aggregates = np.zeros((n, len(OUTPUT)))
    _rules(rule_sets, which, readings, aggregates)
    thetas = np.empty(n)
    whole = best_ns(lambda: run_trials(rule_sets, MAZE, start="open", seeds=seeds, credit=False), n)
    parts = {
        "5 rays, boxes beyond the reach skipped": best_ns(lambda: _rays(poses, readings, True), n),
        "5 rays, every box tested": best_ns(lambda: _rays(poses, readings, False), n),
        "memberships (5 sensors x 3 MFs)": best_ns(lambda: _memberships(readings), n),
        "memberships + 50 rules' strengths": best_ns(
            lambda: _rules(rule_sets, which, readings, aggregates), n
        ),
        "centroid (17 output MFs)": best_ns(lambda: _centroids(aggregates, thetas), n),
        "move + D": best_ns(lambda: _moves(poses, thetas), n),
        "collision check (and the next step's box gaps)": best_ns(lambda: _collisions(poses), n),
    }
    active = float((aggregates > 0).sum(axis=1).mean())
    print(
        f"workload: {n} robot-steps, {len(BOXES)} obstacles; {active:.2f} output MFs active a step on average"
    )
    print(f"whole trial loop (run_trials, no credit): {whole:.0f} ns/step")
    for name, ns in parts.items():
        print(f"  {name}: {ns:.0f} ns/step")


def round_trip(n_workers: int) -> None:
    from coordinator.evaluation.dispatch import ZenohEvaluator
    from coordinator.evaluation.launch import free_loopback_port, start_local_workers, stop_processes
    from coordinator.runs.config import from_dict
    from coordinator.runs.evolve import trial_spec
    from shared import zenoh_config

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    session = zenoh_config.open_session(zenoh_config.build_config("peer", listen=[endpoint]))
    workers = start_local_workers(n_workers, endpoint, "profile")
    try:
        spec = trial_spec(from_dict({"run": {"maze": "warehouse", "start": "open", "seed": 3}}))
        evaluator = ZenohEvaluator(session, spec, "profile")
        while len(evaluator.workers) < n_workers:
            evaluator.pump(0.1)
        marks: list[tuple[str, float]] = []

        def traced(obj, name: str) -> None:
            fn = getattr(obj, name)

            def wrapper(*args, **kwargs):
                marks.append((f"{name} begins", time.perf_counter()))
                out = fn(*args, **kwargs)
                marks.append((f"{name} ends", time.perf_counter()))
                return out

            setattr(obj, name, wrapper)

        for name in ("_send", "_reply_event", "_in_process"):
            traced(evaluator, name)
        traced(evaluator.verifier, "judge")
        on_reply = evaluator._on_reply

        def on_reply_traced(qid):
            reply, done = on_reply(qid)

            def reply_traced(r):
                marks.append(("zenoh reply callback", time.perf_counter()))
                reply(r)

            return reply_traced, done

        evaluator._on_reply = on_reply_traced
        rules, seeds = random_rule_set(np.random.default_rng(5), 50, size=(1,)), np.array([1])
        for _ in range(30):
            evaluator.evaluate(rules, seeds)
        traces = []
        for _ in range(50):
            marks.clear()
            t0 = time.perf_counter()
            evaluator.evaluate(rules, seeds)
            traces.append([(m, t - t0) for m, t in marks] + [("evaluate returns", time.perf_counter() - t0)])
        traces.sort(key=lambda trace: trace[-1][1])
        total = statistics.median(trace[-1][1] for trace in traces)
        trial = min(_timed(lambda: run_trials(rules, MAZE, "open", seeds, credit=False)) for _ in range(20))
        print(
            f"one candidate, {n_workers} workers: median {total * 1e3:.2f} ms "
            f"(the trial here: {trial * 1e3:.2f} ms)"
        )
        for mark, t in traces[len(traces) // 2]:
            print(f"  {t * 1e3:7.3f} ms  {mark}")
        evaluator.close()
    finally:
        stop_processes(workers)
        session.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", default="step,round-trip")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    for part in args.part.split(","):
        {"step": step, "round-trip": lambda: round_trip(args.workers)}[part]()


if __name__ == "__main__":
    main()
