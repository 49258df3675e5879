"""The robot's arena: a robot worker announces the maze it stands in and gets only that maze's trials.

Unit tests of the arena id (shared.protocol.arena_of / arena_accepts / describe_arena), of the
liveliness key's optional 6th chunk, and of the worker table; then real zenoh sessions on loopback
(a router, fake robot workers declared in-test with a liveliness token and an eval queryable)
driving the coordinator's ZenohEvaluator.
"""

from __future__ import annotations

import contextlib
import dataclasses
import re
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from coordinator.evaluation.dispatch import EvaluationError, ZenohEvaluator
from coordinator.evaluation.evaluate import InProcessEvaluator, TrialSpec
from coordinator.evaluation.routing import worker_activity
from coordinator.evaluation.workers import WorkerTable
from shared import zenoh_config
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import (
    PROTOCOL_VERSION,
    ProtocolError,
    WorkerInfo,
    alive_key,
    arena_accepts,
    arena_of,
    check_name,
    decode_request,
    describe_arena,
    encode_reply,
    eval_key,
)
from shared.rules import random_rule_set
from shared.sim import Robot, run_trials

CORRIDOR = Maze.builtin("corridor")
WAREHOUSE = Maze.builtin("warehouse")  # starts: open (the default), closed


# -- arena ids --------------------------------------------------------------------------------


def test_arena_ids_of_the_builtin_mazes_are_those_docs_protocol_md_gives():
    ids = [arena_of(CORRIDOR), arena_of(WAREHOUSE), arena_of(WAREHOUSE, "closed")]
    assert ids == ["corridor.873a26dd", "warehouse.45b14e24", "warehouse.45b14e24.closed"]
    docs = (Path(__file__).parents[1] / "docs/protocol.md").read_text()
    for arena in ids:
        assert f"`{arena}`" in docs and check_name("arena", arena) == arena


def test_an_arena_id_is_the_sanitised_name_and_the_mazes_fingerprint():
    doc = {"name": "my maze/v2.1", "size": [4, 4], "starts": {"s-0": [1, 1, 0], "b": [2, 1, 0]}}
    maze = Maze.from_dict(doc)
    arena = arena_of(maze)
    assert re.fullmatch(r"my_maze_v2_1\.[0-9a-f]{8}", arena) and arena[-8:] == maze.fingerprint()[:8]
    assert arena_of(maze, "s-0") == f"{arena}.s-0"
    # ints and floats are one maze; another wall, goal or name is another arena
    assert arena_of(Maze.from_dict({**doc, "size": [4.0, 4.0]})) == arena
    assert arena_of(Maze.from_dict({**doc, "size": [4, 5]})) != arena
    assert arena_of(Maze.from_dict({**doc, "goal": [3, 3]})) != arena
    assert arena_of(Maze.from_dict({**doc, "name": "my maze/v2.2"})) != arena
    assert arena_of(Maze.from_dict({**doc, "name": "!!"})).startswith("__.")


@pytest.mark.parametrize(
    "start, message",
    [
        (
            "a b",
            "start 'a b' of maze m cannot fix an arena: its name may hold only letters, digits and . _ -",
        ),
        ("a/b", "start 'a/b' of maze m cannot fix an arena"),
        ("nope", "m: unknown start 'nope' (choose from a b, a/b, ok)"),
    ],
)
def test_a_start_that_cannot_be_a_key_chunk_is_a_one_line_error(start, message):
    maze = Maze.from_dict(
        {"name": "m", "size": [4, 4], "starts": {"a b": [1, 1, 0], "a/b": [2, 1, 0], "ok": [3, 1, 0]}}
    )
    with pytest.raises(ValueError) as err:
        arena_of(maze, start)
    assert message in str(err.value) and "\n" not in str(err.value)
    assert arena_of(maze, "ok").endswith(".ok")
    # such a start still runs in an arena of the maze without a fixed start, and nowhere else
    assert arena_accepts(arena_of(maze), maze, start) and not arena_accepts(arena_of(maze, "ok"), maze, start)


def test_arena_accepts_its_maze_and_start_only():
    anywhere, warehouse, closed, open_ = (
        "",
        arena_of(WAREHOUSE),
        *(arena_of(WAREHOUSE, s) for s in ("closed", "open")),
    )
    for start in (None, "open", "closed"):
        assert arena_accepts(anywhere, WAREHOUSE, start)
        assert arena_accepts(warehouse, WAREHOUSE, start)
        assert not arena_accepts(arena_of(CORRIDOR), WAREHOUSE, start)
    assert arena_accepts(closed, WAREHOUSE, "closed")
    assert not arena_accepts(closed, WAREHOUSE, "open") and not arena_accepts(closed, WAREHOUSE, None)
    assert arena_accepts(open_, WAREHOUSE, None)  # None: the maze's default start, open
    assert not arena_accepts(open_, CORRIDOR, None)
    # a maze of the same name and other walls is another arena
    moved = Maze.from_dict({**WAREHOUSE.to_dict(), "size": [WAREHOUSE.size[0] + 1, WAREHOUSE.size[1]]})
    assert moved.name == "warehouse" and not arena_accepts(warehouse, moved, None)
    # what is no arena id of this encoding takes nothing (and never raises)
    for odd in ("warehouse", "warehouse.45B14E24", "warehouse.45b14e2", "warehouse.45b14e24x", "a/b", "*"):
        assert not arena_accepts(odd, WAREHOUSE, None), odd


def test_describe_arena():
    assert describe_arena(arena_of(CORRIDOR)) == "corridor"
    assert describe_arena(arena_of(WAREHOUSE, "closed")) == "warehouse (start closed)"
    assert describe_arena("") == "any maze"
    assert describe_arena("strange") == "strange"


# -- the liveliness key -----------------------------------------------------------------------


def test_the_session_id_is_the_6th_chunk_of_the_liveliness_key_and_the_arena_the_optional_7th():
    robot = WorkerInfo(
        "r1", "robot", 1, PROTOCOL_VERSION, "pi4", arena_of(WAREHOUSE, "closed"), session="a1f3"
    )
    key = alive_key("a/b", robot)
    assert key == f"a/b/alive/worker/r1/robot/1/{PROTOCOL_VERSION}/pi4/a1f3/warehouse.45b14e24.closed"
    assert WorkerInfo.from_alive_key("a/b", key) == robot
    sim = WorkerInfo("w1", "sim", 16, PROTOCOL_VERSION, "node3", session="a1f3")
    assert alive_key("ns", sim) == f"ns/alive/worker/w1/sim/16/{PROTOCOL_VERSION}/node3/a1f3"  # no arena
    assert WorkerInfo.from_alive_key("ns", alive_key("ns", sim)) == sim
    old = WorkerInfo.from_alive_key("animat", "animat/alive/worker/node3-4711/sim/16/2/node3/any.thing")
    assert old == WorkerInfo("node3-4711", "sim", 16, 2, "node3")  # another version: its first 5 chunks
    for bad in (
        "ns/alive/worker/w/sim/16/2",
        f"ns/alive/worker/w/sim/16/{PROTOCOL_VERSION}/h",  # no session id
        f"ns/alive/worker/w/sim/16/{PROTOCOL_VERSION}/h/a1f3/arena/extra",
        f"ns/alive/worker/w/sim/16/{PROTOCOL_VERSION}//a1f3",
        "ns/alive/worker/w/sim/x/2/h/a",
    ):
        with pytest.raises(ProtocolError):
            WorkerInfo.from_alive_key("ns", bad)
    with pytest.raises(ValueError, match="arena 'a b' may hold only"):
        alive_key("ns", WorkerInfo("r1", "robot", 1, PROTOCOL_VERSION, "h", "a b", session="a1f3"))
    with pytest.raises(ValueError, match="worker r1 has no session id to announce"):
        alive_key("ns", WorkerInfo("r1", "robot", 1, PROTOCOL_VERSION, "h"))


def test_the_worker_table_keeps_workers_of_other_arenas_apart():
    said: list[str] = []
    table = WorkerTable(
        "ns", said.append, said.append, kinds=frozenset({"robot"}), maze=WAREHOUSE, start="open"
    )

    def token(wid: str, arena: str, kind: str = "robot") -> str:
        return alive_key("ns", WorkerInfo(wid, kind, 1, PROTOCOL_VERSION, "h", arena, session="a1f3"))

    for key in (
        token("r1", arena_of(CORRIDOR)),
        token("r2", arena_of(WAREHOUSE, "closed")),
        token("r3", arena_of(CORRIDOR)),
    ):
        table.on_token(key, True)
    assert table.alive == {} and not table.usable() and table.trusted() == []
    assert (
        table.arenas_elsewhere()
        == "robot workers in corridor.873a26dd (r1, r3), warehouse.45b14e24.closed (r2)"
    )
    table.on_token(token("r4", arena_of(WAREHOUSE, "open")), True)
    table.on_token(token("r5", arena_of(WAREHOUSE)), True)
    table.on_token(token("s1", "", "sim"), True)  # another kind: passed over, as before
    assert table.trusted() == ["r4", "r5"]
    for wid, arena in (
        ("r1", arena_of(CORRIDOR)),
        ("r2", arena_of(WAREHOUSE, "closed")),
        ("r3", arena_of(CORRIDOR)),
    ):
        table.on_token(token(wid, arena), False)
    assert table.arenas_elsewhere() == "" and table.elsewhere == {}
    assert said == []
    # without a maze (e.g. the verification tests' table) every arena is accepted
    anywhere = WorkerTable("ns", said.append, said.append)
    anywhere.on_token(token("r1", arena_of(CORRIDOR)), True)
    assert anywhere.trusted() == ["r1"]


def test_workers_and_monitor_say_where_a_robot_stands():
    robot = {"kind": "robot", "robot": "r1", "state": "idle", "arena": arena_of(WAREHOUSE, "closed")}
    assert worker_activity(robot) == "r1: idle, in warehouse (start closed)"
    assert worker_activity({**robot, "arena": ""}) == "r1: idle"
    assert worker_activity({"kind": "sim", "busy": False, "arena": arena_of(CORRIDOR)}) == "idle, in corridor"


# -- real zenoh: fake robot workers on loopback -------------------------------------------------


class FakeWorker:
    """A worker declared in-test on a session of its own: it records the trial (maze, start, n) of
    every request and answers with the simulator's results, as the protocol encodes them."""

    def __init__(self, router: str, namespace: str, info: WorkerInfo) -> None:
        self.received: list[tuple[str, str | None, int]] = []
        self._lock = threading.Lock()
        self.session = zenoh.open(zenoh_config.build_config(connect=[router]))
        self.info = info = dataclasses.replace(info, session=str(self.session.info.zid()))
        self._queryable = self.session.declare_queryable(eval_key(namespace, info.worker_id), self._on_query)
        self._token = self.session.liveliness().declare_token(alive_key(namespace, info))

    def _on_query(self, query: zenoh.Query) -> None:
        req = decode_request(query.payload.to_bytes())
        with self._lock:
            self.received.append((req.maze.name, req.start, len(req.seeds)))
        outcomes = run_trials(
            req.rule_sets, req.maze, start=req.start, seeds=req.seeds, robot=req.robot, fuzzy=req.fuzzy,
            max_steps=req.max_steps, blame_window=req.blame_window,
        )  # fmt: skip
        query.reply(query.key_expr, encode_reply(req.request_id, self.info.worker_id, list(outcomes), 0.0))

    def close(self) -> None:
        self._token.undeclare()
        self._queryable.undeclare()
        self.session.close()


@pytest.fixture
def fake_workers(router, namespace):
    """``fake_workers(id, kind, arena)`` -> a FakeWorker; all are closed after the test."""
    made: list[FakeWorker] = []

    def make(wid: str, kind: str = "robot", arena: str = "") -> FakeWorker:
        made.append(FakeWorker(router, namespace, WorkerInfo(wid, kind, 1, PROTOCOL_VERSION, "test", arena)))
        return made[-1]

    yield make
    for w in made:
        w.close()


def spec_of(maze: Maze, start: str | None = None) -> TrialSpec:
    return TrialSpec(maze, start, Robot(), FuzzySystem(), 60)


RULE_SETS = random_rule_set(np.random.default_rng(5), 12, size=(3,))
SEEDS = np.arange(3)


@contextlib.contextmanager
def evaluator_of(session, namespace, spec, said, **options):
    evaluator = ZenohEvaluator(
        session, spec, namespace, kinds=frozenset({"robot"}), say=said.append, **options
    )
    try:
        yield evaluator
    finally:
        evaluator.close()


@pytest.mark.slow
def test_a_robot_in_the_corridor_never_gets_a_warehouse_trial_and_the_run_says_so(
    namespace, session, fake_workers
):
    corridor = fake_workers("r1", arena=arena_of(CORRIDOR))
    said: list[str] = []
    waiting = (
        f"no robot worker stands in maze warehouse (start open): robot workers in {arena_of(CORRIDOR)} (r1): "
        "waiting for one to join"
    )
    with evaluator_of(session, namespace, spec_of(WAREHOUSE), said, wait_workers=3) as evaluator:
        started = time.monotonic()
        with pytest.raises(EvaluationError) as err:
            evaluator.evaluate(RULE_SETS, SEEDS)  # never evaluated here in the robot's stead
        assert 3 < time.monotonic() - started < 15
    assert str(err.value) == f"no worker joined within 3 s ({waiting.split(': waiting')[0]})"
    assert [line for line in said if line.startswith(waiting)] == [said[0]], said
    assert "\n" not in said[0] and "so far" in said[0]
    assert corridor.received == []
    # the control: the same robot takes the corridor's trials, and they are the simulator's
    with evaluator_of(session, namespace, spec_of(CORRIDOR), said, wait_workers=30) as evaluator:
        results = evaluator.evaluate(RULE_SETS, SEEDS)
        assert evaluator.served_by == ["r1"] * 3
    assert corridor.received == [("corridor", "left", 1)] * 3
    here = InProcessEvaluator(spec_of(CORRIDOR)).evaluate(RULE_SETS, SEEDS)
    assert [r.fitness for r in results] == [r.fitness for r in here]


@pytest.mark.slow
def test_a_warehouse_run_waits_for_a_robot_at_its_start_and_takes_it_when_it_joins(
    namespace, session, fake_workers
):
    corridor = fake_workers("r1", arena=arena_of(CORRIDOR))
    closed = fake_workers("r2", arena=arena_of(WAREHOUSE, "closed"))
    said: list[str] = []
    outcome: dict = {}
    with evaluator_of(session, namespace, spec_of(WAREHOUSE, "open"), said, wait_workers=60) as evaluator:

        def run() -> None:
            try:
                outcome["results"] = evaluator.evaluate(RULE_SETS, SEEDS)
                outcome["by"] = evaluator.served_by
            except Exception as exc:  # the test's assertions say what went wrong
                outcome["error"] = exc

        thread = threading.Thread(target=run)
        thread.start()
        deadline = time.monotonic() + 20
        while not said and time.monotonic() < deadline:
            time.sleep(0.1)
        assert said and said[0].startswith(
            "no robot worker stands in maze warehouse (start open): robot workers in "
            f"{arena_of(CORRIDOR)} (r1), {arena_of(WAREHOUSE, 'closed')} (r2): waiting for one to join ("
        ), said
        assert "results" not in outcome and "error" not in outcome  # it waits: nothing ran in-process
        at_open = fake_workers("r3", arena=arena_of(WAREHOUSE, "open"))
        thread.join(30)
        assert not thread.is_alive() and "error" not in outcome, outcome
    assert outcome["by"] == ["r3"] * 3
    assert at_open.received == [("warehouse", "open", 1)] * 3
    assert corridor.received == [] and closed.received == []
