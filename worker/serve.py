"""A worker's serving loop: announce, answer evaluation queries one at a time, drain on stop.

The worker declares its evaluation queryable first and its liveliness token
second (so a coordinator that sees the token can reach the queryable). Queries
arrive on zenoh's callback thread and are queued; the main thread evaluates
them one by one (CPU-bound: more cores, more worker processes). A malformed
request gets an error reply naming what is wrong, and the worker goes on.

Runs first, strangers after (docs/protocol.md §3): a query whose selector names a
live run (``?run=ID``, a run whose liveliness token ``NS/run/ID/alive`` is up) is
served before any other, and a stranger's request (no run, or one not live)
running when a run's query arrives is abandoned at its next chunk of steps with
a retryable reply; so a client flooding the worker with expensive requests
delays a run by one chunk at most.

Limits: a payload over the size limit is refused on arrival, before it is
copied; with ``max_queued`` queries waiting, the next gets a retryable "busy"
reply; a request still running ``max_seconds`` after it arrived (or its own
``timeout``, if sooner) is abandoned between chunks of steps.

On stop it keeps evaluating the requests that arrived before the stop for
:data:`STOP_GRACE` s, then answers whatever is left, and everything that
arrives after the stop, with a retryable "shutting down" error (the
coordinator sends them elsewhere at once), and withdraws its token and
queryables.
"""

from __future__ import annotations

import dataclasses
import queue
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from typing import Protocol

import msgpack
import zenoh

from shared.protocol import (
    MAX_REQUEST_BYTES,
    Request,
    RequestDecoder,
    WorkerInfo,
    alive_key,
    alive_pattern,
    check_size,
    encode_error,
    encode_reply,
    eval_key,
    info_key,
    run_key,
)
from shared.sim import Abandoned, TrialResult

MAX_QUEUED = 64
"""Default most eval queries waiting (not counting the one running); more get a "busy" reply."""
MAX_QUEUED_BYTES = 64 * 1024 * 1024
"""Most payload bytes of the queries waiting; a query that would pass it gets a "busy" reply."""
MAX_SECONDS = 600.0
"""Default s after its arrival at which a request still running is abandoned."""
STOP_GRACE = 0.3
"""s after a stop during which requests that arrived before it are still evaluated."""


class Retryable(Exception):
    """Raised by a backend that cannot take this request now (it is stopping): the reply is a
    retryable error and the coordinator sends the request elsewhere."""


class Backend(Protocol):
    kind: str

    def warm_up(self) -> None: ...

    def evaluate(self, req: Request, abandon: Callable[[], bool]) -> list[TrialResult | str]:
        """Per candidate a result or an error string; stop with ``Abandoned`` once ``abandon()``."""
        ...

    def status(self) -> dict:
        """Backend fields for the info reply (docs/protocol.md §6)."""
        ...


class _Abandon:
    """The check a running request polls: past its deadline, past the stop's grace, or (``stranger``:
    of no live run) a live run's query waiting behind it."""

    def __init__(self, worker: Worker, arrived: float, timeout: float, stranger: bool) -> None:
        self.worker, self.deadline, self.timeout = worker, arrived + timeout, timeout
        self.stranger = stranger
        self.reason = ""

    def __call__(self) -> bool:
        now = time.monotonic()
        if now > self.deadline:
            self.reason = f"request abandoned: still running {self.timeout:g} s after it arrived"
        elif self.worker.past_grace(now):
            self.reason = "stop"
        elif self.stranger and self.worker.a_run_waits():
            self.reason = "run"
        return bool(self.reason)


class Worker:
    """One worker on one session; :meth:`serve` runs until ``stop`` is set."""

    def __init__(
        self,
        session: zenoh.Session,
        info: WorkerInfo,
        backend: Backend,
        namespace: str,
        max_request_bytes: int = MAX_REQUEST_BYTES,
        max_queued: int = MAX_QUEUED,
        max_seconds: float = MAX_SECONDS,
    ) -> None:
        self.session = session
        self.info = info
        self.backend = backend
        self.namespace = namespace
        self.max_request_bytes = max_request_bytes
        self._decoder = RequestDecoder(max_request_bytes)  # used on the main thread only
        self.max_queued = max_queued
        self.max_seconds = max_seconds
        self.stats = {"requests": 0, "evaluations": 0, "errors": 0, "busy": False, "started": time.time()}
        self.serving: str | None = None
        """The run whose request is running ('' for a stranger's), None if none is."""
        self._lock = threading.Lock()  # stats are counted on zenoh's threads and the main thread
        self._arrived = threading.Condition(self._lock)
        self._waiting: dict[bool, deque] = {True: deque(), False: deque()}
        """Queries waiting: (arrival, size, query, run), those of live runs under True."""
        self._runs: set[str] = set()
        """Ids of the live runs (their liveliness tokens are up)."""
        self._queued_bytes = 0
        self._stop: threading.Event | None = None
        self._stopped_at: float | None = None

    def _count(self, **increments: int) -> None:
        with self._lock:
            for name, n in increments.items():
                self.stats[name] += n

    def _reply_info(self, query: zenoh.Query) -> None:
        with query:
            with self._lock:
                waiting = {own: [q[3] for q in w] for own, w in self._waiting.items()}
            doc = {
                **self.info.__dict__,
                **self.stats,
                "queued": len(waiting[True]) + len(waiting[False]),
                "serving": self.serving,
                "waiting_runs": sorted(set(waiting[True])),
                "waiting_strangers": len(waiting[False]),
            }
            doc.update(self.backend.status())
            query.reply(query.key_expr, msgpack.packb(doc))

    def a_run_waits(self) -> bool:
        """Whether a live run's query is waiting."""
        return bool(self._waiting[True])

    def _on_run(self, sample: zenoh.Sample) -> None:
        """A run's liveliness token came or went (``NS/run/ID/alive``)."""
        run = str(sample.key_expr).split("/")[-2]
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._runs.add(run)
            else:
                self._runs.discard(run)

    def _arrive(self, query: zenoh.Query) -> None:
        """On zenoh's thread: refuse at once what is oversize or finds the queue full, else queue it."""
        size = len(query.payload) if query.payload is not None else 0
        try:
            check_size(size, self.max_request_bytes)
        except ValueError as exc:
            self._count(requests=1, errors=1)
            with query:
                query.reply_err(encode_error(str(exc)))
            return
        run = query.parameters.get("run") or ""
        with self._lock:
            waiting = len(self._waiting[True]) + len(self._waiting[False])
            full = waiting >= self.max_queued or self._queued_bytes + size > MAX_QUEUED_BYTES
            if not full:
                self._queued_bytes += size
                self._waiting[run in self._runs].append((time.monotonic(), size, query, run))
                self._arrived.notify()
        if full:
            self._count(requests=1)
            busy = f"worker {self.info.worker_id} is busy ({waiting} queries waiting)"
            with query:
                query.reply_err(encode_error(busy, retry=True))

    def _next(self, timeout: float) -> tuple[float, zenoh.Query, str]:
        """The next waiting query (a live run's first), its arrival time and its run ('' if none);
        queue.Empty after ``timeout`` s."""
        with self._arrived:
            if not self._arrived.wait_for(lambda: self._waiting[True] or self._waiting[False], timeout):
                raise queue.Empty
            arrived, size, query, run = (self._waiting[True] or self._waiting[False]).popleft()
            self._queued_bytes -= size
        return arrived, query, run

    def stopped_at(self) -> float | None:
        """When this worker first saw its stop (monotonic s), or None while it runs."""
        if self._stopped_at is None and self._stop is not None and self._stop.is_set():
            self._stopped_at = time.monotonic()
        return self._stopped_at

    def past_grace(self, now: float) -> bool:
        """Stopped, and the grace for finishing earlier requests has run out."""
        stopped = self.stopped_at()
        return stopped is not None and now > stopped + STOP_GRACE

    def refuse(self, query: zenoh.Query) -> None:
        """Send the request elsewhere: this worker is shutting down."""
        with query:
            query.reply_err(encode_error(f"worker {self.info.worker_id} is shutting down", retry=True))

    def handle(self, query: zenoh.Query, arrived: float, run: str = "") -> None:
        """Answer one evaluation query of ``run`` ('' for none): a reply, or an error reply saying
        what is wrong."""
        with query:
            self._count(requests=1)
            self.stats["busy"] = True
            with self._lock:
                stranger = run not in self._runs
            self.serving = "" if stranger else run
            started = time.perf_counter()
            abandon = _Abandon(self, arrived, self.max_seconds, stranger)
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                req = self._decoder.decode(payload)
                if len(req.rule_sets) > self.info.capacity:
                    raise ValueError(
                        f"request of {len(req.rule_sets)} candidates exceeds this worker's capacity "
                        f"{self.info.capacity}"
                    )
                if req.timeout is not None and req.timeout < abandon.timeout:
                    abandon = _Abandon(self, arrived, req.timeout, stranger)
                outcomes = self.backend.evaluate(req, abandon)
            except Retryable as exc:
                query.reply_err(encode_error(str(exc), retry=True))
                return
            except Abandoned:
                if abandon.reason == "stop":
                    self.refuse(query)
                    return
                if abandon.reason == "run":
                    busy = f"worker {self.info.worker_id} is serving a run first: try again later"
                    query.reply_err(encode_error(busy, retry=True))
                    return
                self._count(errors=1)
                query.reply_err(encode_error(abandon.reason))
                return
            except ValueError as exc:
                self._count(errors=1)
                query.reply_err(encode_error(str(exc)))
                return
            except Exception as exc:  # a bug must not take the worker down
                self._count(errors=1)
                traceback.print_exc()
                query.reply_err(encode_error(f"internal worker error: {type(exc).__name__}: {exc}"))
                return
            finally:
                self.stats["busy"] = False
                self.serving = None
            self._count(evaluations=sum(not isinstance(o, str) for o in outcomes))
            reply = encode_reply(req.request_id, self.info.worker_id, outcomes, time.perf_counter() - started)
            # a result is never dropped on a busy link (zenoh may drop what is sent with DROP)
            query.reply(query.key_expr, reply, congestion_control=zenoh.CongestionControl.BLOCK)

    def serve(self, stop: threading.Event, ready: threading.Event | None = None) -> None:
        """Serve until ``stop``; a ``ValueError`` at once if a live worker already has this id.

        The token names this session (its id is what the coordinator sees as the replier), so that
        only this session's replies count as this worker's (docs/protocol.md §1, §7).
        """
        ns, wid = self.namespace, self.info.worker_id
        self.info = dataclasses.replace(self.info, session=str(self.session.info.zid()))
        for reply in self.session.liveliness().get(alive_pattern(ns, wid), timeout=2):
            if reply.ok is not None:
                other = WorkerInfo.from_alive_key(ns, str(reply.ok.key_expr))
                raise ValueError(f"worker id {wid!r} is already in use in namespace {ns!r} (on {other.host})")
        runs = self.session.liveliness().declare_subscriber(
            run_key(ns, "*", "alive"), self._on_run, history=True
        )
        evaluations = self.session.declare_queryable(eval_key(ns, wid), self._arrive)
        status = self.session.declare_queryable(info_key(ns, wid), self._reply_info)
        token = self.session.liveliness().declare_token(alive_key(ns, self.info))
        if ready is not None:
            ready.set()
        self._stop = stop
        try:
            while True:
                stopped = self.stopped_at()
                try:
                    arrived, query, run = self._next(timeout=0.1 if stopped is None else 0)
                except queue.Empty:
                    if stopped is not None:
                        break
                    continue
                if stopped is None or (arrived < stopped and not self.past_grace(time.monotonic())):
                    self.handle(query, arrived, run)
                else:
                    self.refuse(query)
        finally:
            token.undeclare()
            evaluations.undeclare()
            while True:
                try:
                    self.refuse(self._next(timeout=0)[1])
                except queue.Empty:
                    break
            status.undeclare()
            runs.undeclare()
