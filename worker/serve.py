"""A worker's serving loop: announce, answer evaluation queries one at a time, drain on stop.

The worker declares its evaluation queryable first and its liveliness token
second (so a coordinator that sees the token can reach the queryable). Queries
arrive on zenoh's callback thread and are queued; the main thread evaluates
them one by one (CPU-bound: more cores, more worker processes). A malformed
request gets an error reply naming what is wrong, and the worker goes on. On
stop it finishes the requests that arrived before the stop, answers later ones
with a retryable "shutting down" error (the coordinator sends them elsewhere
at once), then withdraws its token and queryables.
"""

from __future__ import annotations

import queue
import threading
import time
import traceback
from typing import Protocol

import msgpack
import zenoh

from shared.protocol import (
    MAX_REQUEST_BYTES,
    Request,
    WorkerInfo,
    alive_key,
    alive_pattern,
    decode_request,
    encode_error,
    encode_reply,
    eval_key,
    info_key,
)
from shared.sim import TrialResult


class Retryable(Exception):
    """Raised by a backend that cannot take this request now (it is stopping): the reply is a
    retryable error and the coordinator sends the request elsewhere."""


class Backend(Protocol):
    kind: str

    def warm_up(self) -> None: ...

    def evaluate(self, req: Request) -> list[TrialResult | str]: ...

    def status(self) -> dict:
        """Backend fields for the info reply (docs/protocol.md §6)."""
        ...


class Worker:
    """One worker on one session; :meth:`serve` runs until ``stop`` is set."""

    def __init__(
        self,
        session: zenoh.Session,
        info: WorkerInfo,
        backend: Backend,
        namespace: str,
        max_request_bytes: int = MAX_REQUEST_BYTES,
    ) -> None:
        self.session = session
        self.info = info
        self.backend = backend
        self.namespace = namespace
        self.max_request_bytes = max_request_bytes
        self.stats = {"requests": 0, "evaluations": 0, "errors": 0, "busy": False, "started": time.time()}
        self._queries: queue.Queue = queue.Queue()

    def _reply_info(self, query: zenoh.Query) -> None:
        with query:
            doc = {**self.info.__dict__, **self.stats, "queued": self._queries.qsize()}
            doc.update(self.backend.status())
            query.reply(query.key_expr, msgpack.packb(doc))

    def _arrive(self, query: zenoh.Query) -> None:
        self._queries.put((time.monotonic(), query))

    def refuse(self, query: zenoh.Query) -> None:
        """Send the request elsewhere: this worker is shutting down."""
        with query:
            query.reply_err(encode_error(f"worker {self.info.worker_id} is shutting down", retry=True))

    def handle(self, query: zenoh.Query) -> None:
        """Answer one evaluation query: a reply, or an error reply saying what is wrong."""
        with query:
            self.stats["requests"] += 1
            payload = query.payload.to_bytes() if query.payload is not None else b""
            started = time.perf_counter()
            try:
                req = decode_request(payload, self.max_request_bytes)
                if len(req.rule_sets) > self.info.capacity:
                    raise ValueError(
                        f"request of {len(req.rule_sets)} candidates exceeds this worker's capacity "
                        f"{self.info.capacity}"
                    )
                self.stats["busy"] = True
                outcomes = self.backend.evaluate(req)
            except Retryable as exc:
                query.reply_err(encode_error(str(exc), retry=True))
                return
            except ValueError as exc:
                self.stats["errors"] += 1
                query.reply_err(encode_error(str(exc)))
                return
            except Exception as exc:  # a bug must not take the worker down
                self.stats["errors"] += 1
                traceback.print_exc()
                query.reply_err(encode_error(f"internal worker error: {type(exc).__name__}: {exc}"))
                return
            finally:
                self.stats["busy"] = False
            self.stats["evaluations"] += sum(not isinstance(o, str) for o in outcomes)
            reply = encode_reply(req.request_id, self.info.worker_id, outcomes, time.perf_counter() - started)
            query.reply(query.key_expr, reply)

    def serve(self, stop: threading.Event, ready: threading.Event | None = None) -> None:
        """Serve until ``stop``; a ``ValueError`` at once if a live worker already has this id."""
        ns, wid = self.namespace, self.info.worker_id
        for reply in self.session.liveliness().get(alive_pattern(ns, wid), timeout=2):
            if reply.ok is not None:
                other = WorkerInfo.from_alive_key(ns, str(reply.ok.key_expr))
                raise ValueError(f"worker id {wid!r} is already in use in namespace {ns!r} (on {other.host})")
        evaluations = self.session.declare_queryable(eval_key(ns, wid), self._arrive)
        status = self.session.declare_queryable(info_key(ns, wid), self._reply_info)
        token = self.session.liveliness().declare_token(alive_key(ns, self.info))
        if ready is not None:
            ready.set()
        stopped_at = None
        try:
            while True:
                if stopped_at is None and stop.is_set():
                    stopped_at = time.monotonic()
                try:
                    arrived, query = self._queries.get(timeout=0.2)
                except queue.Empty:
                    if stopped_at is not None:
                        break
                    continue
                if stopped_at is None or arrived < stopped_at:
                    self.handle(query)
                else:
                    self.refuse(query)
        finally:
            token.undeclare()
            evaluations.undeclare()
            while True:
                try:
                    self.refuse(self._queries.get_nowait()[1])
                except queue.Empty:
                    break
            status.undeclare()
