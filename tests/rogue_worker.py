"""A misbehaving worker: the real serving loop with a backend that lies, sends NaN, never answers, or
answers correctly but late.

Test fixture for result verification and fault counting:
``python -m tests.rogue_worker --connect EP --namespace NS --id ID --behaviour lie``.

- ``lie``: the simulator's results with fitness × 1.5 (D unchanged, so only re-evaluation shows it);
- ``nan``: fitness NaN;
- ``silent``: takes queries and never answers them (until stopped);
- ``late``: the simulator's results, each query answered ``--delay`` s (default 8) late.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import threading
from collections.abc import Callable

from shared import zenoh_config
from shared.protocol import PROTOCOL_VERSION, Request, WorkerInfo
from shared.sim import TrialResult
from worker.serve import Worker
from worker.sim.backend import SimulatedBackend


class RogueBackend(SimulatedBackend):
    def __init__(self, behaviour: str, stop: threading.Event, delay: float = 8.0) -> None:
        super().__init__()
        self.behaviour = behaviour
        self.stop = stop
        self.delay = delay

    def evaluate(self, req: Request, abandon: Callable[[], bool] | None = None) -> list[TrialResult | str]:
        if self.behaviour == "silent":
            self.stop.wait()
            raise ValueError("stopped")
        if self.behaviour == "late":
            self.stop.wait(self.delay)  # queries wait behind, as on an overloaded machine
            return super().evaluate(req, abandon)
        outcomes = super().evaluate(req, abandon)
        factor = 1.5 if self.behaviour == "lie" else float("nan")
        return [
            o if isinstance(o, str) else dataclasses.replace(o, fitness=o.fitness * factor) for o in outcomes
        ]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--id", required=True)
    parser.add_argument("--behaviour", choices=("lie", "nan", "silent", "late"), required=True)
    parser.add_argument("--delay", type=float, default=8.0, help="s each query of 'late' waits")
    args = parser.parse_args()
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    backend = RogueBackend(args.behaviour, stop, args.delay)
    backend.warm_up()
    info = WorkerInfo(args.id, backend.kind, 16, PROTOCOL_VERSION, "rogue")
    with zenoh_config.open_session(zenoh_config.build_config(connect=[args.connect]), wait=10) as session:
        Worker(session, info, backend, args.namespace).serve(stop)


if __name__ == "__main__":
    main()
