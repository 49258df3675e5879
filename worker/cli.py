"""``animat worker``: open a session, announce, serve until SIGTERM/SIGINT (then drain)."""

from __future__ import annotations

import argparse
import gc
import os
import signal
import socket
import sys
import threading
import time

from shared import secure, zenoh_config
from shared.protocol import PROTOCOL_VERSION, WorkerInfo, check_name
from worker.serve import Worker
from worker.sim.backend import SimulatedBackend


def run_worker(args: argparse.Namespace) -> int:
    stop = threading.Event()
    if args.exit_with_parent is not None:  # a local worker of `animat evolve`, whose pid this is
        if os.getppid() != args.exit_with_parent:
            return 0  # the coordinator is gone already
        threading.Thread(target=_stop_when_orphaned, args=(args.exit_with_parent, stop), daemon=True).start()
    host = check_name("host", socket.gethostname().split(".")[0] or "host")
    config = zenoh_config.config_or_local_router(args)
    worker_id = secure.worker_identity(config, args.id, None) or f"{host}-{os.getpid()}"
    check_name("worker id", worker_id)
    for sig in (signal.SIGINT, signal.SIGTERM):  # first: a stop while warming up ends it cleanly
        signal.signal(sig, lambda *_: stop.set())
    backend = SimulatedBackend(int(args.max_work))
    backend.warm_up()
    if stop.is_set():
        return 0
    info = WorkerInfo(worker_id, backend.kind, args.capacity, PROTOCOL_VERSION, host)
    try:
        session = zenoh_config.open_session(config, wait=None, what=f"worker {worker_id}", stop=stop.is_set)
    except zenoh_config.Stopped:
        return 0
    worker = Worker(
        session,
        info,
        backend,
        args.namespace,
        args.max_request_bytes,
        max_queued=args.max_queued,
        max_seconds=args.max_seconds,
    )
    ready = threading.Event()
    if not args.quiet:
        where = ", ".join(zenoh_config.reachable_at(config))
        joined = f"animat: worker {worker_id} joined {where} (namespace {args.namespace})"
        threading.Thread(target=lambda: ready.wait() and _say(joined), daemon=True).start()
    with session:
        worker.serve(stop, ready)
    if not args.quiet:
        stats = worker.stats
        _say(
            f"animat: worker {worker_id} left after {zenoh_config.waited(time.time() - stats['started'])} "
            f"({stats['evaluations']} evaluations served, {stats['errors']} errors)"
        )
    gc.freeze()  # the interpreter's last collections over numba's objects would take ~1 s
    return 0


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _stop_when_orphaned(parent: int, stop: threading.Event) -> None:
    """For local workers of ``animat evolve``: stop (draining) if the coordinator, ``parent``, dies
    (where the parent-death signal of ``coordinator.evaluation.launch`` is not there to kill them)."""
    while not stop.wait(0.5):
        if os.getppid() != parent:
            stop.set()
