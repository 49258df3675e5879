"""Stragglers: how long the pool takes for a query, when a query is overdue, which worker is slow.

A slow but honest worker (correct replies, seconds late) would hold up every
generation for its whole delay. The dispatcher (``coordinator.evaluation.dispatch``)
times every simulated query that gave results, from its sending to its ok reply,
in seconds per candidate (the last :data:`SAMPLES` queries). A query of n
candidates still unanswered after

    max(FACTOR × the pool's median seconds per candidate × n, FLOOR)

is *overdue*: once nothing is left that a faster worker with room may run, its
candidates are sent again to such a worker (speculative re-execution, as
MapReduce's backup tasks and Spark's speculation), and the first reply that
finishes a candidate wins. Simulated trials are deterministic, so a candidate's
result is the same whichever worker wins. The overdue query's worker is *slow*
for :data:`SLOW_FOR` seconds (doubling each time it is found slow again, at most
:data:`MAX_SLOW_FOR`): it gets only candidates no other worker may take,
so the next generations do not wait for it; unless the overdue query's reply
comes within twice its limit after all (a hiccup, not a slow worker). Nothing
before the first query's reply is overdue; robot trials are never re-sent (they
cannot be repeated).
"""

from __future__ import annotations

import statistics
import time
from collections import deque

FACTOR = 3.0
"""A query out this many times the pool's median time for its size is overdue."""
FLOOR = 0.2
"""s: no query is overdue sooner (a few milliseconds of jitter are no straggler)."""
SLOW_FOR = 30.0
"""s a worker whose query was overdue gets only what no other worker may take (doubling each time
it is found slow again, at most :data:`MAX_SLOW_FOR`)."""
MAX_SLOW_FOR = 600.0
"""Most s a worker found slow again and again gets only what no other worker may take."""
SAMPLES = 200
"""Most recent query times the pool's median is taken over."""


class Pace:
    """The pool's query times, and the workers found slow (times in s, from ``time.monotonic``)."""

    def __init__(
        self, factor: float = FACTOR, floor: float = FLOOR, slow_for: float = SLOW_FOR, samples: int = SAMPLES
    ) -> None:
        self.factor = factor
        self.floor = floor
        self.slow_for = slow_for
        self._per_candidate: deque[float] = deque(maxlen=samples)
        self._median: float | None = None
        self._slow_until: dict[str, float] = {}
        self._times_slow: dict[str, int] = {}
        self._named: set[str] = set()

    def record(self, n_candidates: int, seconds: float) -> None:
        """A query of ``n_candidates`` answered ``seconds`` after it was sent."""
        self._per_candidate.append(seconds / max(1, n_candidates))
        self._median = None

    def typical(self, n_candidates: int) -> float | None:
        """s the pool's median query of ``n_candidates`` takes (None before any reply)."""
        if not self._per_candidate:
            return None
        if self._median is None:
            self._median = statistics.median(self._per_candidate)
        return self._median * n_candidates

    def limit(self, n_candidates: int) -> float | None:
        """s after which a query of ``n_candidates`` is overdue (None before any reply)."""
        typical = self.typical(n_candidates)
        return None if typical is None else max(self.factor * typical, self.floor)

    def slow(self, wid: str, now: float | None = None) -> bool:
        """Whether ``wid`` was found slow lately (and not forgiven)."""
        until = self._slow_until.get(wid)
        return until is not None and (time.monotonic() if now is None else now) < until

    def forgive(self, wid: str) -> None:
        """``wid``'s overdue query was answered soon after all: it is not slow."""
        self._slow_until.pop(wid, None)
        self._times_slow.pop(wid, None)

    def mark_slow(self, wid: str, now: float | None = None) -> None:
        """``wid`` had a query overdue: slow for ``slow_for`` s, doubling each time again."""
        now = time.monotonic() if now is None else now
        if self.slow(wid, now):
            return  # another of its queries: found slow already
        self._slow_until = {w: t for w, t in self._slow_until.items() if t > now}  # only the current ones
        n = self._times_slow.get(wid, 0)
        self._slow_until[wid] = now + min(MAX_SLOW_FOR, self.slow_for * 2**n)
        self._times_slow[wid] = n + 1

    def name(self, wid: str) -> bool:
        """True the first time in the run: say that ``wid`` is slow (once)."""
        first = wid not in self._named
        self._named.add(wid)
        return first
