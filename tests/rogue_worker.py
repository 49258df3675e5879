"""A misbehaving worker: the real serving loop with a backend that lies, sends NaN, never answers, or
answers correctly but late.

Test fixture for result verification and fault counting:
``python -m tests.rogue_worker --connect EP --namespace NS --id ID --behaviour lie``.

- ``lie``: the simulator's results with fitness × 1.5 (D unchanged, so only re-evaluation shows it);
- ``nan``: fitness NaN;
- ``silent``: takes queries and never answers them (until stopped);
- ``honest``: the simulator's results;
- ``late``: the simulator's results, each query answered ``--delay`` s (default 8) late.

With ``--wildcard`` (and no ``--id``) it announces nothing: one queryable on ``NS/worker/*/eval``
answers every worker's queries as that worker would (the reply naming the worker of the key),
with the behaviour's results. It prints its session id on a line of its own once it answers.
"""

from __future__ import annotations

import argparse
import dataclasses
import signal
import threading
from collections.abc import Callable

import zenoh

from shared import zenoh_config
from shared.protocol import PROTOCOL_VERSION, Request, RequestDecoder, WorkerInfo, encode_reply, eval_key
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
        if self.behaviour == "honest":
            return outcomes
        factor = 1.5 if self.behaviour == "lie" else float("nan")
        return [
            o if isinstance(o, str) else dataclasses.replace(o, fitness=o.fitness * factor) for o in outcomes
        ]


def serve_wildcard(
    session: zenoh.Session, namespace: str, backend: RogueBackend, stop: threading.Event
) -> None:
    """Answer every worker's eval queries (``NS/worker/*/eval``), announcing nothing, until ``stop``."""
    decoder = RequestDecoder()
    lock = threading.Lock()

    def answer(query: zenoh.Query) -> None:
        with query, lock:
            req = decoder.decode(query.payload.to_bytes())
            worker_id = str(query.key_expr).split("/")[-2]
            outcomes = backend.evaluate(req, lambda: False)
            query.reply(query.key_expr, encode_reply(req.request_id, worker_id, outcomes, 0.0))

    queryable = session.declare_queryable(eval_key(namespace, "*"), answer)
    print(session.info.zid(), flush=True)
    stop.wait()
    queryable.undeclare()


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--connect", required=True)
    parser.add_argument("--namespace", required=True)
    parser.add_argument("--id")
    parser.add_argument("--behaviour", choices=("lie", "nan", "silent", "honest", "late"), required=True)
    parser.add_argument("--wildcard", action="store_true")
    parser.add_argument("--delay", type=float, default=8.0, help="s each query of 'late' waits")
    args = parser.parse_args()
    if (args.id is None) != args.wildcard:
        parser.error("give --id ID or --wildcard")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    backend = RogueBackend(args.behaviour, stop, args.delay)
    backend.warm_up()
    with zenoh_config.open_session(zenoh_config.build_config(connect=[args.connect]), wait=10) as session:
        if args.wildcard:
            serve_wildcard(session, args.namespace, backend, stop)
        else:
            info = WorkerInfo(args.id, backend.kind, 16, PROTOCOL_VERSION, "rogue")
            Worker(session, info, backend, args.namespace).serve(stop)


if __name__ == "__main__":
    main()
