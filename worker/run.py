"""``animat worker``: open a session, announce, serve until SIGTERM/SIGINT (then drain)."""

from __future__ import annotations

import argparse
import os
import signal
import socket
import threading

from shared import zenoh_config
from shared.protocol import PROTOCOL_VERSION, WorkerInfo, check_name
from worker.serve import Worker
from worker.simulated import SimulatedBackend


def run_worker(args: argparse.Namespace) -> int:
    host = check_name("host", socket.gethostname().split(".")[0] or "host")
    worker_id = check_name("worker id", args.id or f"{host}-{os.getpid()}")
    backend = SimulatedBackend()
    backend.warm_up()
    info = WorkerInfo(worker_id, backend.kind, args.capacity, PROTOCOL_VERSION, host)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    if not zenoh_config.uses_network(args):
        args.connect = ["tcp/127.0.0.1:7447"]  # the local router, as for animat workers and monitor
    config = zenoh_config.config_from_args(args)
    with zenoh_config.open_session(config, wait=None, what=f"worker {worker_id}") as session:
        Worker(session, info, backend, args.namespace, args.max_request_bytes).serve(stop)
    return 0
