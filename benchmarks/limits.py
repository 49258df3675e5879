"""A worker's limits under hostile requests: maze validation time, SIGTERM latency, memory.

Usage: python benchmarks/limits.py [--repeats N] [--oversize-mb MB]
Prints: validation time of mazes of 10^4 and 10^5 obstacles (best of N);
seconds from SIGTERM to exit while a worker runs a request of minutes (N
times); and a worker's peak RSS before and after one oversize payload.
One real worker process, listening on loopback, for the last two.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import os
import signal
import subprocess
import sys
import time

import msgpack
import numpy as np
import zenoh

from coordinator.evaluation.launch import free_loopback_port
from shared import zenoh_config
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import Request, decode_error, decode_request, encode_request, eval_key, info_key
from shared.sim import Robot


def grid_maze(n: int) -> dict:
    """A valid maze document with ``n`` separate 0.5 m boxes on a 1 m grid."""
    side = int(np.ceil(np.sqrt(n)))
    cells = [[i % side + 0.25, i // side + 0.25, i % side + 0.75, i // side + 0.75] for i in range(n)]
    start = {"s": [side + 0.5, 0.5, 0]}
    return {"name": "grid", "size": [side + 1.0, side + 1.0], "obstacles": cells, "starts": start}


def best(fn, repeats: int) -> float:
    """Least CPU time (s) of ``repeats`` calls: robust to other processes sharing the cores."""
    times = []
    for _ in range(repeats):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return min(times)


def long_request() -> Request:
    combos = np.array(list(itertools.product((1, 2, 3), repeat=5)))
    circling = np.column_stack([combos, np.full(len(combos), 13)])  # never collides in an open maze
    return Request(
        rule_sets=np.stack([circling] * 16),
        seeds=np.arange(16),
        maze=Maze(size=(10.0, 10.0), starts={"c": (5.0, 5.0, 0.0)}),
        start=None,
        robot=Robot(),
        fuzzy=FuzzySystem(),
        max_steps=1_000_000,
        trajectories=False,
    )


def animat(*args: str, stdout=subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "coordinator.cli", *args], stdout=stdout, text=True)


def start_worker(endpoint: str, worker_id: str) -> subprocess.Popen:
    return animat("worker", "--connect", endpoint, "--id", worker_id)


def info(session: zenoh.Session, worker_id: str) -> dict | None:
    for reply in session.get(info_key("animat", worker_id), timeout=2):
        if reply.ok is not None:
            return msgpack.unpackb(reply.ok.payload.to_bytes())
    return None


def wait_until(check, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise SystemExit("benchmark: a worker did not come up")
        time.sleep(0.02)


def peak_rss(pid: int) -> int:
    with open(f"/proc/{pid}/status") as status:
        return next(int(line.split()[1]) * 1024 for line in status if line.startswith("VmHWM:"))


def sigterm_latency(session: zenoh.Session, endpoint: str, n: int) -> list[float]:
    out = []
    for k in range(n):
        wid = f"bench-term-{os.getpid()}-{k}"
        proc = start_worker(endpoint, wid)
        wait_until(lambda wid=wid: info(session, wid) is not None)
        replies = session.get(eval_key("animat", wid), payload=encode_request(long_request()), timeout=120)
        wait_until(lambda wid=wid: info(session, wid)["busy"])
        time.sleep(0.5)  # well inside the kernel
        t = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        out.append(time.monotonic() - t)
        (reply,) = list(replies)
        assert reply.err is not None and decode_error(reply.err.payload.to_bytes())[1], "not retryable"
    return out


def request_rss(session: zenoh.Session, endpoint: str, payload: bytes) -> tuple[int, int, str]:
    """A fresh worker's peak RSS before and after one request, and its error reply."""
    wid = f"bench-rss-{os.getpid()}-{len(payload)}"
    proc = start_worker(endpoint, wid)
    try:
        wait_until(lambda: info(session, wid) is not None)
        before = peak_rss(proc.pid)
        (reply,) = list(session.get(eval_key("animat", wid), payload=payload, timeout=120))
        return before, peak_rss(proc.pid), decode_error(reply.err.payload.to_bytes())[0]
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="repeats of each measurement (default 5)")
    parser.add_argument("--oversize-mb", type=int, default=400, help="oversize payload, MiB (default 400)")
    args = parser.parse_args()
    Maze.from_dict(grid_maze(10))  # load the compiled sweep
    for n in (10**4, 10**5):
        doc = grid_maze(n)
        payload = encode_request(dataclasses.replace(long_request(), maze=Maze.from_dict(doc)))
        valid = best(lambda doc=doc: Maze.from_dict(doc), args.repeats)
        decoded = best(lambda payload=payload: decode_request(payload), args.repeats)
        print(
            f"maze of {n:>6} obstacles: validated in {valid * 1e3:6.1f} ms CPU; "
            f"whole {len(payload) / 1e6:.1f} MB request decoded and validated in {decoded * 1e3:6.1f} ms CPU"
        )
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    router = animat("router", "--listen", endpoint, stdout=subprocess.PIPE)
    router.stdout.readline()  # "... listening on ..."
    try:
        measure_workers(endpoint, args)
    finally:
        router.send_signal(signal.SIGTERM)
        router.wait(timeout=30)


def measure_workers(endpoint: str, args: argparse.Namespace) -> None:
    with zenoh.open(zenoh_config.build_config(connect=[endpoint])) as session:
        latency = sigterm_latency(session, endpoint, args.repeats)
        print(
            f"SIGTERM to exit mid-request (16 x 243 rules x 10^6 steps): "
            f"median {np.median(latency):.2f} s, worst {max(latency):.2f} s over {len(latency)}"
        )
        before, after, error = request_rss(session, endpoint, b"\0" * (args.oversize_mb << 20))
        print(
            f"peak RSS {before / 2**20:.0f} MiB at rest, {after / 2**20:.0f} MiB after a "
            f"{args.oversize_mb} MiB payload ({error})"
        )
        valid = dataclasses.replace(long_request(), timeout=3.0)
        before, after, error = request_rss(session, endpoint, encode_request(valid))
        print(
            f"peak RSS {before / 2**20:.0f} MiB at rest, {after / 2**20:.0f} MiB after a valid "
            f"16 x 10^6-step request without trajectories ({error})"
        )


if __name__ == "__main__":
    main()
