"""The zenoh evaluator: send a generation's candidates to workers, check and gather their results.

Workers are discovered through their liveliness tokens and may join or leave
at any time; ``coordinator.evaluation.workers`` keeps the table and the faults
held against each. zenoh does not load-balance, so each worker is addressed on
its own key: work is cut into batches no larger than a worker's capacity, and
each worker has at most ``max_inflight`` queries outstanding (so it always has
the next batch queued). A query that errs, times out, ends without an ok reply,
or whose worker leaves, sends its candidates back to the queue, preferably for
another worker; late and duplicate replies are ignored, and so is a reply from any
session but the one whose token announced the worker (a queryable that answers on
other workers' keys, a wildcard, is named once and never held against the worker
it shadows: ``WorkerTable.replied_by``). A robot worker standing in
another maze than the run's (its arena, docs/protocol.md §1) is no worker of the
run: it is never sent a trial, and a run with no other worker waits, saying where
the robots stand (never evaluating in this process instead).

Every result is checked for plausibility, and a sample is re-evaluated on
another worker or in this process (``coordinator.evaluation.verify``): a worker
whose result differs is quarantined and its results of the generation are
redone elsewhere. A candidate that failed on every trusted worker is evaluated
in this process; only if that fails too does the run fail. Trajectories are
asked for only where the run keeps them: by the re-evaluation of the kept
results, and from robots (whose trials cannot be repeated).

All zenoh callbacks only put events on one queue; the evaluating thread owns
all state, so there are no locks. Results depend only on the candidates and
their seeds, never on which worker ran them or in which order they replied.
"""

from __future__ import annotations

import itertools
import math
import queue
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import zenoh

from coordinator.evaluation.evaluate import InProcessEvaluator, Interrupted, TrialSpec
from coordinator.evaluation.verify import (
    IN_PROCESS,
    PROBATION,
    VERIFY_SHARE,
    Verifier,
    kept_indices,
    plausibility_error,
)
from coordinator.evaluation.workers import MAX_FAULTS, NO_REPLY, WorkerTable
from shared import zenoh_config
from shared.protocol import (
    ProtocolError,
    RequestEncoder,
    alive_pattern,
    decode_error,
    decode_reply,
    eval_key,
)
from shared.sim import TrialResult


class EvaluationError(RuntimeError):
    """The generation cannot be evaluated (a candidate is invalid, or no workers)."""


def default_timeout(kind: str, n_candidates: int, spec: TrialSpec) -> float:
    """Seconds to wait for one query: a simulated trial takes milliseconds, a real one its full time."""
    trial_time = spec.max_steps * spec.robot.dt
    if kind == "sim":
        return 30.0 + 0.01 * n_candidates * spec.max_steps / 2000
    return n_candidates * (2.0 * trial_time + 300.0)


def _short(message: str, limit: int = 200) -> str:
    """A worker's message cut to ``limit`` characters (it goes to stderr and quarantine.jsonl)."""
    return message if len(message) <= limit else message[: limit - 3] + "..."


@dataclass(eq=False)
class _Task:
    """One evaluation of candidate ``index``; a check of another worker's result (``avoid``: that
    worker) runs only on a simulated worker, so that it can match exactly; ``here``: only in
    this process."""

    index: int
    avoid: frozenset[str] = frozenset()
    trajectory: bool = False
    here: bool = False
    failures: list[tuple[str, str, int]] = field(default_factory=list)
    """(worker, error, query id) of each failed try."""
    result: TrialResult | None = None
    by: str | None = None
    query: int | None = None

    def may_run_on(self, wid: str, kind: str) -> bool:
        if self.here or (self.avoid and (wid in self.avoid or kind != "sim")):
            return False
        return all(w != wid for w, _, _ in self.failures)


@dataclass(eq=False)
class _Query:
    qid: int
    worker: str
    tasks: list[_Task]
    timeout: float
    answered: bool = False
    sent: float = field(default_factory=time.monotonic)


class ZenohEvaluator:
    """Evaluates candidates on the workers reachable through ``session``.

    kinds: the worker kinds it sends work to (None: every kind). Seconds per query: ``timeout``
    for every kind, else ``timeouts[kind]``, else :func:`default_timeout`. verify_share: the
    random share of results re-evaluated (besides the kept ones and those of workers on
    probation); on_quarantine(worker, reason) records a quarantine; quarantined: the workers a
    resumed run had already quarantined; say: notices, warn: what the user must see even when
    notices are off (quarantines, doubled ids). After :meth:`evaluate`, ``served_by[i]`` is who
    produced candidate i's result: a worker id, or ``in-process``.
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
        verify_share: float = VERIFY_SHARE,
        probation: int = PROBATION,
        max_faults: int = MAX_FAULTS,
        stop: Callable[[], bool] = lambda: False,
        say: Callable[[str], None] = lambda msg: print(f"animat: {msg}", file=sys.stderr),
        warn: Callable[[str], None] | None = None,
        on_quarantine: Callable[[str, str], None] = lambda worker_id, reason: None,
        quarantined: dict[str, str] | None = None,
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
        self.stop = stop
        self.say = say
        self.warn = warn or say
        self.on_close = on_close
        self.timeouts = timeouts or {}
        of_kind = "" if kinds is None else " or ".join(sorted(kinds)) + " "
        self.waiting = (
            waiting or f"no {of_kind}worker in namespace {namespace!r} yet: waiting for one to join"
        )
        start = spec.start or spec.maze.default_start
        self._no_arena = f"no {of_kind}worker stands in maze {spec.maze.name} (start {start})"
        self.table = WorkerTable(
            namespace, say, self.warn, on_quarantine, quarantined, max_faults, kinds,
            maze=spec.maze, start=spec.start or None,
        )  # fmt: skip
        self.verifier = Verifier(spec, self.table, verify_share, probation)
        self._here = InProcessEvaluator(spec)
        self._encoder = RequestEncoder(
            spec.maze, start, spec.robot, spec.fuzzy, spec.max_steps, spec.blame_window, spec.credit
        )
        self.served_by: list[str] = []
        self._events: queue.Queue = queue.Queue()
        self._queries: dict[int, _Query] = {}
        self._ids = itertools.count()
        self._charged: set[int] = set()
        self._said_waiting = -math.inf
        self._alive = session.liveliness().declare_subscriber(
            alive_pattern(namespace), self._on_alive, history=True
        )

    @property
    def workers(self) -> dict:
        """The live workers by id."""
        return self.table.alive

    # -- zenoh callbacks: events only ---------------------------------------------------------

    def _on_alive(self, sample: zenoh.Sample) -> None:
        self._events.put(("alive", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    def _on_reply(self, qid: int) -> tuple[Callable, Callable]:
        def reply(r: zenoh.Reply) -> None:
            replier = str(r.replier_id.zid) if r.replier_id is not None else None
            if r.ok is not None:
                self._events.put(("ok", qid, (r.ok.payload.to_bytes(), replier)))
            else:
                self._events.put(("err", qid, (r.err.payload.to_bytes(), replier)))

        def done() -> None:
            self._events.put(("done", qid, None))

        return reply, done

    # -- worker table ---------------------------------------------------------------------------

    def _worker_event(self, key: str, alive: bool, requeue: Callable[[_Query, str | None], None]) -> None:
        gone = self.table.on_token(key, alive)
        if gone is not None and gone.inflight:
            n = sum(len(self._queries[qid].tasks) for qid in gone.inflight)
            self.say(f"worker {gone.worker_id} left with {n} candidates in flight: re-sending them")
            for qid in sorted(gone.inflight):
                requeue(self._queries.pop(qid), None)

    def _recall_untrusted(self, requeue: Callable[[_Query, str | None], None]) -> None:
        """Take back the queries of workers no longer believed (quarantined, or their id is doubled)."""
        for wid, worker in self.table.alive.items():
            if worker.inflight and not self.table.believed(wid):
                for qid in sorted(worker.inflight):
                    requeue(self._queries.pop(qid), None)
                worker.inflight.clear()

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
        """Every candidate's result, from the workers (or this process), its sample verified.

        Re-evaluations go to another worker (this process if there is none); the results of a
        worker found wrong are all redone, and the sample is drawn again, until none is wrong.
        The checks known before any result (the random share; a lone candidate, Mich1's, which
        is the generation's best) are sent as soon as their candidate is, and run beside them.
        """
        tasks = [_Task(i) for i in range(len(rule_sets))]
        early = self._run(
            tasks, rule_sets, seeds, self.verifier.known_before(len(tasks), seeds), speculate=True
        )
        results: list[TrialResult] = [t.result for t in tasks]  # type: ignore[misc]
        by: list[str] = [t.by for t in tasks]  # type: ignore[misc]
        checked: set[int] = set()
        while todo := self.verifier.to_check(results, by, seeds, checked):
            ready = {}  # checks by another worker than the original's, those with trajectories first
            for t in sorted(early, key=lambda t: len(t.result.trajectory)):
                if t.by != by[t.index]:
                    ready[t.index] = t
            early = []
            checks = [ready.get(i) or _Task(i, avoid=frozenset({by[i]}), trajectory=keep) for i, keep in todo]
            self._run([c for c in checks if c.result is None], rule_sets, seeds)
            wrong: set[str] = set()
            for c in checks:
                i = c.index
                here = partial(self._in_process, rule_sets, seeds, i)
                results[i], by[i], found = self.verifier.judge((results[i], by[i]), (c.result, c.by), here)
                wrong |= found
                checked.add(i)
            redo = [_Task(i) for i, wid in enumerate(by) if wid in wrong]
            if redo:
                self.warn(
                    f"re-evaluating {len(redo)} results of {', '.join(sorted(wrong))} of this generation"
                )
                self._run(redo, rule_sets, seeds)
                for t in redo:
                    results[t.index], by[t.index] = t.result, t.by  # type: ignore[call-overload]
                    checked.discard(t.index)
        self.served_by = by
        return results

    def _in_process(self, rule_sets: np.ndarray, seeds: np.ndarray, index: int) -> TrialResult:
        """Candidate ``index`` evaluated in this process (with its trajectory)."""
        return self._here.evaluate(rule_sets[[index]], seeds[[index]])[0]

    def _run(
        self,
        tasks: list[_Task],
        rule_sets: np.ndarray,
        seeds: np.ndarray,
        early: set[int] = frozenset(),
        speculate: bool = False,
    ) -> list[_Task]:
        """Give every task a result: from the workers, or (where none may take it) from this process.

        early: indices of tasks to check at once: each, once on a simulated worker, gets a check
        (after the other tasks, on another worker, or here while the workers work). speculate:
        once every task is sent, a worker slot that would idle checks the results the run would
        keep if no better came (the best so far, the best adequate so far). Returns those
        checks, finished.
        """
        pending: deque[_Task] = deque(tasks)
        left = len(tasks)
        waiting_since: float | None = None
        twins: list[_Task] = []
        unchecked = [t for t in tasks if t.index in early]

        def requeue(q: _Query, error: str | None) -> None:
            """Send ``q``'s unfinished tasks again; ``error``: a failed try (None: not their fault)."""
            for t in reversed(q.tasks):
                if t.result is None:
                    if error is not None:
                        t.failures.append((q.worker, error, q.qid))
                    pending.appendleft(t)

        try:
            while left:
                if self.stop():
                    raise Interrupted()
                trusted = self.table.trusted()
                left -= self._settle(pending, trusted, rule_sets, seeds)
                self._dispatch(pending, trusted, rule_sets, seeds, len(tasks))
                if unchecked and (new := [c for t in unchecked if (c := self._twin(t, len(tasks) == 1))]):
                    unchecked = [t for t in unchecked if t.index not in {c.index for c in new}]
                    twins += new
                    pending.extend(new)
                    left += len(new)
                    continue  # send them (or run them here) now, not after the next event
                if (
                    speculate
                    and not pending
                    and self._idle(trusted)
                    and (guess := self._kept_so_far(tasks, twins))
                ):
                    twins.append(guess)
                    pending.append(guess)
                    left += 1
                    continue
                if left and not self.table.usable():
                    waiting_since = waiting_since or time.monotonic()
                    self._no_workers(waiting_since)
                else:
                    waiting_since = None
                try:
                    kind, qid, data = self._events.get(timeout=0.1)
                except queue.Empty:
                    continue
                if kind == "alive":
                    self._worker_event(qid, data, requeue)
                else:
                    left -= self._reply_event(kind, qid, data, requeue, pending, rule_sets, seeds)
                self._recall_untrusted(requeue)
        finally:
            for qid in list(self._queries):
                self._release(self._queries.pop(qid))
        return twins

    def _idle(self, trusted: list[str]) -> bool:
        """Whether a trusted simulated worker has a free slot (``max_inflight``)."""
        return any(
            self.table.kinds[w] == "sim" and len(self.table.alive[w].inflight) < self.max_inflight
            for w in trusted
        )

    def _kept_so_far(self, tasks: list[_Task], twins: list[_Task]) -> _Task | None:
        """A check (with trajectory) of a result the run would keep were the finished results all
        (the best, the best adequate), if a simulated worker gave it and it has no such check yet."""
        done = [t for t in tasks if t.result is not None and self.table.kinds.get(t.by) == "sim"]
        if not done:
            return None
        checked = {c.index for c in twins if c.trajectory}
        for k in sorted(kept_indices([t.result for t in done], self.spec)):
            if done[k].index not in checked:
                return _Task(done[k].index, avoid=frozenset({done[k].by}), trajectory=True)
        return None

    def _twin(self, task: _Task, lone: bool) -> _Task | None:
        """The check of ``task`` once it is in flight on a simulated worker (None before, or on a
        robot). A ``lone`` candidate's (so kept, with its trajectory) runs in this process, which
        has nothing else to do meanwhile; another's on another worker."""
        wid = next((q.worker for q in self._queries.values() if task in q.tasks), None)
        if wid is None or self.table.kinds.get(wid) != "sim":
            return None
        return _Task(task.index, avoid=frozenset({wid}), trajectory=lone, here=lone)

    def _release(self, q: _Query) -> None:
        worker = self.table.alive.get(q.worker)
        if worker is not None:
            worker.inflight.discard(q.qid)

    def _reply_event(self, kind, qid, data, requeue, pending, rule_sets, seeds) -> int:
        """Take in one reply event of query ``qid``; returns the number of tasks it finished."""
        q = self._queries.get(qid)
        if q is None:
            return 0  # late: its tasks were already sent elsewhere or finished
        if kind == "done":
            del self._queries[qid]
            if not q.answered:
                self._release(q)
                if time.monotonic() - q.sent >= 0.95 * q.timeout:  # zenoh's Timeout ended it
                    self._timed_out(q, requeue)
                else:
                    self._fault(q, NO_REPLY, "a query ended without a reply", requeue)
            return 0
        payload, replier = data
        # zenoh's own Timeout comes from this session (replier None) or a router: the end decides
        zenohs = kind == "err" and payload == b"Timeout"
        if not self.table.replied_by(q.worker, replier, quiet=zenohs):
            return 0  # not from the session that announced the worker: not the worker's reply
        if q.answered:
            return 0  # a second reply from the worker's session: ignored
        q.answered = True
        self._release(q)
        if kind == "err":
            message, retry = decode_error(payload)
            message = _short(message)
            if retry:  # not the candidates' fault: the worker is busy or leaving
                self.table.rest(q.worker)
                requeue(q, None)
            elif zenohs:  # the worker's own zenoh: no reply by the query's timeout
                self._timed_out(q, requeue)
            else:
                requeue(q, message)
            return 0
        self.table.answered(q.worker)
        try:
            outcomes = decode_reply(payload, len(q.tasks))
            for t, out in zip(q.tasks, outcomes):
                wrong = None if isinstance(out, str) else self._implausible(out, t, rule_sets, seeds)
                if wrong:
                    raise ProtocolError(wrong)
        except ProtocolError as exc:
            self._fault(q, "bad reply", f"bad reply: {_short(str(exc))}", requeue)
            return 0
        finished = 0
        for t, out in zip(q.tasks, outcomes):
            if t.result is not None:
                continue
            if isinstance(out, str):
                requeue(_Query(qid, q.worker, [t], q.timeout), _short(out))
            else:
                self._finish(t, out, q.worker, qid)
                finished += 1
        return finished

    def _timed_out(self, q: _Query, requeue) -> None:
        """``q`` got no reply by its timeout: its worker is quarantined."""
        self.table.quarantine(q.worker, f"no reply within {q.timeout:g} s")
        self._charged.add(q.qid)
        requeue(q, f"no reply within {q.timeout:g} s")

    def _fault(self, q: _Query, kind: str, message: str, requeue) -> None:
        """Charge ``q``'s worker a fault now (not again when others evaluate its candidates)."""
        self._charged.add(q.qid)
        self.table.fault(q.worker, kind, message)
        requeue(q, message)

    def _implausible(
        self, out: TrialResult, t: _Task, rule_sets: np.ndarray, seeds: np.ndarray
    ) -> str | None:
        if out.seed != seeds[t.index]:
            return f"seed {out.seed} for {seeds[t.index]}"
        return plausibility_error(out, self.spec, rule_sets.shape[1])

    def _finish(self, t: _Task, result: TrialResult, by: str, qid: int | None) -> None:
        """``t``'s result; the workers that erred on it are charged a fault (once per query)."""
        t.result, t.by, t.query = result, by, qid
        for wid, error, failed in t.failures:
            if wid != by and failed not in self._charged:
                self._charged.add(failed)
                self.table.fault(wid, "error", f"erred on a candidate {by} evaluated: {error}")

    def _settle(
        self, pending: deque[_Task], trusted: list[str], rule_sets: np.ndarray, seeds: np.ndarray
    ) -> int:
        """Evaluate here the tasks no trusted worker may take: checks with no other worker, and
        candidates that failed on every trusted worker (if they fail here too, the run fails)."""
        orphans = [
            t
            for t in pending
            if (t.here or t.avoid or t.failures)
            and not any(t.may_run_on(w, self.table.kinds[w]) for w in trusted)
        ]
        for t in orphans:
            pending.remove(t)
            try:
                result = self._in_process(rule_sets, seeds, t.index)
            except ValueError as exc:
                tries = "; ".join(f"{w}: {e}" for w, e, _ in t.failures)
                raise EvaluationError(
                    f"candidate {t.index} failed on every worker and in this process ({tries}; here: {exc})"
                ) from None
            self._finish(t, result, IN_PROCESS, None)
        return len(orphans)

    def _no_workers(self, since: float) -> None:
        now = time.monotonic()
        if now - since >= 2.0 and now - self._said_waiting >= 30.0:
            self._said_waiting = now
            bound = "" if self.wait_workers is not None else "; --wait-workers S stops waiting after S s"
            untrusted = ", ".join(sorted(self.table.alive))
            elsewhere = self.table.arenas_elsewhere()
            if untrusted:
                waiting = (
                    f"no worker to trust ({untrusted}: quarantined or id doubled): waiting for one to join"
                )
            elif elsewhere:
                waiting = f"{self._no_arena}: {elsewhere}: waiting for one to join"
            else:
                waiting = self.waiting
            self.say(f"{waiting} ({zenoh_config.waited(now - since)} so far{bound})")
        waited = now - since
        if self.wait_workers is not None and waited > self.wait_workers:
            quarantined = "; ".join(f"{w}: {r}" for w, r in sorted(self.table.quarantined.items()))
            elsewhere = self.table.arenas_elsewhere()
            raise EvaluationError(
                f"no worker joined within {self.wait_workers:g} s"
                + (f" (quarantined: {quarantined})" if quarantined else "")
                + (f" ({self._no_arena}: {elsewhere})" if elsewhere else "")
            )

    def _dispatch(self, pending, trusted, rule_sets, seeds, n) -> None:
        if not pending or not trusted:
            return
        for wid in trusted:
            worker = self.table.alive[wid]
            while pending and len(worker.inflight) < self.max_inflight:
                fair = max(1, math.ceil(n / (self.max_inflight * len(trusted))))
                size = min(self.batch_size or worker.info.capacity, worker.info.capacity, fair)
                batch = self._take(pending, wid, size)
                if not batch:
                    break
                self._send(wid, batch, rule_sets, seeds)

    def _take(self, pending: deque[_Task], wid: str, size: int) -> list[_Task]:
        """Up to ``size`` pending tasks ``wid`` may run, all asking for trajectories or none."""
        batch: list[_Task] = []
        for t in list(pending):
            if len(batch) == size:
                break
            if t.may_run_on(wid, self.table.kinds[wid]) and (
                not batch or t.trajectory == batch[0].trajectory
            ):
                batch.append(t)
                pending.remove(t)
        return batch

    def _send(self, wid: str, batch: list[_Task], rule_sets: np.ndarray, seeds: np.ndarray) -> None:
        worker = self.table.alive[wid]
        qid = next(self._ids)
        indices = [t.index for t in batch]
        kind = worker.info.kind
        timeout = self.timeout or self.timeouts.get(kind) or default_timeout(kind, len(batch), self.spec)
        payload = self._encoder.encode(
            rule_sets[indices],
            seeds[indices],
            trajectories=batch[0].trajectory or kind != "sim",
            timeout=timeout,  # the worker abandons what nobody waits for any more
            request_id=str(qid),
        )
        self._queries[qid] = _Query(qid, wid, batch, timeout)
        worker.inflight.add(qid)
        reply, done = self._on_reply(qid)
        self.session.get(
            eval_key(self.namespace, wid),
            zenoh.handlers.Callback(reply, done),
            payload=payload,
            timeout=timeout,
            target=zenoh.QueryTarget.ALL,  # the worker's own session too, whoever else answers on its key
            consolidation=zenoh.ConsolidationMode.NONE,
        )

    def close(self) -> None:
        self._alive.undeclare()
        self.on_close()
