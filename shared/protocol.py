"""The evaluation wire protocol: key expressions and msgpack messages (docs/protocol.md).

Pure encoding and validation, no zenoh: the worker's serving loop and the
coordinator's dispatcher put these bytes on the wire.

A request carries everything a trial needs (the maze itself, so a worker
needs no files); a reply carries per candidate either a trial result or an
error. Arrays travel as little-endian bytes with an explicit shape.
"""

from __future__ import annotations

import dataclasses
import re
from collections import OrderedDict
from dataclasses import dataclass, field

import msgpack
import numpy as np

from shared import checks
from shared.credit import BLAME_WINDOW
from shared.fuzzy import FuzzySystem
from shared.maze import Maze
from shared.rules import FIELDS, N_SENSORS, validate_rule_set
from shared.sim import Robot, TrialResult

PROTOCOL_VERSION = 3
DEFAULT_NAMESPACE = "animat"
MAX_REQUEST_BYTES = 4 * 1024 * 1024
"""Default largest request a worker accepts (bytes); a Pitt1 generation is ~15 kB."""

MAX_REQUEST_STEPS = 1_000_000
"""Most steps per trial a request may ask for (a worker's bound; ``shared.sim.MAX_STEPS``, 2000, is
a trial's default length)."""
_MAX_MAP_LEN = 4096
"""Most entries of any msgpack map in a request (a maze has at most 100 starts)."""

_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


class ProtocolError(ValueError):
    """A message that does not follow the protocol; the text says what is wrong."""


# -- key expressions --------------------------------------------------------------------------


def check_name(what: str, name: str) -> str:
    """A worker id, host, namespace part or run id usable as one key chunk."""
    if not _NAME.match(name):
        raise ValueError(f"{what} {name!r} may hold only letters, digits and . _ -")
    return name


def check_namespace(namespace: str) -> str:
    """A key prefix of one or more '/'-separated chunks of letters, digits and . _ -."""
    for chunk in namespace.split("/"):
        check_name("namespace chunk", chunk)
    return namespace


def run_id_for(name: str, owner: str | None = None) -> str:
    """A run directory's name made usable as a key chunk (other characters become '_'); with an
    ``owner`` (the coordinator certificate's common name, in secure mode) ``OWNER:NAME``, the only
    run ids the router lets that coordinator publish (shared.secure)."""
    run_id = re.sub(r"[^A-Za-z0-9_.\-]", "_", name) or "run"
    return f"{owner}:{run_id}" if owner else run_id


def eval_key(namespace: str, worker_id: str) -> str:
    """The queryable a worker answers evaluation requests on."""
    return f"{namespace}/worker/{worker_id}/eval"


def info_key(namespace: str, worker_id: str) -> str:
    """The queryable a worker answers status queries on."""
    return f"{namespace}/worker/{worker_id}/info"


def alive_key(namespace: str, info: WorkerInfo) -> str:
    """The worker's liveliness token: its attributes as key chunks, its session id the 6th, the
    arena (if any) the 7th. ValueError if ``info`` names no session (:meth:`Worker.serve` sets it)."""
    if not info.session:
        raise ValueError(f"worker {info.worker_id} has no session id to announce")
    key = (
        f"{namespace}/alive/worker/{info.worker_id}/{info.kind}/{info.capacity}/{info.protocol}/{info.host}"
        f"/{check_name('session id', info.session)}"
    )
    return f"{key}/{check_name('arena', info.arena)}" if info.arena else key


def alive_pattern(namespace: str, worker_id: str = "*") -> str:
    """The liveliness tokens of all workers, or of the one with ``worker_id``."""
    return f"{namespace}/alive/worker/{worker_id}/**"


def run_key(namespace: str, run_id: str, what: str = "generation") -> str:
    """A run's keys: ``generation`` records, ``status`` and the ``history`` queryable ('*' for all runs)."""
    return f"{namespace}/run/{run_id}/{what}"


@dataclass(frozen=True)
class WorkerInfo:
    """What a worker announces. kind: sim | robot; capacity: candidates per request; arena: the
    maze (and start) it stands in, as :func:`arena_of` gives it ("": any maze, as a sim worker);
    session: the zenoh session id (``str(session.info.zid())``) that declared the token and answers
    as this worker ("" until :meth:`worker.serve.Worker.serve` fills it in, or another version's token)."""

    worker_id: str
    kind: str
    capacity: int
    protocol: int
    host: str
    arena: str = ""
    session: str = field(default="", kw_only=True)

    @classmethod
    def from_alive_key(cls, namespace: str, key: str) -> WorkerInfo:
        """Parse a liveliness key: ID/KIND/CAPACITY/PROTOCOL/HOST/SESSION[/ARENA] (docs/protocol.md §1).

        A token of another protocol version gives its first five chunks only (its layout is that
        version's), so that a coordinator can say which version it speaks.
        """
        prefix = f"{namespace}/alive/worker/"
        parts = key[len(prefix) :].split("/") if key.startswith(prefix) else []
        if len(parts) < 5 or not all(parts):
            raise ProtocolError(f"not a worker liveliness key: {key}")
        worker_id, kind, capacity, protocol, host, *rest = parts
        try:
            capacity_, protocol_ = int(capacity), int(protocol)
        except ValueError:
            raise ProtocolError(f"bad capacity or protocol in worker liveliness key: {key}") from None
        if protocol_ != PROTOCOL_VERSION:
            return cls(worker_id, kind, capacity_, protocol_, host)
        if len(rest) not in (1, 2):
            raise ProtocolError(f"not a worker liveliness key: {key}")
        session, *arena = rest
        return cls(worker_id, kind, capacity_, protocol_, host, *arena, session=session)


# -- arenas -----------------------------------------------------------------------------------
#
# A robot stands in one physical maze, so its worker announces that maze as its arena, and it
# gets only trials of that maze (docs/protocol.md §1). An arena id is one key chunk:
#   <name>.<fingerprint>          any start of the maze
#   <name>.<fingerprint>.<start>  only that start
# name: the maze's name, every character but letters, digits, '_' and '-' made '_' (so the first
# '.' ends it); fingerprint: the first 8 hex digits of Maze.fingerprint() (the SHA-256 of the
# maze's canonical JSON), which tells apart two mazes of one name; start: a key-safe start name.

_FINGERPRINT = 8
"""Hex digits of the maze's fingerprint in an arena id."""


def arena_of(maze: Maze, start: str | None = None) -> str:
    """The arena id of ``maze`` (any start), or of ``maze`` with ``start`` fixed.

    ValueError (one line) if ``start`` is not one of the maze's starts or not usable in a key.
    """
    name = re.sub(r"[^A-Za-z0-9_\-]", "_", maze.name) or "maze"
    arena = f"{name}.{maze.fingerprint()[:_FINGERPRINT]}"
    if start is None:
        return arena
    maze.start_pose(start)  # MazeError (a ValueError) names the maze's starts
    if not _NAME.match(start):
        raise ValueError(
            f"start {start!r} of maze {maze.name} cannot fix an arena: "
            "its name may hold only letters, digits and . _ -"
        )
    return f"{arena}.{start}"


def _arena_parts(arena: str) -> tuple[str, str, str | None] | None:
    """(name, fingerprint, start or None) of an arena id; None if it is not one."""
    parts = arena.split(".", 2)
    hexdigits = re.fullmatch(f"[0-9a-f]{{{_FINGERPRINT}}}", parts[1]) if len(parts) > 1 else None
    if hexdigits is None or not _NAME.match(arena):
        return None
    return parts[0], parts[1], parts[2] if len(parts) == 3 else None


def arena_accepts(arena: str, maze: Maze, start: str | None) -> bool:
    """Whether a worker standing in ``arena`` may run trials of ``maze`` from ``start``.

    "" accepts every trial; an arena of the maze without a start, every start of it; one with a
    start, that start only (``start`` None: the maze's default start). An id that is not an arena
    of this encoding accepts nothing. Never raises.
    """
    if not arena:
        return True
    parts = _arena_parts(arena)
    if parts is None or f"{parts[0]}.{parts[1]}" != arena_of(maze):
        return False
    return parts[2] is None or parts[2] == (maze.default_start if start is None else start)


def describe_arena(arena: str) -> str:
    """An arena in words: ``corridor``, ``corridor (start left)``, ``any maze`` for ""."""
    if not arena:
        return "any maze"
    parts = _arena_parts(arena)
    if parts is None:
        return arena
    name, _, start = parts
    return name if start is None else f"{name} (start {start})"


# -- requests ---------------------------------------------------------------------------------


@dataclass
class Request:
    """An evaluation request: rule sets (B, R, 6) with one seed each, and the trial settings."""

    rule_sets: np.ndarray
    seeds: np.ndarray
    maze: Maze
    start: str | None
    robot: Robot
    fuzzy: FuzzySystem
    max_steps: int
    trajectories: bool = True
    request_id: str = ""
    blame_window: int = BLAME_WINDOW
    timeout: float | None = None
    """s from the request's arrival after which the worker abandons it (None: the worker's own limit)."""
    credit: bool = True
    """Report the per-rule credit (progress, blame, uncovered); False: those fields are empty."""


class RequestEncoder:
    """Encodes the requests of one run: its trial settings (maze, start, robot, fuzzy system,
    max_steps, blame_window, credit) are packed once, as the map entries every request repeats."""

    def __init__(
        self,
        maze: Maze,
        start: str | None,
        robot: Robot,
        fuzzy: FuzzySystem,
        max_steps: int,
        blame_window: int = BLAME_WINDOW,
        credit: bool = True,
    ) -> None:
        fixed = {
            "maze": maze.to_dict(),
            "start": start,
            "robot": dataclasses.asdict(robot),
            "fuzzy": dataclasses.asdict(fuzzy),
            "max_steps": int(max_steps),
            "blame_window": int(blame_window),
            "credit": bool(credit),
        }
        self._packer = msgpack.Packer(use_bin_type=True)
        self._count = len(fixed)
        self._fixed = b"".join(self._packer.pack(k) + self._packer.pack(v) for k, v in fixed.items())

    @classmethod
    def of(cls, req: Request) -> RequestEncoder:
        return cls(req.maze, req.start, req.robot, req.fuzzy, req.max_steps, req.blame_window, req.credit)

    def encode(
        self,
        rule_sets: np.ndarray,
        seeds: np.ndarray,
        *,
        trajectories: bool = True,
        request_id: str = "",
        timeout: float | None = None,
    ) -> bytes:
        """One request's payload: a msgpack map of the fixed entries and this request's own."""
        rule_sets = np.asarray(rule_sets)
        own = {
            "protocol": PROTOCOL_VERSION,
            "request_id": request_id,
            "rule_sets": {"shape": list(rule_sets.shape), "data": rule_sets.astype("<i4").tobytes()},
            "seeds": [int(s) for s in seeds],
            "trajectories": bool(trajectories),
        }
        if timeout is not None:
            own["timeout"] = float(timeout)
        pack = self._packer.pack
        return b"".join(
            [
                self._packer.pack_map_header(self._count + len(own)),
                *(pack(k) + pack(v) for k, v in own.items()),
                self._fixed,
            ]
        )


def encode_request(req: Request) -> bytes:
    """One request's payload (a run's dispatcher keeps a :class:`RequestEncoder` instead)."""
    return RequestEncoder.of(req).encode(
        req.rule_sets,
        req.seeds,
        trajectories=req.trajectories,
        request_id=req.request_id,
        timeout=req.timeout,
    )


def _field(doc: dict, name: str, kinds: type):
    if name not in doc:
        raise ProtocolError(f"request is missing field {name!r}")
    value = doc[name]
    if not isinstance(value, kinds) or (isinstance(value, bool) and kinds is int):
        raise ProtocolError(f"request field {name!r} has the wrong type ({type(value).__name__})")
    return value


def _optional(doc: dict, name: str, kind: type, default):
    value = doc.get(name, default)
    if not isinstance(value, kind):
        raise ProtocolError(f"request field {name!r} must be a {kind.__name__}")
    return value


def check_size(size: int, max_bytes: int, what: str = "request") -> None:
    """ProtocolError if a payload of ``size`` bytes is over the limit (checked before it is copied)."""
    if size > max_bytes:
        raise ProtocolError(f"{what} of {size} bytes exceeds the limit of {max_bytes} bytes")


def _unpack(payload: bytes, max_bytes: int, what: str, use_list: bool = True) -> dict:
    check_size(len(payload), max_bytes, what)
    try:
        doc = msgpack.unpackb(
            payload, raw=False, strict_map_key=False, max_map_len=_MAX_MAP_LEN, use_list=use_list
        )
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise ProtocolError(f"{what} is not valid msgpack ({type(exc).__name__})") from None
    if not isinstance(doc, dict):
        raise ProtocolError(f"{what} must be a msgpack map")
    version = doc.get("protocol")
    if isinstance(version, bool) or version != PROTOCOL_VERSION:
        raise ProtocolError(
            f"protocol version {checks.short(version)} not supported (this side speaks {PROTOCOL_VERSION})"
        )
    return doc


SETTINGS_CACHED = 16
"""Trial settings (maze, start, robot, fuzzy system) a :class:`RequestDecoder` keeps validated."""
_SETTINGS_CACHED_BYTES = 64 * 1024
"""Largest packed settings kept (a maze of ~2000 obstacles); larger ones are validated every time."""


class RequestDecoder:
    """Parses and validates requests; the trial settings a run repeats in every request are
    validated once and kept (the last :data:`SETTINGS_CACHED`, keyed by their exact contents)."""

    def __init__(self, max_bytes: int = MAX_REQUEST_BYTES, cached: int = SETTINGS_CACHED) -> None:
        self.max_bytes = max_bytes
        self.cached = cached
        self._settings: OrderedDict[bytes, tuple[Maze, Robot, FuzzySystem]] = OrderedDict()

    def _trial_settings(self, doc: dict) -> tuple[Maze, str | None, Robot, FuzzySystem]:
        start = doc.get("start")
        if start is not None and not isinstance(start, str):
            raise ProtocolError("request field 'start' must be a string or nil")
        parts = (_field(doc, "maze", dict), start, _field(doc, "robot", dict), _field(doc, "fuzzy", dict))
        key = msgpack.packb(parts, use_bin_type=True)
        if key in self._settings:
            self._settings.move_to_end(key)
            return (self._settings[key][0], start, *self._settings[key][1:])
        try:
            maze = Maze.from_dict(parts[0], where="request maze")
            maze.start_pose(start)
            robot = Robot(**parts[2])
            fuzzy = FuzzySystem(**parts[3])
        except TypeError as exc:
            raise ProtocolError(
                f"request has a bad robot or fuzzy setting ({checks.short(str(exc))})"
            ) from None
        if self.cached and len(key) <= _SETTINGS_CACHED_BYTES:
            self._settings[key] = (maze, robot, fuzzy)
            while len(self._settings) > self.cached:
                self._settings.popitem(last=False)
        return maze, start, robot, fuzzy

    def decode(self, payload: bytes) -> Request:
        """Parse and validate a request; ProtocolError names the first thing wrong.

        Rule sets are not validated here: a bad rule set is a per-candidate error.
        """
        doc = _unpack(payload, self.max_bytes, "request", use_list=False)  # tuples: 2.5x faster for big mazes
        packed = _field(doc, "rule_sets", dict)
        shape = packed.get("shape")
        data = packed.get("data")
        if not (
            isinstance(shape, tuple)
            and len(shape) == 3
            and all(isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in shape)
            and shape[2] == len(FIELDS)
        ):
            raise ProtocolError(
                f"rule_sets.shape must be [B, R, 6] of positive integers, got {checks.short(shape)}"
            )
        if not isinstance(data, bytes) or len(data) != 4 * shape[0] * shape[1] * shape[2]:
            raise ProtocolError(f"rule_sets.data must be {shape} int32 little-endian bytes")
        rule_sets = np.frombuffer(data, dtype="<i4").reshape(shape).astype(np.int64)
        seeds = _field(doc, "seeds", tuple)
        if len(seeds) != shape[0] or not all(
            isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2**63 for s in seeds
        ):
            raise ProtocolError(f"seeds must be {shape[0]} integers in [0, 2**63), one per rule set")
        maze, start, robot, fuzzy = self._trial_settings(doc)
        max_steps = _field(doc, "max_steps", int)
        if not 1 <= max_steps <= MAX_REQUEST_STEPS:
            raise ProtocolError(f"max_steps must lie in 1..{MAX_REQUEST_STEPS}, got {max_steps}")
        blame_window = _optional(doc, "blame_window", int, BLAME_WINDOW)
        if isinstance(blame_window, bool) or not 0 <= blame_window <= 1_000_000:
            raise ProtocolError(f"blame_window must lie in 0..1000000, got {blame_window}")
        timeout = doc.get("timeout")
        if timeout is not None:
            timeout = checks.number("request field 'timeout'", timeout, positive=True)
        return Request(
            rule_sets=rule_sets,
            seeds=np.array(seeds, dtype=np.int64),
            maze=maze,
            start=start,
            robot=robot,
            fuzzy=fuzzy,
            max_steps=max_steps,
            trajectories=_optional(doc, "trajectories", bool, True),
            request_id=_optional(doc, "request_id", str, ""),
            blame_window=blame_window,
            timeout=timeout,
            credit=_optional(doc, "credit", bool, True),
        )


def decode_request(payload: bytes, max_bytes: int = MAX_REQUEST_BYTES) -> Request:
    """Parse and validate one request (a worker keeps a :class:`RequestDecoder` instead)."""
    return RequestDecoder(max_bytes, cached=0).decode(payload)


def check_candidate(req: Request, index: int) -> str | None:
    """The error of candidate ``index`` (an invalid rule set), or None if it can be evaluated."""
    try:
        validate_rule_set(req.rule_sets[index], req.fuzzy.n_input_mfs, req.fuzzy.n_output_mfs)
    except ValueError as exc:
        return f"invalid rule set: {exc}"
    return None


# -- replies ----------------------------------------------------------------------------------


def encode_reply(request_id: str, worker_id: str, outcomes: list[TrialResult | str], elapsed: float) -> bytes:
    """A reply: per candidate a TrialResult or an error string, in request order."""
    results = []
    for out in outcomes:
        if isinstance(out, str):
            results.append({"ok": False, "error": out})
        else:
            result = {
                "ok": True,
                "distance": out.distance,
                "fitness": out.fitness,
                "collided": out.collided,
                "steps": out.steps,
                "seed": out.seed,
                "activity": out.activity.astype("<f8").tobytes(),
                "trajectory": out.trajectory.astype("<f4").tobytes(),
                "progress": out.progress.astype("<f8").tobytes(),
                "blame": out.blame.astype("<f8").tobytes(),
                "uncovered": out.uncovered.astype("<i4").tobytes(),
                "uncovered_steps": out.uncovered_steps.astype("<i4").tobytes(),
            }
            if out.wall_time is not None:
                result["wall_time"] = float(out.wall_time)
            results.append(result)
    doc = {
        "protocol": PROTOCOL_VERSION,
        "request_id": request_id,
        "worker": worker_id,
        "elapsed": elapsed,
        "results": results,
    }
    return msgpack.packb(doc, use_bin_type=True)


def decode_reply(payload: bytes, n_candidates: int, max_bytes: int = 1 << 30) -> list[TrialResult | str]:
    """Per candidate a TrialResult or the worker's error string; ProtocolError if malformed."""
    doc = _unpack(payload, max_bytes, "reply")
    results = doc.get("results")
    if not isinstance(results, list) or len(results) != n_candidates:
        raise ProtocolError(f"reply must carry {n_candidates} results")
    out: list[TrialResult | str] = []
    try:
        for r in results:
            if not r["ok"]:
                out.append(str(r.get("error", "unknown error")))
                continue
            steps = int(r["steps"])
            trajectory = np.frombuffer(r["trajectory"], dtype="<f4").reshape(-1, 3).copy()
            if len(trajectory) not in (0, steps):
                raise ProtocolError(f"reply trajectory has {len(trajectory)} rows for {steps} steps")
            out.append(
                TrialResult(
                    distance=float(r["distance"]),
                    fitness=float(r["fitness"]),
                    collided=bool(r["collided"]),
                    steps=steps,
                    activity=np.frombuffer(r["activity"], dtype="<f8").copy(),
                    trajectory=trajectory,
                    seed=int(r["seed"]),
                    progress=np.frombuffer(r["progress"], dtype="<f8").copy(),
                    blame=np.frombuffer(r["blame"], dtype="<f8").copy(),
                    uncovered=np.frombuffer(r["uncovered"], dtype="<i4")
                    .reshape(-1, N_SENSORS)
                    .astype(np.int64),
                    uncovered_steps=np.frombuffer(r["uncovered_steps"], dtype="<i4").astype(np.int64),
                    wall_time=float(r["wall_time"]) if "wall_time" in r else None,
                )
            )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ProtocolError(f"malformed result in reply ({type(exc).__name__}: {exc})") from None
    return out


def encode_error(message: str, retry: bool = False) -> bytes:
    """The payload of an error reply (zenoh reply_err) to a whole request.

    retry: the request is fine but this worker cannot take it (it is shutting down): send it elsewhere.
    """
    return msgpack.packb({"protocol": PROTOCOL_VERSION, "error": message, "retry": retry}, use_bin_type=True)


def decode_error(payload: bytes) -> tuple[str, bool]:
    """(message, retry) of an error reply; zenoh's own errors (e.g. ``Timeout``) are plain text."""
    try:
        doc = msgpack.unpackb(payload, raw=False)
        if isinstance(doc, dict) and "error" in doc:
            return str(doc["error"]), doc.get("retry") is True
    except Exception:
        pass
    return payload.decode("utf-8", "replace"), False
