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

Stragglers (``coordinator.evaluation.stragglers``): a simulated query still
unanswered after max(3 × the pool's median time for a query of its size, 0.2 s)
is overdue. Once nothing is left that a worker with room may run, its
candidates are sent again to such a worker that is not slow (a check that only
slow workers may run is evaluated in this process); its worker keeps them too, and the first reply that
finishes a candidate wins (speculative re-execution: trials are deterministic,
so the results do not change). Its worker is slow: for 30 s (doubling each time
again) it gets only candidates that no other worker may run, unless that
query's reply comes within twice its limit after all (a hiccup); past that it
is said once to be slow.
An overdue query whose candidates all finished elsewhere leaves the dispatch:
its late reply is ignored and is no fault; only zenoh's ``Timeout`` still
judges its worker (in a later generation too). Robot trials are never re-sent.

A timeout is judged, not a reflex: the timed-out worker is asked its status
(docs/protocol.md §6). Busy with other clients' work (another run's, a
stranger's), it was loaded: it rests and is slow. Idle, stuck on this run's
query, or silent, it is quarantined. Each query names the run (``?run=ID``), so
workers serve live runs before strangers (worker/serve.py).

Every result is checked for plausibility, and each result of a worker that is
not this coordinator's own (``trust_workers``) is re-evaluated on another worker
or in this process, or a sample of them with ``verify_share`` below 1
(``coordinator.evaluation.verify``): a worker
whose result differs is quarantined and its results of the generation are
redone elsewhere. A candidate that failed on every trusted worker is evaluated
in this process; only if that fails too does the run fail. Robots are not
simulators: a robot run's trial is never evaluated here. A robot's glitch (stale
or bad data, an operator's stop, a failed reset: a retryable reply) or its silence
past the query's timeout rests the robot and sends the trial again, to it or
another robot; it is no fault. Trajectories are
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
import random
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import partial

import msgpack
import numpy as np
import zenoh

from coordinator.evaluation.evaluate import IN_PROCESS, InProcessEvaluator, Interrupted, TrialSpec
from coordinator.evaluation.stragglers import Pace
from coordinator.evaluation.verify import (
    PROBATION,
    VERIFY_SHARE,
    Verifier,
    kept_indices,
    plausibility_error,
)
from coordinator.evaluation.workers import MAX_FAULTS, NO_REPLY, WorkerTable, timed_out
from shared import zenoh_config
from shared.protocol import (
    ProtocolError,
    RequestEncoder,
    alive_pattern,
    decode_error,
    decode_reply,
    eval_key,
    info_key,
)
from shared.sim import TrialResult

STATUS_WAIT = 5.0
"""s a timed-out worker has to answer a status query before it is judged at fault without one."""


class EvaluationError(RuntimeError):
    """The generation cannot be evaluated (a candidate is invalid, or no workers)."""


def default_timeout(kind: str, n_candidates: int, spec: TrialSpec) -> float:
    """Seconds to wait for one query: a simulated trial takes milliseconds, a real one its full time."""
    trial_time = spec.max_steps * spec.robot.dt
    if kind == "sim":
        return 30.0 + 0.01 * n_candidates * spec.max_steps / 2000
    return n_candidates * (2.0 * trial_time + 300.0)


def _tidy(pending: deque[_Task]) -> None:
    """Drop from ``pending`` the tasks finished meanwhile (another copy won) and second entries."""
    seen: set[int] = set()
    keep = []
    for t in pending:
        if t.result is None and id(t) not in seen:
            seen.add(id(t))
            keep.append(t)
    if len(keep) != len(pending):
        pending.clear()
        pending.extend(keep)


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
    """When it was sent (``time.monotonic``, s)."""
    resent: bool = False
    """Whether it was overdue and its tasks were sent again (``coordinator.evaluation.stragglers``)."""


class ZenohEvaluator:
    """Evaluates candidates on the workers reachable through ``session``.

    kinds: the worker kinds it sends work to (None: every kind). Seconds per query: ``timeout``
    for every kind, else ``timeouts[kind]``, else :func:`default_timeout`. verify_share: the
    share of results re-evaluated on another worker (besides the kept ones and those of workers on
    probation; default all); trust_workers: the workers are this coordinator's own (its local
    workers), trusted as this process is; on_quarantine(worker, reason) records a quarantine;
    quarantined: the workers a resumed run had already quarantined; say: notices, warn: what the
    user must see even when notices are off (quarantines, impostors). After :meth:`evaluate`,
    ``served_by[i]`` is who produced candidate i's result: a worker id, or ``in-process``.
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
        trust_workers: bool = False,
        run_id: str | None = None,
    ) -> None:
        self.session = session
        self.spec = spec
        self.run_id = run_id
        self._selector = f"?run={run_id}" if run_id else ""  # workers serve live runs first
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
        self._simulated = kinds is None or "sim" in kinds
        """Whether the run's trials may be simulated (in this process, if no worker can)."""
        self.verifier = Verifier(spec, self.table, verify_share, probation, trust=trust_workers)
        self._order = random.Random()  # OS-seeded: which worker gets (and so re-checks) what
        self.pace = Pace()
        self._here = InProcessEvaluator(spec)
        self._encoder = RequestEncoder(
            spec.maze, start, spec.robot, spec.fuzzy, spec.max_steps, spec.blame_window, spec.credit
        )
        self.served_by: list[str] = []
        self.trials = 0
        self._events: queue.Queue = queue.Queue()
        self._queries: dict[int, _Query] = {}
        self._ids = itertools.count()
        self._charged: set[int] = set()
        self._overtaken: dict[int, _Query] = {}
        self._judging: dict[int, _Query] = {}
        """Timed-out queries whose worker's status is awaited (``_judge_timeout``)."""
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
            self.say(f"worker {gone.name} left with {n} candidates in flight: re-sending them")
            for qid in sorted(gone.inflight):
                requeue(self._queries.pop(qid), None)

    def _recall_untrusted(self, requeue: Callable[[_Query, str | None], None]) -> None:
        """Take back the queries of workers no longer believed (quarantined)."""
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
            elif event[0] == "status":
                self._status_event(event[1], event[2])

    # -- evaluation -----------------------------------------------------------------------------

    def evaluate(self, rule_sets: np.ndarray, seeds: np.ndarray) -> list[TrialResult]:
        """Every candidate's result, from the workers (or this process), its sample verified.

        Re-evaluations go to another worker (this process if there is none); the results of a
        worker found wrong are all redone, and the sample is drawn again, until none is wrong.
        The checks known before any result (the random share; a lone candidate, Mich1's, which
        is the generation's best) are sent as soon as their candidate is, and run beside them.
        """
        self.trials = 0
        lone = len(rule_sets) == 1 and self.verifier.trust  # kept, so its trajectory is wanted
        tasks = [_Task(i, trajectory=lone) for i in range(len(rule_sets))]
        early = self._run(tasks, rule_sets, seeds, self.verifier.begin(len(tasks)), speculate=True)
        results: list[TrialResult] = [t.result for t in tasks]  # type: ignore[misc]
        by: list[str] = [t.by for t in tasks]  # type: ignore[misc]
        checked: set[int] = set()
        while todo := self.verifier.to_check(results, by, checked):
            ready = {}  # checks by another worker than the original's, those with trajectories first
            for t in sorted(early, key=lambda t: len(t.result.trajectory)):
                if t.by != by[t.index] or self.verifier.trust:
                    ready[t.index] = t
            early = []
            checks = [ready.get(i) or self._check(i, by[i], keep) for i, keep in todo]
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
        self.trials += 1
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
            """Send ``q``'s unfinished tasks again; ``error``: a failed try (None: not their fault).
            An overdue query's task already sent again waits for that query."""
            for t in reversed(q.tasks):
                if t.result is None:
                    if error is not None:
                        t.failures.append((q.worker, error, q.qid))
                    if not self._in_flight_elsewhere(t, q):
                        pending.appendleft(t)

        try:
            while left:
                if self.stop():
                    raise Interrupted()
                _tidy(pending)
                trusted = self.table.trusted()
                left -= self._settle(pending, self._not_slow(trusted), rule_sets, seeds)
                self._dispatch(pending, trusted, rule_sets, seeds, len(tasks))
                new = [c for t in unchecked if (c := self._twin(t, len(tasks) == 1))]
                if not new and speculate and not pending and self._idle(trusted):
                    new = [guess] if (guess := self._kept_so_far(tasks, twins)) else []
                if new:
                    unchecked = [t for t in unchecked if t.index not in {c.index for c in new}]
                    twins += new
                    pending.extend(new)
                    left += len(new)
                    continue  # send them (or run them here) now, not after the next event
                # what is still pending waits for busy workers: overdue queries go to idle ones
                waiting = len(pending)
                wait = self._resend_overdue(pending, trusted)
                if len(pending) > waiting:
                    continue  # send them (or run them here) now
                if left and not self.table.usable():
                    waiting_since = waiting_since or time.monotonic()
                    self._no_workers(waiting_since)
                else:
                    waiting_since = None
                try:
                    kind, qid, data = self._events.get(timeout=wait)
                except queue.Empty:
                    continue
                if kind == "alive":
                    self._worker_event(qid, data, requeue)
                elif kind == "status":
                    self._status_event(qid, data)
                elif qid in self._overtaken:
                    self._overtaken_event(kind, qid, data)
                else:
                    q = self._queries.get(qid)
                    first = kind == "ok" and q is not None and not q.answered
                    left -= self._reply_event(kind, qid, data, requeue, rule_sets, seeds)
                    if first and q.answered:
                        self._timed(q)
                    self._retire_overtaken()
                self._recall_untrusted(requeue)
        finally:
            for qid in list(self._queries):
                q = self._queries.pop(qid)
                self._release(q)
                if q.resent and not q.answered:
                    self._overtaken[qid] = q  # still bound by its deadline, in the next generations too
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
            if done[k].index not in checked and not len(done[k].result.trajectory):
                return self._check(done[k].index, done[k].by, trajectory=True)
        return None

    def _check(self, index: int, by: str, trajectory: bool) -> _Task:
        """A re-evaluation of candidate ``index`` (whose result ``by`` gave): on another simulated
        worker, so that it can match exactly; of a trusted worker's, anywhere (for its trajectory)."""
        return _Task(
            index, avoid=frozenset() if self.verifier.trust else frozenset({by}), trajectory=trajectory
        )

    def _in_flight_elsewhere(self, t: _Task, q: _Query) -> bool:
        """Whether ``t`` of overdue query ``q`` was sent again in a query neither answered nor overdue."""
        if not self._queries.get(q.qid, q).resent:
            return False  # only an overdue query's tasks are in two queries
        return any(
            o.qid != q.qid and not (o.answered or o.resent) and t in o.tasks for o in self._queries.values()
        )

    def _timed(self, q: _Query) -> None:
        """Record how long answered query ``q`` took, if it gave results of a simulated worker; an
        overdue one answered within twice its limit was a hiccup: its worker is not slow."""
        took = time.monotonic() - q.sent
        if self.table.kinds.get(q.worker) == "sim" and any(t.query == q.qid for t in q.tasks):
            self.pace.record(len(q.tasks), took)
        limit = self.pace.limit(len(q.tasks))
        if q.resent and limit is not None and took <= 2 * limit:
            self.pace.forgive(q.worker)

    def _retire_overtaken(self) -> None:
        """Overdue queries whose tasks all finished elsewhere leave the dispatch (freeing their
        worker's slot): their replies, whenever they come, only await the query's deadline."""
        for q in [q for q in self._queries.values() if q.resent and not q.answered]:
            if all(t.result is not None for t in q.tasks):
                self._release(self._queries.pop(q.qid))
                self._overtaken[q.qid] = q
        now = time.monotonic()  # bounded: zenoh ends every query by its timeout (pump() may eat the end)
        for qid in [qid for qid, q in self._overtaken.items() if now > q.sent + q.timeout + 60.0]:
            del self._overtaken[qid]

    def _overtaken_event(self, kind: str, qid: int, data) -> None:
        """A reply to an overdue query whose candidates were finished elsewhere: ignored (the worker
        was slow, not wrong), except zenoh's ``Timeout``, which quarantines its worker as ever."""
        q = self._overtaken[qid]
        if kind == "ok" and not q.answered:
            q.answered = True
            self._timed(q)
        elif kind == "done":
            del self._overtaken[qid]
        elif kind == "err" and data[0] == b"Timeout":
            del self._overtaken[qid]
            self._judge_timeout(q)

    def _resend_overdue(self, pending: deque[_Task], trusted: list[str]) -> float:
        """Put back in ``pending`` (just dispatched: what is left waits for busy workers) the
        unfinished tasks of each overdue simulated query that has somewhere better to go: a worker
        with room that is neither slow nor the one holding them (which keeps them too: the first
        reply wins), or, for a check that only slow workers may run, this process; its worker is
        found slow. Returns the s to wait for events before looking again (at most 0.1; sooner if a
        query is overdue sooner)."""
        wait = 0.1
        now = time.monotonic()
        kinds = self.table.kinds
        for q in list(self._queries.values()):
            if q.answered or q.resent or kinds.get(q.worker) != "sim":
                continue  # robot trials are not repeatable
            limit = self.pace.limit(len(q.tasks))
            if limit is None:
                return wait  # no query answered yet: nothing is overdue
            age = now - q.sent
            if age < limit:
                wait = min(wait, limit - age)
                continue
            others = [w for w in trusted if w != q.worker and not self.pace.slow(w, now)]
            room = [w for w in others if len(self.table.alive[w].inflight) < self.max_inflight]
            again = [t for t in q.tasks if t.result is None]
            if not any(
                any(t.may_run_on(w, kinds[w]) for w in room)
                or ((t.avoid or t.failures) and not any(t.may_run_on(w, kinds[w]) for w in others))
                for t in again
            ):
                continue  # the workers that may run them are busy: they stay where they are
            q.resent = True
            pending.extend(again)
            self.pace.mark_slow(q.worker, now)
        self._say_slow(now)
        return wait

    def _say_slow(self, now: float) -> None:
        """Say once that a worker is slow, when an overdue query of it is unanswered past twice its
        limit (sooner, it may be a hiccup, forgiven)."""
        for q in itertools.chain(self._queries.values(), self._overtaken.values()):
            if not q.resent or q.answered or not self.pace.slow(q.worker, now):
                continue
            took, limit = now - q.sent, self.pace.limit(len(q.tasks)) or 0.0
            if took > 2 * limit and self.pace.name(q.worker):
                typical = self.pace.typical(len(q.tasks)) or 0.0
                self.say(
                    f"worker {q.worker} is slow (no reply in {took:.1f} s to a query the pool answers in "
                    f"{typical:.2g} s): its candidates go to other workers"
                )

    def _not_slow(self, trusted: list[str]) -> list[str]:
        """The workers of ``trusted`` not found slow lately (all of them if every one was)."""
        now = time.monotonic()
        return [w for w in trusted if not self.pace.slow(w, now)] or trusted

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

    def _reply_event(self, kind, qid, data, requeue, rule_sets, seeds) -> int:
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
        """``q`` got no reply by its timeout: its candidates go elsewhere and its worker is judged
        (:meth:`_judge_timeout`); a robot's is rested (a robot is not a simulator: its silence is a
        glitch of the robot, and its trials wait for it)."""
        if self.table.kinds.get(q.worker) == "robot":
            self.warn(f"robot worker {q.worker}: {timed_out(q.timeout)}: trying again after a rest")
            self.table.rest(q.worker)
            requeue(q, None)
            return
        self._charged.add(q.qid)
        requeue(q, timed_out(q.timeout))
        self._judge_timeout(q)

    def _judge_timeout(self, q: _Query) -> None:
        """Ask the worker of timed-out query ``q`` what it is doing before holding the silence against
        it; it gets no work until the answer (``_status_event``) or :data:`STATUS_WAIT` s."""
        self.table.rest(q.worker, STATUS_WAIT)
        self._judging[q.qid] = q

        worker = self.table.alive.get(q.worker)
        session = worker.info.session if worker is not None else None

        def status(r: zenoh.Reply) -> None:
            replier = str(r.replier_id.zid) if r.replier_id is not None else None
            if r.ok is not None and replier == session:  # the worker's own, not another session's
                self._events.put(("status", q.qid, r.ok.payload.to_bytes()))

        def done() -> None:
            self._events.put(("status", q.qid, None))

        name = worker.info.worker_id if worker is not None else q.worker
        self.session.get(
            info_key(self.namespace, name), zenoh.handlers.Callback(status, done), timeout=STATUS_WAIT
        )

    def _status_event(self, qid: int, payload: bytes | None) -> None:
        """The judgement of timed-out query ``qid``'s worker, from its status (None: it gave none).

        Busy with other clients' work (another run's, or a stranger's: its status says so), it was
        loaded, not at fault: rested and found slow. Idle, or still on this run's query past its
        timeout, or with no status at all, it is at fault: quarantined.
        """
        q = self._judging.pop(qid, None)
        if q is None:
            return  # judged already (a status, then the query's end)
        reason = timed_out(q.timeout)
        mine = self.run_id or ""  # with no run id, this evaluator's queries are strangers' too
        try:
            doc = msgpack.unpackb(payload) if payload is not None else None
            serving = doc["serving"]
            others = len([r for r in doc["waiting_runs"] if r != mine])
            others += doc["waiting_strangers"] if mine else 0
        except (ValueError, TypeError, KeyError, msgpack.UnpackException):
            doc = None
        if doc is None:
            self.table.quarantine(q.worker, f"{reason}, nor any status within {STATUS_WAIT:g} s")
        elif (serving is not None and serving != mine) or others:
            whose = "a stranger's" if serving == "" else f"run {serving}'s" if serving else "no"
            self.warn(
                f"worker {q.worker}: {reason}: it is loaded by other clients (running {whose} request, "
                f"{others} of others' waiting): resting it, not quarantined"
            )
            self.table.rest(q.worker)
            self.pace.mark_slow(q.worker, time.monotonic())
        else:
            doing = "still running this run's query" if serving is not None else "idle"
            self.table.quarantine(q.worker, f"{reason}, and its status says it is {doing}")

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
        self.trials += by != IN_PROCESS  # this process's are counted as they run (_in_process)
        for wid, error, failed in t.failures:
            if wid != by and failed not in self._charged:
                self._charged.add(failed)
                self.table.fault(wid, "error", f"erred on a candidate {by} evaluated: {error}")

    def _settle(
        self, pending: deque[_Task], trusted: list[str], rule_sets: np.ndarray, seeds: np.ndarray
    ) -> int:
        """Evaluate here the tasks no trusted worker may take: checks with no other worker, and
        candidates that failed on every trusted worker (if they fail here too, the run fails).
        A robot run's trials are never simulated in their place: one that failed on every robot
        not quarantined fails the run; while a robot rests it waits."""
        kinds = self.table.kinds
        orphans = [
            t
            for t in pending
            if (t.here or t.avoid or t.failures) and not any(t.may_run_on(w, kinds[w]) for w in trusted)
        ]
        if not self._simulated:
            believed = [w for w in self.table.alive if self.table.believed(w)]
            for t in orphans:
                if believed and not any(t.may_run_on(w, kinds[w]) for w in believed):
                    tries = "; ".join(f"{w}: {e}" for w, e, _ in t.failures)
                    raise EvaluationError(f"candidate {t.index} failed on every robot worker ({tries})")
            return 0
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
                waiting = f"no worker to trust ({untrusted}: quarantined): waiting for one to join"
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
        """Send pending tasks in batches to the trusted workers with room, those not slow first (the
        batch size shares the generation among them); a slow worker gets only what they may not run."""
        if not pending or not trusted:
            return
        fast = self._not_slow(trusted)
        self._order.shuffle(fast)  # never by sort order: a liar cannot place itself to check itself
        fair = max(1, math.ceil(n / (self.max_inflight * len(fast))))
        for wid in fast + [w for w in trusted if w not in fast]:
            worker = self.table.alive[wid]
            rather = () if wid in fast else fast
            while pending and len(worker.inflight) < self.max_inflight:
                size = min(self.batch_size or worker.info.capacity, worker.info.capacity, fair)
                batch = self._take(pending, wid, size, rather)
                if not batch:
                    break
                self._send(wid, batch, rule_sets, seeds)

    def _take(self, pending: deque[_Task], wid: str, size: int, rather: Sequence[str] = ()) -> list[_Task]:
        """Up to ``size`` pending tasks ``wid`` may run, all asking for trajectories or none; none that
        ``wid`` already runs (an overdue query's), nor any that a worker in ``rather`` may run."""
        kinds = self.table.kinds
        held = {
            id(t) for qid in self.table.alive[wid].inflight if (q := self._queries.get(qid)) for t in q.tasks
        }
        batch: list[_Task] = []
        for t in list(pending):
            if len(batch) == size:
                break
            if (
                id(t) not in held
                and t.may_run_on(wid, kinds[wid])
                and (not batch or t.trajectory == batch[0].trajectory)
                and not any(t.may_run_on(w, kinds[w]) for w in rather)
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
            eval_key(self.namespace, worker.info.worker_id) + self._selector,
            zenoh.handlers.Callback(reply, done),
            payload=payload,
            timeout=timeout,
            target=zenoh.QueryTarget.ALL,  # the worker's own session too, whoever else answers on its key
            consolidation=zenoh.ConsolidationMode.NONE,
            congestion_control=zenoh.CongestionControl.BLOCK,  # a query is never dropped on a busy link
        )

    def close(self) -> None:
        self._alive.undeclare()
        self.on_close()
