"""A worker of any announced kind through the real serving loop, with the simulator behind it.

Test fixture for routing by worker kind before (and beside) ``animat robot-worker``:
``python -m tests.kind_worker --connect EP --namespace NS --id ID --kind robot``.
Its results are the simulator's, so a run on it equals ``--in-process``.
"""

from __future__ import annotations

import argparse
import signal
import threading

from shared import zenoh_config
from shared.protocol import PROTOCOL_VERSION, WorkerInfo
from worker.serve import Worker
from worker.sim.backend import SimulatedBackend


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--id", required=True)
    parser.add_argument("--kind", required=True)
    parser.add_argument("--capacity", type=int, default=1)
    args = parser.parse_args()
    backend = SimulatedBackend()
    backend.kind = args.kind
    backend.warm_up()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    info = WorkerInfo(args.id, backend.kind, args.capacity, PROTOCOL_VERSION, "fixture")
    with zenoh_config.open_session(zenoh_config.build_config(connect=[args.connect]), wait=10) as session:
        Worker(session, info, backend, args.namespace).serve(stop)


if __name__ == "__main__":
    main()
