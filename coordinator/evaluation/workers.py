"""The workers a run knows, whether each is trusted with work, and the faults held against it.

A worker is known by its id and is alive while a liveliness token announces it.
A worker that stands in an arena (a robot in its maze, docs/protocol.md §1) that
does not take the run's trials (:func:`shared.protocol.arena_accepts`) is not one
of the run's workers: like a worker of another kind it gets no work, but the
table keeps it in ``elsewhere`` so that a run waiting for workers can say where
its robots stand.

It gets work only while it is *trusted*: announced, not quarantined, and not
resting after a retryable ("busy", "shutting down") reply. A worker is its id
and the session of its token: a second session announcing a live id is taken as
another worker, ``ID@SESSION``, judged on its own (:meth:`WorkerTable.announce`).
A worker's key answers only for that worker: a reply counts only if it comes
from the session its token names (:meth:`WorkerTable.replied_by`); any other
session answering on its key (a wildcard queryable, say) is ignored, named once,
and never held against the worker.

Faults (docs/protocol.md §7): a reply that is malformed, has the wrong count or
implausible values; an error on candidates that another worker (or this
process) then evaluates; a query that ended without a reply. After
``max_faults`` faults, a query that timed out, or a result that verification
found wrong, the worker is quarantined: it gets no more work in the run, and
the quarantine is said and recorded (``on_quarantine``). Faults and quarantines
outlive a worker's leaving and rejoining, except "no reply" faults: a worker
that left explains its silence (a crash, a restarted router).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from shared.maze import Maze
from shared.protocol import PROTOCOL_VERSION, ProtocolError, WorkerInfo, arena_accepts

MAX_FAULTS = 3
"""Faults after which a worker gets no more work in the run."""

NO_REPLY = "no reply"
"""The fault kind forgiven when the worker leaves."""

_TIMED_OUT = "no reply within "


def timed_out(seconds: float) -> str:
    """The quarantine reason of a worker that gave no reply to a query within its ``seconds``."""
    return f"{_TIMED_OUT}{seconds:g} s"


@dataclass
class Worker:
    """A live worker: its name in the table, the token key announcing it and what the token says,
    its queries in flight."""

    name: str
    key: str
    info: WorkerInfo
    inflight: set[int] = field(default_factory=set)
    rest_until: float = 0.0
    rests: int = 0


class WorkerTable:
    """Live workers by id, and every worker's faults and quarantine for the run.

    kinds: the worker kinds the run uses (None: every kind); others' tokens are passed over.
    maze, start: the run's trials (maze None: every arena is accepted); a worker of the run's
    kinds whose arena does not accept them goes to ``elsewhere`` (key -> what it says), not
    ``alive``.
    """

    def __init__(
        self,
        namespace: str,
        say: Callable[[str], None],
        warn: Callable[[str], None],
        on_quarantine: Callable[[str, str], None] = lambda worker_id, reason: None,
        quarantined: dict[str, str] | None = None,
        max_faults: int = MAX_FAULTS,
        kinds: frozenset[str] | None = None,
        maze: Maze | None = None,
        start: str | None = None,
    ) -> None:
        self.namespace = namespace
        self.accepted_kinds = kinds
        self.maze = maze
        self.start = start
        self.elsewhere: dict[str, WorkerInfo] = {}
        self.say = say
        self.warn = warn
        self.on_quarantine = on_quarantine
        self.max_faults = max_faults
        self.alive: dict[str, Worker] = {}
        self.quarantined: dict[str, str] = {}
        for wid, reason in sorted((quarantined or {}).items()):
            if reason.startswith(_TIMED_OUT):  # a judgement of its load then, not of the worker
                say(f"worker {wid} was quarantined by an earlier session ({reason}): judging it afresh")
            else:
                self.quarantined[wid] = reason
        self.faults: dict[str, list[tuple[str, str]]] = {}
        self.confirmed: dict[str, int] = {}
        self.kinds: dict[str, str] = {}
        self._ignored: set[str] = set()
        self._impostors: set[str | None] = set()

    def on_token(self, key: str, alive: bool) -> Worker | None:
        """A liveliness sample (PUT: ``alive``); returns the worker if it just left with queries out.

        A key that is not a worker token of this protocol version is ignored, with one notice.
        """
        try:
            info = WorkerInfo.from_alive_key(self.namespace, key)
        except ProtocolError as exc:
            self._ignore(key, f"ignoring {exc}")
            return None
        if not alive:
            self.elsewhere.pop(key, None)
            return self.withdraw(key, info)
        if self.accepted_kinds is not None and info.kind not in self.accepted_kinds:
            return (
                None  # another kind's worker: this run never sends it work (coordinator.evaluation.routing)
            )
        if info.protocol != PROTOCOL_VERSION:
            self._ignore(
                key, f"ignoring worker {info.worker_id}: protocol {info.protocol}, not {PROTOCOL_VERSION}"
            )
        elif self.maze is not None and not arena_accepts(info.arena, self.maze, self.start):
            self.elsewhere[key] = info  # stands in another maze: never sent this run's trials
        else:
            self.announce(key, info)
        return None

    def arenas_elsewhere(self) -> str:
        """The workers standing in arenas that do not take the run's trials, in words ('' if none):
        ``robot workers in corridor.873a26dd (r1, r2), warehouse.45b14e24.closed (r3)``."""
        by_arena: dict[str, set[str]] = {}
        for info in self.elsewhere.values():
            by_arena.setdefault(info.arena, set()).add(info.worker_id)
        if not by_arena:
            return ""
        kinds = " or ".join(sorted({info.kind for info in self.elsewhere.values()}))
        where = ", ".join(f"{arena} ({', '.join(sorted(ids))})" for arena, ids in sorted(by_arena.items()))
        return f"{kinds} workers in {where}"

    def _ignore(self, key: str, notice: str) -> None:
        if key not in self._ignored:
            self._ignored.add(key)
            self.say(notice)

    def believed(self, wid: str) -> bool:
        """Whether ``wid`` is alive and not quarantined."""
        return wid in self.alive and wid not in self.quarantined

    def trusted(self) -> list[str]:
        """Ids of the workers that may get work now (believed, not resting), sorted."""
        now = time.monotonic()
        return sorted(wid for wid, w in self.alive.items() if self.believed(wid) and w.rest_until <= now)

    def usable(self) -> bool:
        """Whether some live worker is believed (trusted now, or after its rest)."""
        return any(self.believed(wid) for wid in self.alive)

    def announce(self, key: str, info: WorkerInfo) -> None:
        """A token appeared. A worker is its id *and* the session its token names: a second session
        announcing a live id is another worker, named ``ID@SESSION`` (its first 8 hex digits), with
        faults, checks and quarantine of its own. Queries to either reach both (one key); each
        query counts only its own session's reply, so an impostor can neither answer for the
        worker nor get it distrusted."""
        name = info.worker_id
        if name in self.alive and self.alive[name].key != key:
            name = f"{info.worker_id}@{info.session[:8]}"
            if name not in self.alive:
                self.warn(
                    f"worker id {info.worker_id} is announced by a second session ({key}): taking it as "
                    f"another worker, {name}; each answers only for itself"
                )
        if name not in self.alive:
            self.kinds[name] = info.kind
            self.alive[name] = Worker(name, key, info)

    def withdraw(self, key: str, info: WorkerInfo) -> Worker | None:
        """A token went; returns the worker it announced if that one is gone, so its queries go elsewhere."""
        worker = next((w for w in self.alive.values() if w.key == key), None)
        if worker is None:
            return None
        self.faults[worker.name] = [f for f in self.faults.get(worker.name, []) if f[0] != NO_REPLY]
        del self.alive[worker.name]
        return worker

    def replied_by(self, wid: str, session: str | None, quiet: bool = False) -> bool:
        """Whether a reply to a query to ``wid`` from ``session`` (zenoh's replier id; None: none)
        is the worker's: it comes from the session its token names. Each other session is named
        once (``quiet``: not, for zenoh's own errors, which a router or this session makes)."""
        worker = self.alive.get(wid)
        if worker is not None and session is not None and session == worker.info.session:
            return True
        if not quiet and session not in self._impostors:
            self._impostors.add(session)
            who = f"from session {session}, which did not announce it" if session else "naming no session"
            self.warn(f"ignoring a reply to worker {wid} {who}")
        return False

    def rest(self, wid: str, seconds: float | None = None) -> None:
        """No work for ``seconds``; by default (a retryable reply) 0.5 s, doubling with each in a row,
        at most 5 s."""
        worker = self.alive.get(wid)
        if worker is not None:
            if seconds is None:
                seconds = min(5.0, 0.5 * 2**worker.rests)
                worker.rests += 1
            worker.rest_until = time.monotonic() + seconds

    def answered(self, wid: str) -> None:
        worker = self.alive.get(wid)
        if worker is not None:
            worker.rests = 0

    def fault(self, wid: str, kind: str, message: str) -> bool:
        """Count a fault; returns True if it quarantined the worker."""
        faults = self.faults.setdefault(wid, [])
        faults.append((kind, message))
        if len(faults) >= self.max_faults and wid not in self.quarantined:
            self.quarantine(wid, f"{len(faults)} faults ({'; '.join(m for _, m in faults)})")
            return True
        return False

    def quarantine(self, wid: str, reason: str) -> None:
        """No more work for ``wid`` in this run; said on stderr and recorded."""
        if wid in self.quarantined:
            return
        self.quarantined[wid] = reason
        self.warn(f"worker {wid} quarantined for this run: {reason}")
        self.on_quarantine(wid, reason)

    def on_probation(self, wid: str, probation: int) -> bool:
        return self.confirmed.get(wid, 0) < probation

    def confirm(self, wid: str) -> None:
        """A result of ``wid`` was confirmed by another worker or this process."""
        self.confirmed[wid] = self.confirmed.get(wid, 0) + 1
