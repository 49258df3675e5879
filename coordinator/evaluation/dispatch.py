"""The zenoh evaluator: send a generation's candidates to workers, gather their trial results.

Workers are discovered through their liveliness tokens and may join or leave
at any time. zenoh does not load-balance, so each worker is addressed on its
own key: a generation is cut into batches no larger than a worker's capacity,
and each worker has at most ``max_inflight`` queries outstanding (so it always
has the next batch queued). A query that errs, times out, ends without an ok
reply, or whose worker's token disappears, sends its candidates back to the
queue, preferably for another worker; late and duplicate replies are ignored.
A candidate that fails ``max_attempts`` times fails the run with every error.

All zenoh callbacks only put events on one queue; the evaluating thread owns
all state, so there are no locks. Results depend only on the candidates and
their seeds, never on which worker ran them or in which order they replied.
"""

from __future__ import annotations

import itertools
import json
import math
import queue
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import zenoh

from coordinator.evaluation.evaluate import Interrupted, TrialSpec
from shared import zenoh_config
from shared.protocol import (
    PROTOCOL_VERSION,
    ProtocolError,
    Request,
    WorkerInfo,
    alive_pattern,
    decode_error,
    decode_reply,
    encode_request,
    eval_key,
    run_key,
)
from shared.sim import TrialResult


class EvaluationError(RuntimeError):
    """The generation cannot be evaluated (a candidate failed everywhere, or no workers)."""


def default_timeout(kind: str, n_candidates: int, spec: TrialSpec) -> float:
    """Seconds to wait for one query: a simulated trial takes milliseconds, a real one its full time."""
    trial_time = spec.max_steps * spec.robot.dt
    if kind == "sim":
        return 30.0 + 0.01 * n_candidates * spec.max_steps / 2000
    return n_candidates * (2.0 * trial_time + 300.0)


@dataclass
class _Query:
    worker: str
    indices: list[int]


@dataclass
class _Worker:
    info: WorkerInfo
    inflight: set[int] = field(default_factory=set)


class ZenohEvaluator:
    """Evaluates candidates on the workers reachable through ``session``.

    kinds: the worker kinds it sends work to (None: every kind). Seconds per query: ``timeout``
    for every kind, else ``timeouts[kind]``, else :func:`default_timeout`. After :meth:`evaluate`,
    ``served_by[i]`` is the id of the worker whose result candidate i got.
    """

    def __init__(
        self,
        session: zenoh.Session,
        spec: TrialSpec,
        namespace: str,
        *,
        max_inflight: int = 2,
        batch_size: int | None = None,
        timeout: float | None = None,
        wait_workers: float | None = None,
        max_attempts: int = 3,
        stop: Callable[[], bool] = lambda: False,
        say: Callable[[str], None] = lambda msg: print(f"animat: {msg}", file=sys.stderr),
        on_close: Callable[[], None] = lambda: None,
        waiting: str | None = None,
        kinds: frozenset[str] | None = None,
        timeouts: dict[str, float] | None = None,
    ) -> None:
        self.session = session
        self.spec = spec
        self.namespace = namespace
        self.max_inflight = max_inflight
        self.batch_size = batch_size
        self.timeout = timeout
        self.wait_workers = wait_workers
        self.max_attempts = max_attempts
        self.stop = stop
        self.say = say
        self.on_close = on_close
        self.kinds = kinds
        self.timeouts = timeouts or {}
        of_kind = "" if kinds is None else " or ".join(sorted(kinds)) + " "
        self.waiting = (
            waiting or f"no {of_kind}worker in namespace {namespace!r} yet: waiting for one to join"
        )
        self.workers: dict[str, _Worker] = {}
        self.served_by: list[str] = []
        self._events: queue.Queue = queue.Queue()
        self._queries: dict[int, _Query] = {}
        self._ids = itertools.count()
        self._ignored: set[str] = set()
        self._said_waiting = -math.inf
        self._alive = session.liveliness().declare_subscriber(
            alive_pattern(namespace), self._on_alive, history=True
        )

    # -- zenoh callbacks: events only ---------------------------------------------------------

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self._events.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _on_reply(self, qid: int) -> tuple[Callable, Callable]:
        def reply(r: zenoh.Reply) -> None:
            if r.ok is not None:
                self._events.put(("ok", qid, r.ok.payload.to_bytes()))
            else:
                message, retry = decode_error(r.err.payload.to_bytes())
                self._events.put(("retry" if retry else "err", qid, message))

        def done() -> None:
            self._events.put(("done", qid, None))

        return reply, done

    # -- worker pool ----------------------------------------------------------------------------

    def _worker_event(self, key: str, alive: bool, requeue: Callable[[_Query, str], None]) -> None:
        try:
            info = WorkerInfo.from_alive_key(self.namespace, key)
        except ProtocolError as exc:
            if key not in self._ignored:
                self._ignored.add(key)
                self.say(f"ignoring {exc}")
            return
        if alive:
            if info.protocol != PROTOCOL_VERSION:
                if key not in self._ignored:
                    self._ignored.add(key)
                    self.say(
                        f"ignoring worker {info.worker_id}: protocol {info.protocol}, not {PROTOCOL_VERSION}"
                    )
                return
            if self.kinds is not None and info.kind not in self.kinds:
                return  # another kind's worker: this run never sends it work (coordinator.evaluation.routing)
            self.workers.setdefault(info.worker_id, _Worker(info))
            return
        gone = self.workers.pop(info.worker_id, None)
        if gone is not None:
            if gone.inflight:
                n = sum(len(self._queries[qid].indices) for qid in gone.inflight)
                self.say(f"worker {info.worker_id} left with {n} candidates in flight: re-sending them")
            for qid in sorted(gone.inflight):
                requeue(self._queries.pop(qid), f"worker {info.worker_id} left during the evaluation")

    def pump(self, seconds: float = 0.0) -> None:
        """Take in worker joins and leaves for up to ``seconds`` (between generations too)."""
        deadline = time.monotonic() + seconds
        while True:
            try:
                event = self._events.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return
            if event[0] == "alive":
                self._worker_event(event[1], event[2], lambda q, e: None)

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, rule_sets: np.ndarray, seeds: np.ndarray) -> list[TrialResult]:
        n = len(rule_sets)
        results: list[TrialResult | None] = [None] * n
        served: list[str] = [""] * n
        pending: deque[int] = deque(range(n))
        failures: dict[int, list[tuple[str, str]]] = {i: [] for i in range(n)}
        remaining = n
        waiting_since: float | None = None

        def requeue(q: _Query, error: str) -> None:
            for i in q.indices:
                if results[i] is None:
                    failures[i].append((q.worker, error))
                    if len(failures[i]) >= self.max_attempts:
                        tries = "; ".join(f"{w}: {e}" for w, e in failures[i])
                        raise EvaluationError(f"candidate {i} failed on every try ({tries})")
                    pending.appendleft(i)

        def finish(qid: int) -> _Query | None:
            q = self._queries.pop(qid, None)
            if q is not None and q.worker in self.workers:
                self.workers[q.worker].inflight.discard(qid)
            return q

        try:
            while remaining:
                if self.stop():
                    raise Interrupted()
                self._dispatch(pending, failures, rule_sets, seeds, n)
                if not self.workers:
                    waiting_since = waiting_since or time.monotonic()
                    self._no_workers(waiting_since)
                else:
                    waiting_since = None
                try:
                    kind, key, data = self._events.get(timeout=0.1)
                except queue.Empty:
                    continue
                if kind == "alive":
                    self._worker_event(key, data, requeue)
                elif kind == "ok":
                    q = finish(key)
                    if q is None:
                        continue  # late or duplicate: already re-sent or answered
                    try:
                        outcomes = decode_reply(data, len(q.indices))
                    except ProtocolError as exc:
                        requeue(q, f"bad reply: {exc}")
                        continue
                    for i, out in zip(q.indices, outcomes):
                        if results[i] is not None:
                            continue
                        if not isinstance(out, str) and len(out.activity) != rule_sets.shape[1]:
                            out = f"bad reply: activity of {len(out.activity)} rules for {rule_sets.shape[1]}"
                        if isinstance(out, str):
                            requeue(_Query(q.worker, [i]), out)
                        else:
                            results[i] = out
                            served[i] = q.worker
                            remaining -= 1
                elif kind == "retry":  # not the candidates' fault: the worker is leaving
                    q = finish(key)
                    if q is not None:
                        self.workers.pop(q.worker, None)
                        pending.extendleft(i for i in reversed(q.indices) if results[i] is None)
                elif kind in ("err", "done"):
                    q = finish(key)
                    if q is not None:
                        requeue(q, data if kind == "err" else "query ended without a reply")
        except BaseException:
            for qid in list(self._queries):
                finish(qid)
            raise
        self.served_by = served
        return results  # type: ignore[return-value]

    def _no_workers(self, since: float) -> None:
        now = time.monotonic()
        if now - since >= 2.0 and now - self._said_waiting >= 30.0:
            self._said_waiting = now
            bound = "" if self.wait_workers is not None else "; --wait-workers S stops waiting after S s"
            self.say(f"{self.waiting} ({zenoh_config.waited(now - since)} so far{bound})")
        waited = now - since
        if self.wait_workers is not None and waited > self.wait_workers:
            raise EvaluationError(f"no worker joined within {self.wait_workers:g} s")

    def _dispatch(self, pending, failures, rule_sets, seeds, n) -> None:
        if not pending or not self.workers:
            return
        for wid in sorted(self.workers):
            worker = self.workers[wid]
            while pending and len(worker.inflight) < self.max_inflight:
                fair = max(1, math.ceil(n / (self.max_inflight * len(self.workers))))
                size = min(self.batch_size or worker.info.capacity, worker.info.capacity, fair)
                batch = self._take(pending, failures, wid, size)
                if not batch:
                    break
                self._send(worker, batch, rule_sets, seeds)

    def _take(self, pending: deque, failures: dict, wid: str, size: int) -> list[int]:
        """Up to ``size`` pending candidates for worker ``wid``.

        A candidate that failed on ``wid`` goes elsewhere while some live worker has not failed it;
        once every live worker has, any may retry it (until max_attempts).
        """
        batch = []
        for i in list(pending):
            if len(batch) == size:
                break
            failed_on = {w for w, _ in failures[i]}
            if wid not in failed_on or failed_on >= self.workers.keys():
                batch.append(i)
                pending.remove(i)
        return batch

    def _send(self, worker: _Worker, batch: list[int], rule_sets: np.ndarray, seeds: np.ndarray) -> None:
        qid = next(self._ids)
        s = self.spec
        payload = encode_request(
            Request(
                rule_sets=rule_sets[batch],
                seeds=seeds[batch],
                maze=s.maze,
                start=s.start or s.maze.default_start,
                robot=s.robot,
                fuzzy=s.fuzzy,
                max_steps=s.max_steps,
                blame_window=s.blame_window,
                request_id=str(qid),
            )
        )
        self._queries[qid] = _Query(worker.info.worker_id, batch)
        worker.inflight.add(qid)
        kind = worker.info.kind
        timeout = self.timeout or self.timeouts.get(kind) or default_timeout(kind, len(batch), s)
        reply, done = self._on_reply(qid)
        self.session.get(
            eval_key(self.namespace, worker.info.worker_id),
            zenoh.handlers.Callback(reply, done),
            payload=payload,
            timeout=timeout,
        )

    def close(self) -> None:
        self._alive.undeclare()
        self.on_close()


class RunPublisher:
    """Publishes a run's generation records and status for monitors, and answers history queries.

    Keys: ``NS/run/ID/generation`` (each record, JSON), ``NS/run/ID/status`` (JSON
    {"run", "state": running | finished | stopped | failed, ...}; the end states carry
    every record too, for a monitor that missed some and can no longer ask), the
    queryable ``NS/run/ID/history`` (a JSON list of every record so far), and the
    liveliness token ``NS/run/ID/alive`` (gone when the coordinator is, however it ends).
    Puts block rather than drop under congestion: they are few and monitors rely on them.
    """

    def __init__(self, session: zenoh.Session, namespace: str, run_id: str, about: dict) -> None:
        self.session = session
        self.run_id = run_id
        self.records: list[dict] = []
        self.about = {"run": run_id, **about}
        self._keys = {k: run_key(namespace, run_id, k) for k in ("generation", "status", "history", "alive")}
        self._history = session.declare_queryable(self._keys["history"], self._reply_history)
        self._token = session.liveliness().declare_token(self._keys["alive"])
        self.status("running")

    def _reply_history(self, query: zenoh.Query) -> None:
        with query:
            query.reply(query.key_expr, json.dumps({**self.about, "records": self.records}).encode())

    def _put(self, what: str, doc: dict) -> None:
        self.session.put(
            self._keys[what], json.dumps(doc).encode(), congestion_control=zenoh.CongestionControl.BLOCK
        )

    def record(self, record: dict) -> None:
        self.records.append(record)
        self._put("generation", {"run": self.run_id, **record})

    def status(self, state: str, **extra: object) -> None:
        """Publish the run's state; an end state (not ``running``) carries the records as well."""
        doc = {**self.about, "state": state, **extra}
        if state != "running":
            doc["records"] = self.records
        self._put("status", doc)

    def close(self) -> None:
        self._history.undeclare()
        self._token.undeclare()
