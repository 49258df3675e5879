"""Mazes (paper §2.2): a W × H rectangle of walls, axis-aligned box obstacles, named starts.

Coordinates are metres, (0, 0) the bottom-left corner; headings are radians,
counter-clockwise from +x. Space is continuous: ranges come from exact ray
casting, collisions from the distance between the robot's disc and each box.

File format (JSON), e.g. ``shared/mazes/corridor.json``::

    {"name": "corridor",
     "size": [4.0, 4.0],                         # W, H in m
     "obstacles": [[x0, y0, x1, y1], ...],       # boxes in m, x0 < x1, y0 < y1
     "starts": {"left": [x, y, heading], ...},   # m, m, rad; the first is the default
     "goal": [x, y]}                             # optional, m

Obstacles must lie inside the walls and must not overlap (they may touch);
a start must lie inside the walls and outside every obstacle.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from shared import checks, kernel

SENSOR_ANGLES = (0.0, math.pi / 4, math.pi / 2, -math.pi / 4, -math.pi / 2)
"""Sensor directions from straight ahead, rad, in rule-field order (docs/model.md, Sensors)."""
MAX_RANGE = 5.0
"""Maximum sensor range, m."""
BUILTIN = ("corridor", "warehouse")
MAX_STARTS = 100
"""Most named starts in one maze."""


class MazeError(ValueError):
    """A maze description that cannot be used; the message names the maze and what is wrong."""

    def __init__(self, where: str, detail: str) -> None:
        super().__init__(f"{where}: {detail}")
        self.detail = detail


@dataclass(frozen=True)
class Maze:
    """A maze; see the module docstring for units. Validated on construction."""

    size: tuple[float, float]
    obstacles: tuple[tuple[float, float, float, float], ...] = ()
    starts: dict[str, tuple[float, float, float]] = field(default_factory=dict)
    goal: tuple[float, float] | None = None
    name: str = "maze"

    def __post_init__(self) -> None:
        where = self.name
        w, h = _floats(self.size, 2, where, "size")
        if w <= 0 or h <= 0:
            raise MazeError(where, f"size must be positive, got {[w, h]}")
        obstacles, boxes = _boxes(self.obstacles, where)
        x0, y0, x1, y1 = boxes.T
        outside = np.flatnonzero((x0 < 0) | (y0 < 0) | (x1 > w) | (y1 > h))
        if len(outside):
            box = boxes[outside[0]].tolist()
            raise MazeError(where, f"obstacle {outside[0]} {box} lies outside the {w:g} x {h:g} m walls")
        i, j = _overlapping(boxes)
        if i >= 0:
            raise MazeError(where, f"obstacles {i} and {j} overlap")
        if not isinstance(self.starts, dict) or not self.starts:
            raise MazeError(where, "needs at least one named start")
        if len(self.starts) > MAX_STARTS:
            raise MazeError(where, f"has {len(self.starts)} starts, more than {MAX_STARTS}")
        starts = {}
        for name, pose in self.starts.items():
            if not isinstance(name, str):
                raise MazeError(where, f"start names must be strings, got {checks.short(name)}")
            label = f"start {checks.short(name)}"
            x, y, psi = _floats(pose, 3, where, label)
            if not (0 < x < w and 0 < y < h):
                raise MazeError(where, f"{label} ({x:g}, {y:g}) lies outside the walls")
            inside = np.flatnonzero((x0 <= x) & (x <= x1) & (y0 <= y) & (y <= y1))
            if len(inside):
                raise MazeError(where, f"{label} ({x:g}, {y:g}) lies inside obstacle {inside[0]}")
            starts[name] = (x, y, psi)
        goal = None if self.goal is None else _floats(self.goal, 2, where, "goal")
        object.__setattr__(self, "size", (w, h))
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "starts", starts)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "_boxes", boxes)

    # -- construction -------------------------------------------------------------------------

    @classmethod
    def from_dict(cls, doc: object, where: str = "maze") -> Maze:
        """Build from the JSON document structure; errors name ``where`` and the field."""
        if not isinstance(doc, dict):
            raise MazeError(where, "a maze must be a JSON object")
        for key in ("size", "starts"):
            if key not in doc:
                raise MazeError(where, f"missing field {key!r}")
        unknown = [key for key in doc if key not in ("name", "size", "obstacles", "starts", "goal")]
        if unknown:
            raise MazeError(where, f"unknown field {checks.short(unknown[0])}")
        name = doc.get("name", where)
        if not isinstance(name, str) or len(name) > 100:
            raise MazeError(where, f"'name' must be a string of <= 100 characters, got {checks.short(name)}")
        if not isinstance(doc["starts"], dict):
            raise MazeError(where, "'starts' must map names to [x, y, heading]")
        if not isinstance(doc.get("obstacles", []), (list, tuple)):
            raise MazeError(where, "'obstacles' must be a list of [x0, y0, x1, y1]")
        return cls(
            size=doc["size"],
            obstacles=tuple(doc.get("obstacles", ())),
            starts=dict(doc["starts"]),
            goal=doc.get("goal"),
            name=name,
        )

    @classmethod
    def load(cls, path: str | Path) -> Maze:
        """Read a maze JSON file."""
        path = Path(path)
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise MazeError(str(path), "no such maze file") from None
        except json.JSONDecodeError as exc:
            raise MazeError(str(path), f"not valid JSON ({exc})") from None
        if isinstance(doc, dict):
            doc.setdefault("name", path.stem)
        try:
            return cls.from_dict(doc, where=str(path))
        except MazeError as exc:
            raise MazeError(str(path), exc.detail) from None

    @classmethod
    def builtin(cls, name: str) -> Maze:
        """One of :data:`BUILTIN`."""
        if name not in BUILTIN:
            raise MazeError(name, f"no such built-in maze (choose from {', '.join(BUILTIN)})")
        text = resources.files("shared.mazes").joinpath(f"{name}.json").read_text()
        return cls.from_dict(json.loads(text), where=name)

    @classmethod
    def resolve(cls, name_or_path: str) -> Maze:
        """A built-in maze by name, else a maze file by path."""
        if name_or_path in BUILTIN:
            return cls.builtin(name_or_path)
        if not Path(name_or_path).exists():
            raise MazeError(name_or_path, f"neither a built-in maze ({', '.join(BUILTIN)}) nor a maze file")
        return cls.load(name_or_path)

    def to_dict(self) -> dict:
        """The JSON document structure (round-trips through :meth:`from_dict`)."""
        doc = {
            "name": self.name,
            "size": list(self.size),
            "obstacles": [list(o) for o in self.obstacles],
            "starts": {k: list(v) for k, v in self.starts.items()},
        }
        if self.goal is not None:
            doc["goal"] = list(self.goal)
        return doc

    def fingerprint(self) -> str:
        """The SHA-256 (hex) of the maze's canonical JSON: :meth:`to_dict`, keys sorted, no spaces.

        Equal for equal mazes (name, walls, obstacles, starts, goal), whatever file they came from.
        """
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()

    # -- geometry ---------------------------------------------------------------------------

    @property
    def diagonal(self) -> float:
        """Length of the maze's diagonal, m."""
        return math.hypot(*self.size)

    @property
    def default_start(self) -> str:
        """The name of the first start, used when none is given."""
        return next(iter(self.starts))

    def start_pose(self, start: str | None = None) -> tuple[float, float, float]:
        """The named start pose (x, y, heading); None gives the first (default) start."""
        if start is None:
            return next(iter(self.starts.values()))
        if start not in self.starts:
            raise MazeError(self.name, f"unknown start {start!r} (choose from {', '.join(self.starts)})")
        return self.starts[start]

    def sense(
        self,
        x: np.ndarray,
        y: np.ndarray,
        heading: np.ndarray,
        angles: tuple[float, ...] = SENSOR_ANGLES,
        max_range: float = MAX_RANGE,
    ) -> np.ndarray:
        """Noise-free range readings (..., n_angles) in m, clipped to ``max_range``.

        x, y (m) and heading (rad) broadcast together; the poses must lie inside the walls.
        """
        x, y, heading = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, heading)))
        out = np.empty((x.size, len(angles)))
        kernel.sense_many(
            *(np.ascontiguousarray(v.ravel()) for v in (x, y, heading)),
            np.asarray(angles, dtype=float),
            float(max_range),
            *self.size,
            self._boxes,
            out,
        )
        return out.reshape(*x.shape, len(angles))

    def clearance(self, x: float, y: float) -> float:
        """Distance (m) from a point to the nearest wall or obstacle (0 inside an obstacle)."""
        return kernel.clearance(float(x), float(y), *self.size, self._boxes)

    def collides(self, x: float, y: float, radius: float) -> bool:
        """True where a disc of ``radius`` m centred at (x, y) touches a wall or obstacle."""
        return self.clearance(x, y) <= radius


def _floats(value: object, n: int, where: str, what: str) -> tuple[float, ...]:
    try:
        return checks.numbers(what, value, n)
    except ValueError as exc:
        raise MazeError(where, str(exc)) from None


def _boxes(obstacles: object, where: str) -> tuple[tuple[tuple[float, ...], ...], np.ndarray]:
    """Obstacles as tuples of numbers and as a (K, 4) float array, each x0 < x1, y0 < y1.

    Vectorized: 10^5 obstacles take milliseconds; a bad one is then found one by one.
    """
    if not isinstance(obstacles, (list, tuple)):
        raise MazeError(where, "'obstacles' must be a list of [x0, y0, x1, y1]")
    try:
        boxes = np.array(obstacles) if obstacles else np.zeros((0, 4))
        usable = boxes.shape == (len(obstacles), 4) and boxes.dtype.kind in "iuf"
        boxes = boxes.astype(float)
        usable = usable and bool(np.all(np.abs(boxes) <= checks.LIMIT))  # also false for NaN
    except (TypeError, ValueError, OverflowError):
        usable = False
    if not usable:
        for i, o in enumerate(obstacles):
            _floats(o, 4, where, f"obstacle {i}")  # names the first bad one
        raise MazeError(where, "'obstacles' must be a list of [x0, y0, x1, y1]")
    flat = np.flatnonzero((boxes[:, 0] >= boxes[:, 2]) | (boxes[:, 1] >= boxes[:, 3]))
    if len(flat):
        raise MazeError(where, f"obstacle {flat[0]} {boxes[flat[0]].tolist()} has zero or negative size")
    return tuple(map(tuple, obstacles)), boxes


def _overlapping(boxes: np.ndarray) -> tuple[int, int]:
    """A pair of box indices (i < j) sharing positive area, or (-1, -1); O(K log K)."""
    n = len(boxes)
    if n < 2:
        return -1, -1
    edges = np.concatenate([boxes[:, 2], boxes[:, 0]])
    events = np.lexsort((np.repeat([0, 1], n), edges))
    y0s = np.unique(boxes[:, 1])
    start_rank = np.searchsorted(y0s, boxes[:, 1])
    end_rank = np.searchsorted(y0s, boxes[:, 3])
    i, j = kernel.overlapping_boxes(boxes, events, start_rank, end_rank)
    return int(i), int(j)
