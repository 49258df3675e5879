"""Hostile and malformed requests: one-line refusals, never a crash or an internal error.

The pure tests run decoding and the work budget in this process (hypothesis
mutates a valid request); the slow test throws thousands of malformed
requests at one real worker process over zenoh on loopback.
"""

from __future__ import annotations

import math
import re
import struct
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.protocol import (
    Request,
    RequestDecoder,
    decode_error,
    decode_reply,
    decode_request,
    encode_request,
    eval_key,
    info_key,
)
from shared.rules import random_rule_set
from shared.sim import Robot, run_trials
from tests.helpers import CIRCLING, OPEN_MAZE
from worker.sim.backend import SimulatedBackend


def valid_request(n: int = 3, max_steps: int = 300) -> Request:
    return Request(
        rule_sets=random_rule_set(np.random.default_rng(0), 40, size=(n,)),
        seeds=np.arange(n),
        maze=Maze.builtin("corridor"),
        start=None,
        robot=Robot(),
        fuzzy=FuzzySystem(),
        max_steps=max_steps,
    )


GOOD = msgpack.unpackb(encode_request(valid_request()))


def with_field(path: tuple, value: object) -> dict:
    """A copy of the valid request document with the field at ``path`` set to ``value``."""
    doc = msgpack.unpackb(msgpack.packb(GOOD))
    target = doc
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return doc


def refusal(payload: bytes, max_work: int = 10**10) -> str | None:
    """What the worker's decode and budget say about a payload: None if it would be evaluated."""
    try:
        SimulatedBackend(max_work).check_budget(decode_request(payload))
    except ValueError as exc:
        return str(exc)
    return None


@pytest.mark.parametrize(
    "path, value, message",
    [
        (("fuzzy", "input_centres"), [0.0, math.nan, 5.0], r"input_centres\[1\] must be a number in"),
        (("fuzzy", "output_centres"), [-1.0, math.inf], r"output_centres\[1\] must be a number in"),
        (("fuzzy", "output_centres"), list(range(65)), "output_centres must be 2 to 64"),
        (("fuzzy", "cutoff"), math.nan, "cutoff must be a number in"),
        (("robot", "speed"), math.inf, "robot speed must be positive and at most 1e"),
        (("robot", "dt"), -0.1, "robot dt must be positive"),
        (("robot", "noise_bias"), "0.1", "robot noise_bias must be a number, got '0.1'"),
        (("robot", "noise_sigma"), math.nan, "robot noise_sigma must be a number in"),
        (("robot", "radius"), True, "robot radius must be a number, got True"),
        (("robot", "sensor_angles"), [0, 1, 2, 3, math.inf], r"robot sensor_angles\[4\] must be a number"),
        (("robot", "colour"), 1, "bad robot or fuzzy setting"),
        (("maze", "size"), [4.0, math.nan], r"size\[1\] must be a number in"),
        (("maze", "name"), "x" * 10**5, "'name' must be a string of <= 100 characters"),
        (("max_steps",), 10**6 + 1, "max_steps must lie in 1..1000000"),
        (("timeout",), math.nan, "'timeout' must be positive"),
        (("rule_sets", "shape"), [3, 40, 5], "rule_sets.shape must be"),
        (("protocol",), [[[[1]]]], r"protocol version \(\(\(\(...\),\),\),\) not supported"),
    ],
)
def test_every_number_is_checked_finite_and_in_range_with_a_one_line_error(path, value, message):
    error = refusal(msgpack.packb(with_field(path, value)))
    assert error is not None and "\n" not in error and len(error) < 300
    assert re.search(message, error), error


def test_work_over_the_budget_is_refused_before_running():
    many_rules = valid_request(n=16, max_steps=10**6)
    many_rules.rule_sets = np.ones((16, 10_624, 6), dtype=np.int64)  # 170k rules in all
    assert refusal(encode_request(many_rules)) == (
        "request needs 1.7e+11 rule evaluations (16 candidates x 1000000 steps x 10624 rules), "
        "over this worker's budget of 1e+10"
    )
    crowded = valid_request(n=16, max_steps=2000)
    cells = [(x + 0.25, y + 0.25, x + 0.75, y + 0.75) for x in range(317) for y in range(316)]
    crowded.maze = Maze(size=(320.0, 320.0), obstacles=cells, starts={"s": (318.0, 318.0, 0.0)})
    assert refusal(encode_request(crowded)).startswith("request needs 1.6e+10 ray-box tests")
    crowded.max_steps = 100
    assert refusal(encode_request(crowded)) is None  # the same maze with less work is fine
    long = valid_request(n=16, max_steps=10**6)
    assert "ask without trajectories" in refusal(encode_request(long))
    long.trajectories = False
    assert refusal(encode_request(long)) is None


_evil = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.binary(max_size=40),
    st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=6),
    st.dictionaries(st.text(max_size=5), st.integers(-(2**63), 2**63), max_size=3),
    st.integers(1, 300).map(lambda depth: nested(depth)),
)
_paths = st.sampled_from(
    [(k,) for k in GOOD]
    + [("robot", k) for k in GOOD["robot"]]
    + [("fuzzy", k) for k in GOOD["fuzzy"]]
    + [("maze", k) for k in GOOD["maze"]]
    + [("rule_sets", "shape"), ("rule_sets", "data"), ("maze", "obstacles", 0), ("maze", "starts", "left")]
    + [("maze", "obstacles", 0, 2), ("robot", "sensor_angles", 1), ("fuzzy", "input_centres", 1)]
    + [("timeout",), ("unknown",)]
)


def nested(depth: int) -> list:
    value: list = [1.0]
    for _ in range(depth):
        value = [value]
    return value


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(_paths, _evil), min_size=1, max_size=3))
def test_any_mutation_of_a_valid_request_is_evaluated_or_refused_in_one_line(changes):
    doc = GOOD
    for path, value in changes:
        try:
            doc = msgpack.unpackb(msgpack.packb(doc))
            target = doc
            for key in path[:-1]:
                target = target[key]
            target[path[-1]] = value
        except (TypeError, KeyError, IndexError):
            continue  # the path no longer exists after an earlier change
    error = refusal(msgpack.packb(doc))
    assert error is None or ("\n" not in error and "internal" not in error and len(error) < 400)


# -- one real worker ---------------------------------------------------------------------------

PEAK_RSS_BOUND = 400 * 2**20
"""The worker's peak resident memory through the fuzz run, bytes (~160 MB at rest; ~270 MB measured)."""


def _random_bytes(rng: np.random.Generator) -> bytes:
    payload = rng.bytes(int(rng.integers(0, 2000)))
    return payload if rng.random() < 0.5 else b"\x8a" + payload  # half start as a map of 10


def _wrong_type(rng: np.random.Generator) -> bytes:
    choices = [None, True, -1, 2**63, 1.5, "x", b"\x00", [1], {"a": 1}, [[]], {}]
    paths = (
        [(k,) for k in GOOD] + [("robot", k) for k in GOOD["robot"]] + [("fuzzy", k) for k in GOOD["fuzzy"]]
    )
    paths += [("maze", k) for k in GOOD["maze"]] + [("rule_sets", "shape"), ("rule_sets", "data")]
    path = paths[rng.integers(len(paths))]
    return msgpack.packb(with_field(path, choices[rng.integers(len(choices))]))


def _not_finite(rng: np.random.Generator) -> bytes:
    value = [math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324][rng.integers(6)]
    paths = [("robot", k) for k in GOOD["robot"] if k != "sensor_angles"]
    paths += [("fuzzy", "cutoff"), ("timeout",), ("robot", "sensor_angles", 2), ("fuzzy", "input_centres", 1)]
    paths += [("fuzzy", "output_centres", 0), ("maze", "size", 1), ("maze", "obstacles", 0, 3)]
    paths += [("maze", "starts", "left", 0)]
    return msgpack.packb(with_field(paths[rng.integers(len(paths))], value))


CELLS = [[i % 300 + 0.25, i // 300 + 0.25, i % 300 + 0.75, i // 300 + 0.75] for i in range(100_000)]


def _huge(rng: np.random.Generator) -> bytes:
    kind = rng.integers(6)
    if kind == 0:  # rule sets far over the budget (within the size limit)
        rules = int(rng.integers(5_000, 10_900))
        data = struct.pack("<i", 1) * (rules * 6 * 16)
        doc = with_field(("rule_sets",), {"shape": [16, rules, 6], "data": data})
        doc["seeds"], doc["max_steps"] = list(range(16)), 10**6
        return msgpack.packb(doc)
    if kind == 1:  # a shape claiming far more data than it carries
        return msgpack.packb(with_field(("rule_sets", "shape"), [2**40, 2**20, 6]))
    if kind == 2:  # steps and counts out of range
        return msgpack.packb(with_field(("max_steps",), int(rng.choice([0, 10**6 + 1, 2**62]))))
    if kind == 3:  # many obstacles: validated quickly, then over the ray budget
        cells = CELLS[: int(rng.integers(50_000, 100_000))]
        maze = {"size": [301.0, 400.0], "obstacles": cells, "starts": {"s": [300.5, 0.5, 0.0]}}
        doc = with_field(("maze",), maze)
        doc["max_steps"] = 100_000
        return msgpack.packb(doc)
    if kind == 4:  # long strings and many map entries
        return msgpack.packb(with_field(("request_id",), {str(i): i for i in range(5000)}))
    return b"\x00" * int(rng.integers(4 * 2**20 + 1, 6 * 2**20))  # over the size limit


def _deep(rng: np.random.Generator) -> bytes:
    depth = int(rng.integers(10, 100_000))
    if rng.random() < 0.5:  # msgpack arrays nested raw: 0x91 = array of one
        return msgpack.packb({**GOOD, "maze": None})[:-1] + b"\x91" * depth + b"\xc0"
    paths = [("maze", "size"), ("maze", "obstacles"), ("maze", "starts", "left"), ("robot", "sensor_angles")]
    paths += [("fuzzy", "input_centres"), ("maze", "goal"), ("seeds",), ("rule_sets", "shape")]
    return msgpack.packb(with_field(paths[rng.integers(len(paths))], nested(min(depth, 1000))))


CLASSES = {
    "random bytes": (_random_bytes, 600),
    "wrong types": (_wrong_type, 500),
    "NaN and inf": (_not_finite, 500),
    "huge sizes": (_huge, 60),
    "deep nesting": (_deep, 440),
}


def peak_rss(pid: int) -> int:
    """A process's peak resident set (VmHWM), bytes (Linux)."""
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    raise AssertionError("no VmHWM")


@pytest.mark.slow
def test_thousands_of_malformed_requests_neither_crash_nor_confuse_one_worker(namespace, workers, session):
    (proc,) = workers(1)
    worker_id = proc.args[proc.args.index("--id") + 1]
    key = eval_key(namespace, worker_id)
    good = valid_request()
    expected = [r.distance for r in run_trials(good.rule_sets, good.maze, seeds=good.seeds, max_steps=300)]
    rng = np.random.default_rng(11)
    sent, started = 0, time.monotonic()
    for name, (make, count) in CLASSES.items():
        for _ in range(count):
            (reply,) = list(session.get(key, payload=make(rng), timeout=30))
            sent += 1
            if reply.ok is not None:  # a mutation that is still a valid request
                continue
            message, retry = decode_error(reply.err.payload.to_bytes())
            assert "internal" not in message and "\n" not in message and not retry, (name, message)
        (reply,) = list(session.get(key, payload=encode_request(good), timeout=30))
        assert reply.ok is not None, (name, decode_error(reply.err.payload.to_bytes()))
        assert [o.distance for o in decode_reply(reply.ok.payload.to_bytes(), 3)] == expected, name
        assert proc.poll() is None, name
    assert sent >= 2000 and time.monotonic() - started < 60
    assert peak_rss(proc.pid) < PEAK_RSS_BOUND


@pytest.mark.slow
def test_a_full_queue_gives_busy_replies_and_a_late_request_is_abandoned(namespace, workers, session):
    (proc,) = workers(1, "--max-queued", "1")
    worker_id = proc.args[proc.args.index("--id") + 1]
    key = eval_key(namespace, worker_id)
    long = valid_request()
    long.rule_sets, long.seeds = np.stack([CIRCLING] * 4), np.arange(4)
    long.maze = OPEN_MAZE
    long.max_steps, long.trajectories, long.timeout = 1_000_000, False, 1.0
    started = time.monotonic()
    running = session.get(key, payload=encode_request(long), timeout=30)
    while not busy_now(session, info_key(namespace, worker_id)):
        pass
    waiting = session.get(key, payload=encode_request(valid_request()), timeout=30)
    (busy,) = list(session.get(key, payload=encode_request(valid_request()), timeout=30))
    assert decode_error(busy.err.payload.to_bytes()) == (
        f"worker {worker_id} is busy (1 queries waiting)",
        True,
    )
    (abandoned,) = list(running)
    assert decode_error(abandoned.err.payload.to_bytes()) == (
        "request abandoned: still running 1 s after it arrived",
        False,
    )
    assert time.monotonic() - started < 20
    (served,) = list(waiting)
    assert len(decode_reply(served.ok.payload.to_bytes(), 3)) == 3


def busy_now(session, key: str) -> bool:
    """The worker's ``busy`` as its info queryable says it."""
    (reply,) = [r for r in session.get(key, timeout=5) if r.ok]
    return bool(msgpack.unpackb(reply.ok.payload.to_bytes())["busy"])


def test_a_decoder_that_keeps_settings_still_refuses_every_bad_request():
    decoder = RequestDecoder()
    good = encode_request(valid_request())
    assert decoder.decode(good).maze is decoder.decode(good).maze  # validated once, kept
    bad = msgpack.packb(with_field(("robot", "speed"), math.inf))
    with pytest.raises(ValueError, match="robot speed must be positive"):
        decoder.decode(bad)
    with pytest.raises(ValueError, match="robot speed must be positive"):
        decoder.decode(bad)  # a refused setting is never kept
    other_start = with_field(("start",), "attic")
    with pytest.raises(ValueError, match="unknown start 'attic'"):
        decoder.decode(msgpack.packb(other_start))
    named = decoder.decode(msgpack.packb(with_field(("start",), "left")))
    assert named.start == "left" and decoder.decode(good).start is None


def test_a_decoder_keeps_a_bounded_number_of_settings():
    decoder = RequestDecoder(cached=4)
    for i in range(10):
        decoder.decode(msgpack.packb(with_field(("maze", "name"), f"maze {i}")))
    assert len(decoder._settings) == 4
    assert decoder.decode(msgpack.packb(with_field(("maze", "name"), "maze 9"))).maze.name == "maze 9"


def test_the_worked_example_in_the_protocol_doc_is_what_the_encoder_writes():
    doc = (Path(__file__).parents[1] / "docs" / "protocol.md").read_text()
    dump = doc[doc.index("### Encoder check") :].split("```")[1]
    expected = bytes.fromhex("".join(line[6:] for line in dump.strip().splitlines()))
    maze = Maze.from_dict({"name": "m", "size": [1, 1], "obstacles": [], "starts": {"c": [0.5, 0.5, 0]}})
    fuzzy = FuzzySystem((0, 2.5, 5), (-1, 0, 1), 0.01)
    request = Request(
        np.array([[[1, 2, 3, 1, 2, 3]]]), np.array([7]), maze, None, Robot(), fuzzy, 10, request_id="r1"
    )
    assert encode_request(request) == expected
    assert f"{len(expected)} bytes" in doc
