"""A misbehaving worker: the real serving loop with a backend that lies, sends NaN, never answers, or
answers correctly but late.

Test fixture for result verification and fault counting:
``python -m tests.rogue_worker --connect EP --namespace NS --id ID --behaviour lie``.

- ``lie``: the simulator's results with fitness × 1.5 (D unchanged, so only re-evaluation shows it);
- ``inflate``: a random ``--share`` (default 2 %) of results with D and fitness × 1.05 (within the
  maze's diagonal);
- ``sabotage``: results with D ≥ ``--above`` m (default 4.4) with D and fitness halved;
- ``nan``: fitness NaN;
- ``silent``: takes queries and never answers them (until stopped);
- ``honest``: the simulator's results;
- ``late``: the simulator's results, each query answered ``--delay`` s (default 8) late.

The lying behaviours (lie, inflate, sabotage, nan) give ``--after`` honest results first (default 0).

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

import numpy as np
import zenoh

from shared import zenoh_config
from shared.protocol import PROTOCOL_VERSION, Request, RequestDecoder, WorkerInfo, encode_reply, eval_key
from shared.sim import TrialResult
from worker.serve import Worker
from worker.sim.backend import SimulatedBackend


class RogueBackend(SimulatedBackend):
    def __init__(self, behaviour: str, stop: threading.Event, args: argparse.Namespace) -> None:
        super().__init__()
        self.behaviour = behaviour
        self.stop = stop
        self.args = args
        self.honest_left = args.after
        self.rng = np.random.default_rng()

    def evaluate(self, req: Request, abandon: Callable[[], bool] | None = None) -> list[TrialResult | str]:
        if self.behaviour == "silent":
            self.stop.wait()
            raise ValueError("stopped")
        if self.behaviour == "late":
            self.stop.wait(self.args.delay)  # queries wait behind, as on an overloaded machine
            return super().evaluate(req, abandon)
        outcomes = super().evaluate(req, abandon)
        if self.behaviour == "honest":
            return outcomes
        return [o if isinstance(o, str) else self.lie(o, req.maze.diagonal) for o in outcomes]

    def lie(self, result: TrialResult, diagonal: float) -> TrialResult:
        if self.honest_left > 0:
            self.honest_left -= 1
            return result
        if self.behaviour == "lie":
            return dataclasses.replace(result, fitness=result.fitness * 1.5)
        if self.behaviour == "nan":
            return dataclasses.replace(result, fitness=float("nan"))
        if self.behaviour == "inflate" and self.rng.random() < self.args.share:
            d = min(result.distance * 1.05, diagonal)
            return dataclasses.replace(result, distance=d, fitness=d)
        if self.behaviour == "sabotage" and result.distance >= self.args.above:
            return dataclasses.replace(result, distance=result.distance / 2, fitness=result.fitness / 2)
        return result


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
    behaviours = ("lie", "inflate", "sabotage", "nan", "silent", "honest", "late")
    parser.add_argument("--behaviour", choices=behaviours, required=True)
    parser.add_argument("--wildcard", action="store_true")
    parser.add_argument("--delay", type=float, default=8.0, help="s each query of 'late' waits")
    parser.add_argument("--share", type=float, default=0.02, help="share of results 'inflate' inflates")
    parser.add_argument("--above", type=float, default=4.4, help="D (m) from which 'sabotage' halves")
    parser.add_argument("--after", type=int, default=0, help="honest results before lying")
    args = parser.parse_args()
    if (args.id is None) != args.wildcard:
        parser.error("give --id ID or --wildcard")
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    backend = RogueBackend(args.behaviour, stop, args)
    backend.warm_up()
    with zenoh_config.open_session(zenoh_config.build_config(connect=[args.connect]), wait=10) as session:
        if args.wildcard:
            serve_wildcard(session, args.namespace, backend, stop)
        else:
            info = WorkerInfo(args.id, backend.kind, 16, PROTOCOL_VERSION, "rogue")
            Worker(session, info, backend, args.namespace).serve(stop)


if __name__ == "__main__":
    main()
