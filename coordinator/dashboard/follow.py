"""Feeding a :class:`~coordinator.dashboard.state.Board`: zenoh's publications and named directories.

On zenoh (a session, when there is a network): the runs' generation records, status and history
(docs/protocol.md §8, as ``animat monitor`` follows them), the runs' liveliness, the worker pool
polled every :data:`WORKERS_EVERY` s (``animat workers``' query), and for each robot worker the
robot's own odometry and scan topics over zenoh (``--ros bridge`` or ``rmw``, as the robot worker
reads them). Directories are polled every :data:`POLL` s and re-read only when they changed.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path

import zenoh

from coordinator.dashboard.state import (
    Board,
    RecordTail,
    directory_kind,
    read_best,
    read_experiment,
    read_run_directory,
)
from coordinator.evaluation.launch import list_workers
from coordinator.results.monitor import GRACE, _decode
from shared.maze import BUILTIN, MAX_RANGE, SENSOR_ANGLES, Maze
from shared.protocol import arena_of, run_key
from shared.ros import messages
from worker.robot.link import RosLink

POLL = 0.5
"""s between looks at the named directories"""

WORKERS_EVERY = 2.0
"""s between queries of the worker pool"""


def arena_maze(arena: str) -> tuple[Maze | None, str | None]:
    """The built-in maze (and start, if the arena fixes one) of a worker's arena id; (None, None)
    for any other."""
    for name in BUILTIN:
        maze = Maze.builtin(name)
        base = arena_of(maze)
        if arena == base or arena.startswith(base + "."):
            return maze, arena[len(base) + 1 :] or None
    return None, None


class _RunWatch:
    """One run directory: re-read when its files change."""

    def __init__(self, path: Path) -> None:
        self.path, self.tail, self.seen = path, RecordTail(path), None

    def poll(self, board: Board) -> None:
        files = [
            self.path / n for n in ("endpoint.json", "generations.jsonl", "best.json", "validation.jsonl")
        ]
        stamp = tuple(f.stat().st_mtime_ns if f.exists() else None for f in files)
        if stamp == self.seen:
            return
        best = read_best(self.path) if self.seen is None or stamp[2] != self.seen[2] else None
        self.seen = stamp
        board.take_directory(read_run_directory(self.path), self.tail.read(), best)


class _ExperimentWatch:
    """One experiment directory: its grid and report, and each of its run directories."""

    def __init__(self, path: Path) -> None:
        self.path, self.seen, self.runs = path, None, {}

    def poll(self, board: Board) -> None:
        files = [self.path / "experiment.json", self.path / "report.md", *sorted(self.path.glob("*.png"))]
        stamp = (tuple(f.stat().st_mtime_ns if f.exists() else None for f in files), len(self.runs))
        if stamp != self.seen:
            self.seen = stamp
            board.take_experiment(read_experiment(self.path))
        for run in sorted((self.path / "runs").glob("*/config.json")):
            self.runs.setdefault(run.parent, _RunWatch(run.parent))
        for watch in self.runs.values():
            watch.poll(board)


class Follower:
    """Keeps ``board`` up to date from ``session`` (None: no network) and ``directories``."""

    def __init__(
        self,
        board: Board,
        session: zenoh.Session | None,
        namespace: str,
        directories: list[str],
        ros: str = "bridge",
    ) -> None:
        self.board, self.session, self.namespace, self.ros = board, session, namespace, ros
        self.watches = [
            _RunWatch(Path(d)) if directory_kind(d) == "run" else _ExperimentWatch(Path(d))
            for d in directories
        ]
        self._stop = threading.Event()
        self._declared: list = []
        self._links: dict[str, RosLink] = {}
        self._left: dict[str, object] = {}  # runs whose coordinator's token went: a mark per leaving
        self._threads = [threading.Thread(target=self._watch_directories, daemon=True)]
        if session is not None:
            self._threads.append(threading.Thread(target=self._watch_workers, daemon=True))

    def start(self) -> None:
        """Subscribe, ask the runs for their history, and start polling."""
        for watch in self.watches:
            watch.poll(self.board)
        if self.session is not None:
            s, ns = self.session, self.namespace
            self._declared += [
                s.declare_subscriber(run_key(ns, "*", "generation"), self._on_generation),
                s.declare_subscriber(run_key(ns, "*", "status"), self._on_status),
                s.liveliness().declare_subscriber(run_key(ns, "*", "alive"), self._on_token),
            ]
            for reply in s.get(run_key(ns, "*", "history"), timeout=5):
                doc = _decode(reply.ok.payload.to_bytes()) if reply.ok is not None else None
                if doc is not None:
                    self.board.take_status(doc)
        for t in self._threads:
            t.start()

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5)
        for link in self._links.values():
            link.close()
        for d in self._declared:
            d.undeclare()

    # -- zenoh ------------------------------------------------------------------------------------

    def _on_generation(self, sample: zenoh.Sample) -> None:
        doc = _decode(sample.payload.to_bytes())
        if doc is not None and isinstance(doc.get("generation"), int):
            self.board.take_record(doc["run"], doc)

    def _on_status(self, sample: zenoh.Sample) -> None:
        doc = _decode(sample.payload.to_bytes())
        if doc is not None:
            self.board.take_status(doc)

    def _on_token(self, sample: zenoh.Sample) -> None:
        """A run's coordinator left: gone, unless its end status arrives within GRACE s or it comes
        back (a resume) before then."""
        run = str(sample.key_expr).split("/")[-2]
        if sample.kind != zenoh.SampleKind.DELETE:
            self._left.pop(run, None)
            return
        left = self._left[run] = object()

        def judge() -> None:
            if self._left.get(run) is left:
                del self._left[run]
                self.board.take_gone(run)

        threading.Timer(GRACE, judge).start()

    def _watch_workers(self) -> None:
        while not self._stop.is_set():
            try:
                workers = list_workers(self.session, self.namespace, timeout=1.0)
            except zenoh.ZError as exc:
                print(f"animat: dashboard: workers: {exc}", file=sys.stderr)
                workers = []
            self.board.take_workers(workers)
            for w in workers:
                if (
                    w.get("kind") == "robot"
                    and isinstance(w.get("robot"), str)
                    and w["robot"] not in self._links
                ):
                    self._follow_robot(w["robot"], str(w.get("arena", "") or ""))
            self._stop.wait(WORKERS_EVERY)

    def _follow_robot(self, robot: str, arena: str) -> None:
        """Subscribe to the robot's odometry and scan over zenoh (its worker's default topics)."""
        maze, start = arena_maze(arena)
        self.board.robot(robot, maze, start)
        link = RosLink(self.session, self.ros, robot, "animat_dashboard")

        def on_odom(data: bytes) -> None:
            try:
                pose = messages.pose_of(messages.decode(data, messages.ODOMETRY, link.name("odom")))
            except messages.MessageError:
                return
            self.board.take_pose(robot, pose.x, pose.y)

        def on_scan(data: bytes) -> None:
            try:
                scan = messages.decode(data, messages.LASER_SCAN, link.name("scan"))
                ranges, _ = messages.scan_readings(scan, SENSOR_ANGLES, MAX_RANGE, link.name("scan"))
            except messages.MessageError:
                return
            self.board.take_ranges(robot, ranges.tolist())

        link.subscribe({"odom": (messages.ODOMETRY, on_odom), "scan": (messages.LASER_SCAN, on_scan)})
        self._links[robot] = link

    # -- directories ------------------------------------------------------------------------------

    def _watch_directories(self) -> None:
        while not self._stop.wait(POLL):
            for watch in self.watches:
                try:
                    watch.poll(self.board)
                except (OSError, ValueError) as exc:  # a file being replaced: the next poll reads it
                    print(f"animat: dashboard: {watch.path}: {exc}", file=sys.stderr)
