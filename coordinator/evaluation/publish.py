"""A run's progress on zenoh, for monitors: generation records, status, history, liveliness.

docs/protocol.md §8 has the keys and payloads.
"""

from __future__ import annotations

import json

import zenoh

from shared.protocol import run_key


class RunPublisher:
    """Publishes a run's generation records and status for monitors, and answers history queries.

    Keys: ``NS/run/ID/generation`` (each record, JSON), ``NS/run/ID/status`` (JSON
    {"run", "state": running | finished | stopped | failed, ...}; the end states carry
    every record too, for a monitor that missed some and can no longer ask), the
    queryable ``NS/run/ID/history`` (every record so far, and the workers the run quarantined:
    ``quarantined`` {worker: reason}, for ``animat workers``), and the
    liveliness token ``NS/run/ID/alive`` (gone when the coordinator is, however it ends).
    Puts block rather than drop under congestion: they are few and monitors rely on them.
    """

    def __init__(self, session: zenoh.Session, namespace: str, run_id: str, about: dict) -> None:
        self.session = session
        self.run_id = run_id
        self.records: list[dict] = []
        self.quarantined: dict[str, str] = {}
        self.about = {"run": run_id, **about}
        self._keys = {k: run_key(namespace, run_id, k) for k in ("generation", "status", "history", "alive")}
        self._history = session.declare_queryable(self._keys["history"], self._reply_history)
        self._token = session.liveliness().declare_token(self._keys["alive"])
        self.status("running")

    def _reply_history(self, query: zenoh.Query) -> None:
        with query:
            query.reply(
                query.key_expr,
                json.dumps(
                    {**self.about, "records": self.records, "quarantined": self.quarantined}, allow_nan=False
                ).encode(),
            )

    def _put(self, what: str, doc: dict) -> None:
        self.session.put(
            self._keys[what],
            json.dumps(doc, allow_nan=False).encode(),
            congestion_control=zenoh.CongestionControl.BLOCK,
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
