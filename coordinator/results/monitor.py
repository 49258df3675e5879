"""``animat monitor``: follow live runs over zenoh, with the workers serving them.

It asks each run for its history first (so joining late loses nothing), then
follows the runs' generation and status keys; records the subscription missed
come from the history, or at the run's end from its end status. A run whose
coordinator vanishes (its liveliness token goes) without an end status is
reported gone. On a terminal it shows a live
table; otherwise it prints one line per generation, and one whenever a robot
worker's state (idle, resetting, running) or trial progress changes (polled
every 2 s). With ``--run`` it exits when that run ends.
"""

from __future__ import annotations

import json
import queue
import sys
import time

import zenoh
from rich.console import Console, Group
from rich.live import Live
from rich.table import Table

from coordinator.evaluation.launch import list_workers
from coordinator.evaluation.routing import worker_activity
from shared.protocol import run_key


def _line(record: dict) -> str:
    return (
        f"{record['run']}  gen {record['generation']:>4}  best {record['best']:7.3f}  "
        f"mean {record['mean']:7.3f}  evaluations {record['evaluations']:>6}  "
        f"collided {record['collided']:>3}" + ("  adequate" if record.get("adequate") else "")
    )


def _table(records: list[dict], workers: list[dict], status: dict) -> Group:
    runs = Table(title="generations", title_justify="left")
    for col in ("run", "gen", "best", "mean", "worst", "evals", "collided", "adequate", "wall s"):
        runs.add_column(col, justify="right")
    for r in records[-15:]:
        runs.add_row(
            r["run"],
            str(r["generation"]),
            f"{r['best']:.3f}",
            f"{r['mean']:.3f}",
            f"{r['worst']:.3f}",
            str(r["evaluations"]),
            str(r["collided"]),
            "yes" if r.get("adequate") else "",
            f"{r['wall_time']:.2f}",
        )
    pool = Table(title="workers", title_justify="left")
    for col in ("worker", "kind", "capacity", "host", "served", "busy", "now"):
        pool.add_column(col)
    for w in workers:
        pool.add_row(
            w["worker_id"],
            w["kind"],
            str(w["capacity"]),
            w["host"],
            str(w.get("evaluations", "?")),
            str(w.get("busy", "?")),
            worker_activity(w),
        )
    seen = sorted({r["run"] for r in records} | set(status))  # a run known by its records alone runs
    states = ", ".join(f"{k}: {status.get(k, {}).get('state', 'running')}" for k in seen) or "no run seen yet"
    return Group(runs, pool, states)


def _robot_lines(workers: list[dict], said: dict[str, str]) -> None:
    """Off a terminal: a line for each robot worker whose state or trial progress changed."""
    for w in workers:
        if w["kind"] == "robot" and said.get(w["worker_id"]) != (now := worker_activity(w)):
            said[w["worker_id"]] = now
            print(f"worker {w['worker_id']}  {now}", flush=True)


GRACE = 3.0  # s an end status may trail its coordinator's leaving


def _running(status: dict[str, dict], name: str) -> bool:
    return status.get(name, {}).get("state", "running") == "running"


def _decode(payload: bytes) -> dict | None:
    """A JSON record with a run name, or None for anything else published on the key."""
    try:
        doc = json.loads(payload)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None
    return doc if isinstance(doc, dict) and isinstance(doc.get("run"), str) else None


def monitor(session: zenoh.Session, namespace: str, run: str | None, give_up: float = 60.0) -> int:
    """Follow runs; with ``run``, exit 0 when it ends, or 1 if its coordinator leaves without an end
    status or nothing is heard of it for ``give_up`` s."""
    run_id = run or "*"
    events: queue.Queue = queue.Queue()

    def on_sample(kind: str, sample: zenoh.Sample) -> None:
        doc = _decode(sample.payload.to_bytes())
        if doc is not None and (kind == "status" or "generation" in doc):
            events.put((kind, doc))

    def on_token(sample: zenoh.Sample) -> None:
        """A run's coordinator came (a resume) or went, however it ended."""
        kind = "gone" if sample.kind == zenoh.SampleKind.DELETE else "alive"
        events.put((kind, {"run": str(sample.key_expr).split("/")[-2], "at": time.monotonic()}))

    subs = [
        session.declare_subscriber(run_key(namespace, run_id, kind), lambda s, k=kind: on_sample(k, s))
        for kind in ("generation", "status")
    ]
    subs.append(session.liveliness().declare_subscriber(run_key(namespace, run_id, "alive"), on_token))
    gone: dict[str, float] = {}  # runs whose coordinator left: when (an end status may still be in flight)
    records: dict[str, dict[int, dict]] = {}
    first: dict[str, int] = {}  # per run, the first generation its coordinator holds (later if resumed)
    shown: dict[str, int] = {}  # per run, the next generation to print
    status: dict[str, dict] = {}

    def merge(doc: dict) -> None:
        """Take the records of a history reply or an end status."""
        given = doc.get("records")
        given = given if isinstance(given, list) else []
        held = [r for r in given if isinstance(r, dict) and isinstance(r.get("generation"), int)]
        for record in held:
            records.setdefault(doc["run"], {})[record["generation"]] = {**record, "run": doc["run"]}
        if held:
            first[doc["run"]] = min(r["generation"] for r in held)

    def fetch_history(run_pattern: str) -> None:
        for reply in session.get(run_key(namespace, run_pattern, "history"), timeout=5):
            doc = _decode(reply.ok.payload.to_bytes()) if reply.ok is not None else None
            if doc is not None:
                merge(doc)

    def flush(run_name: str, final: bool = False) -> None:
        """Print the run's records in order; a gap (records the subscription missed) asks the history.

        At the run's end (``final``) what is left is printed, and any generation still
        missing is named on stderr.
        """
        got = records.setdefault(run_name, {})
        nxt = max(shown.get(run_name, 0), first.get(run_name, 0))
        if not final and nxt not in got and any(g > nxt for g in got):
            fetch_history(run_name)
            nxt = max(nxt, first.get(run_name, 0))
        while True:
            while nxt in got:
                if not live:
                    print(_line(got[nxt]), flush=True)
                nxt += 1
            later = [g for g in got if g > nxt]
            if not (final and later):
                break
            print(f"animat: monitor: {run_name}: generations {nxt}..{min(later) - 1} missed", file=sys.stderr)
            nxt = min(later)
        shown[run_name] = nxt

    live = sys.stdout.isatty()
    console = Console()
    fetch_history(run_id)
    for name in list(records):
        flush(name)
    workers: list[dict] = []
    robots_said: dict[str, str] = {}
    last_poll = 0.0
    last_heard = time.monotonic()
    code = 0
    with Live(console=console, auto_refresh=False) if live else _Null() as view:
        while True:
            try:
                kind, doc = events.get(timeout=0.5)
                last_heard = time.monotonic()
            except queue.Empty:
                kind, doc = None, None
                if run is not None and time.monotonic() - last_heard > give_up:
                    print(f"animat: monitor: nothing heard of run {run!r} for {give_up:g} s", file=sys.stderr)
                    code = 1
                    break
            if kind == "generation":
                records.setdefault(doc["run"], {})[doc["generation"]] = doc
                flush(doc["run"])
            elif kind == "status":
                status[doc["run"]] = doc
                merge(doc)
                flush(doc["run"], final=doc.get("state") != "running")
                if not live:
                    print(f"{doc['run']}  {doc['state']}", flush=True)
                if run is not None and doc["run"] == run and doc["state"] != "running":
                    break
            elif kind == "gone":
                gone[doc["run"]] = doc["at"]
            elif kind == "alive":
                gone.pop(doc["run"], None)
            # judged only with no event waiting: an end status usually trails its token's DELETE
            ended = [n for n, t in gone.items() if time.monotonic() - t > GRACE] if events.empty() else []
            for name in ended:
                del gone[name]
                if _running(status, name):
                    flush(name, final=True)
                    status[name] = {"run": name, "state": "gone"}
                    if not live:
                        print(f"{name}  gone (its coordinator left without an end status)", flush=True)
                    if name == run:
                        code = 1
            if code:
                break
            if time.monotonic() - last_poll > 2.0:
                workers, last_poll = list_workers(session, namespace, timeout=1.0), time.monotonic()
                if not live:
                    _robot_lines(workers, robots_said)
            if live:
                rows = sorted(
                    (r for run_records in records.values() for r in run_records.values()),
                    key=lambda r: (r["run"], r["generation"]),
                )
                view.update(_table(rows, workers, status), refresh=True)
    for sub in subs:
        sub.undeclare()
    return code


class _Null:
    def __enter__(self) -> _Null:
        return self

    def __exit__(self, *exc: object) -> None:
        pass
