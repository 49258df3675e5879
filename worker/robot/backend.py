"""The robot worker's backend: a ROS 2 robot reached over zenoh runs each candidate's trial.

Per candidate: reset the robot (``manual``: the operator puts it back and
presses Enter, or something puts on ``NS/robot/NAME/ready``; ``service:NAME``:
a std_srvs/srv/Empty call), then run :class:`worker.robot.trial.RobotTrial`
on the readings as they come: one control step per new range reading (a
LaserScan, or all five Range topics new since the last step).

Safety: a zero Twist at every trial's end, on every error, on a stop
(``NS/robot/NAME/stop``, SIGINT/SIGTERM) and at exit; range data or odometry
older than ``stale`` s (wall clock) during a trial stops the robot at once
and fails the trial with a one-line error (a per-candidate error: the
coordinator retries the candidate, on another worker when there is one).
After an operator stop the next reset waits for the operator whatever
``reset`` says.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from shared.fuzzy import FuzzyController
from shared.protocol import Request, check_candidate
from shared.ros import messages
from shared.ros.messages import MessageError
from worker.robot.link import RosLink, ServiceError
from worker.robot.trial import Limits, RobotTrial
from worker.serve import Retryable

NODE = "animat_robot_worker"
SERVICE_TIMEOUT = 30.0
"""s to wait for the reset service's answer."""
WAIT_NOTICE = 5.0
"""s between "waiting for topic" notices (the first after 1 s)."""


def robot_key(namespace: str, robot: str, what: str) -> str:
    """``NS/robot/NAME/stop`` (stops the robot and its trial) or ``NS/robot/NAME/ready`` (reset done)."""
    return f"{namespace}/robot/{robot}/{what}"


@dataclass(frozen=True)
class RobotSetup:
    """How to reach one robot: its name (the ROS namespace), topics (relative to it), reset, limits."""

    robot: str
    mode: str = "bridge"
    domain: int = 0
    scan: str = "scan"
    ranges: tuple[str, ...] = ()
    odom: str = "odom"
    cmd: str = "cmd_vel"
    bumper: str | None = None
    reset: str = "manual"
    stale: float = 0.5
    limits: Limits = Limits()

    def __post_init__(self) -> None:
        if self.ranges and len(self.ranges) != 5:
            raise ValueError(
                f"--ranges needs 5 topics (front,left45,left90,right45,right90), got {len(self.ranges)}"
            )
        if self.reset != "manual" and not (self.reset.startswith("service:") and len(self.reset) > 8):
            raise ValueError(f"--reset must be 'manual' or 'service:NAME', got {self.reset!r}")
        if not self.stale > 0:
            raise ValueError(f"--stale must be positive, got {self.stale}")


class _Slot:
    """The latest sample of one topic: its bytes, when it arrived (monotonic s) and how many so far."""

    __slots__ = ("data", "arrived", "count")

    def __init__(self) -> None:
        self.data: bytes | None = None
        self.arrived = 0.0
        self.count = 0


class TrialFailed(Exception):
    """The trial cannot go on (stale data, bad message, stop); the text is the one-line error."""


class RobotBackend:
    """Trials on one robot, one candidate at a time; kind ``robot``."""

    kind = "robot"

    def __init__(
        self,
        session: zenoh.Session,
        setup: RobotSetup,
        namespace: str,
        stop: threading.Event,
        say: Callable[[str], None] = lambda line: print(line, flush=True),
    ) -> None:
        self.setup, self.stop, self.say = setup, stop, say
        self.link = RosLink(session, setup.mode, setup.robot, NODE, setup.domain)
        self._twist = self.link.publisher(setup.cmd, messages.TWIST)
        self._changed = threading.Condition()
        self._slots: dict[str, _Slot] = {}
        readings = setup.ranges or (setup.scan,)
        self._reading_topics = readings
        kinds = [(t, messages.RANGE if setup.ranges else messages.LASER_SCAN) for t in readings]
        kinds.append((setup.odom, messages.ODOMETRY))
        if setup.bumper:
            kinds.append((setup.bumper, messages.BOOL))
        self._types = dict(kinds)
        for topic, _ in kinds:
            self._slots[topic] = _Slot()
        self.link.subscribe(
            {
                topic: (msgtype, lambda data, topic=topic: self._arrive(topic, data))
                for topic, msgtype in kinds
            }
        )
        self._operator_stop = False
        self._hold = False
        self._ready = False
        self._subs = [
            session.declare_subscriber(robot_key(namespace, setup.robot, "stop"), self._on_stop),
            session.declare_subscriber(robot_key(namespace, setup.robot, "ready"), self._on_ready),
        ]
        self._ready_key = robot_key(namespace, setup.robot, "ready")
        self._reset_call = (
            self.link.client(setup.reset.split(":", 1)[1]) if setup.reset.startswith("service:") else None
        )
        self.state = "idle"
        self.control_times: list[float] = []
        """s from each reading's arrival to its command's publication, in the last trial."""
        self.trial_step = 0
        self.trial_max_steps = 0
        if sys.stdin is not None and sys.stdin.isatty():
            threading.Thread(target=self._read_terminal, daemon=True).start()

    # -- zenoh callbacks ----------------------------------------------------------------------

    def _arrive(self, topic: str, data: bytes) -> None:
        with self._changed:
            slot = self._slots[topic]
            slot.data, slot.arrived, slot.count = data, time.monotonic(), slot.count + 1
            self._changed.notify_all()

    def _on_stop(self, _sample: zenoh.Sample) -> None:
        self.halt()
        with self._changed:
            self._operator_stop = self._hold = True
            self._changed.notify_all()
        self.say(f"robot {self.setup.robot}: stopped by the operator")

    def _on_ready(self, _sample: zenoh.Sample) -> None:
        with self._changed:
            self._ready = True
            self._changed.notify_all()

    def _read_terminal(self) -> None:
        for _line in sys.stdin:
            self._on_ready(None)

    # -- safety -------------------------------------------------------------------------------

    def halt(self) -> None:
        """Publish a zero Twist (safe from any thread)."""
        with contextlib.suppress(zenoh.ZError):  # the session is closing: nothing more can be sent
            self._twist(messages.twist(0.0, 0.0))

    def status(self) -> dict:
        """The info reply's robot fields (docs/protocol.md §6)."""
        return {
            "robot": self.setup.robot,
            "state": self.state,
            "trial_step": self.trial_step,
            "trial_max_steps": self.trial_max_steps,
        }

    def close(self) -> None:
        self.halt()
        for sub in self._subs:
            sub.undeclare()
        self.link.close()

    # -- joining ------------------------------------------------------------------------------

    def _missing(self) -> list[str]:
        wanted = [*self._reading_topics, self.setup.odom]
        return [t for t in wanted if self._slots[t].count == 0]

    def warm_up(self) -> None:
        """Load the inference kernels, then wait until the robot is heard on its range and odometry
        topics (on a stop: return at once)."""
        FuzzyController(np.ones((1, 6), dtype=np.int64)).steer(np.ones(5))
        FuzzyController(np.ones((1, 6), dtype=np.int64)).strengths(np.ones(5))
        next_notice = time.monotonic() + 1.0  # a robot that is up answers within a second
        with self._changed:
            while self._missing() and not self.stop.is_set():
                now = time.monotonic()
                if now >= next_notice:
                    for topic in self._missing():
                        self.say(
                            f"robot {self.setup.robot}: waiting for {self.link.name(topic)} "
                            f"({self._types[topic]}, zenoh key {self.link.key(topic, self._types[topic])})"
                        )
                    next_notice = now + WAIT_NOTICE
                self._changed.wait(0.2)
        if not self.stop.is_set():
            self.say(f"robot {self.setup.robot}: heard the robot; joining the pool")

    # -- one candidate ------------------------------------------------------------------------

    def evaluate(self, req: Request, abandon: Callable[[], bool] | None = None) -> list:
        """Per candidate a TrialResult, or the trial's one-line error.

        ``abandon`` is not polled: a robot trial stops on the worker's stop event itself.
        """
        if self.stop.is_set():
            raise Retryable(f"robot worker for {self.setup.robot} is shutting down")
        outcomes = []
        for i in range(len(req.rule_sets)):
            error = check_candidate(req, i)
            if error is not None:
                outcomes.append(error)
                continue
            try:
                self._reset(req)
                outcomes.append(self._trial(req, i))
            except (TrialFailed, MessageError, ServiceError) as exc:
                self.halt()  # before anything else
                self.say(f"robot {self.setup.robot}: trial failed: {exc}")
                outcomes.append(f"robot {self.setup.robot}: {exc}")
            finally:
                self.halt()
                self.state, self.trial_step = "idle", 0
        return outcomes

    def _wait_ready(self, where: str) -> None:
        self.say(
            f"robot {self.setup.robot}: put the robot at {where} and press Enter "
            f"(or put on {self._ready_key}, e.g. animat robot-ready {self.setup.robot})"
        )
        with self._changed:
            while not self._ready:
                if self.stop.is_set():
                    raise Retryable(f"robot worker for {self.setup.robot} is shutting down")
                self._changed.wait(0.2)

    def _reset(self, req: Request) -> None:
        self.state = "resetting"
        self.halt()
        with self._changed:
            self._ready = self._operator_stop = False
        start = req.start or req.maze.default_start
        where = f"{req.maze.name}/{start} {req.maze.start_pose(req.start)}"
        if self._reset_call is None or self._hold:
            self._wait_ready(where)
        if self._reset_call is not None:
            self._reset_call(SERVICE_TIMEOUT)
        self._hold = False

    def _fresh(self, since: dict[str, int]) -> bool:
        return all(self._slots[t].count > since[t] for t in self._reading_topics)

    def _next_reading(self, since: dict[str, int], last: float) -> None:
        """Wait (holding the condition) for every range topic to be new since ``since``; TrialFailed
        if the range data or odometry goes stale, on an operator stop or on shutdown."""
        stale = self.setup.stale
        while True:
            if self._operator_stop:
                raise TrialFailed("stopped by the operator")
            if self.stop.is_set():
                raise Retryable(f"robot worker for {self.setup.robot} is shutting down")
            now = time.monotonic()
            odom = self._slots[self.setup.odom]
            if now - odom.arrived > stale:
                raise TrialFailed(
                    f"odometry {self.link.name(self.setup.odom)} is stale "
                    f"(nothing for {now - odom.arrived:.2f} s > --stale {stale:g} s)"
                )
            if self._fresh(since):
                return
            if now - last > stale:
                topic = next(t for t in self._reading_topics if self._slots[t].count <= since[t])
                raise TrialFailed(
                    f"range data {self.link.name(topic)} is stale "
                    f"(no new reading for {now - last:.2f} s > --stale {stale:g} s)"
                )
            deadline = min(last, odom.arrived) + stale  # the first moment something is stale
            self._changed.wait(min(0.05, max(deadline - now, 0.0) + 1e-3))

    def _read(self, req: Request) -> tuple:
        """Decode the latest readings: (five distances, nearest range, stamp s, pose, bumper)."""
        s, robot = self.setup, req.robot
        if s.ranges:
            msgs = [messages.decode(self._slots[t].data, messages.RANGE, self.link.name(t)) for t in s.ranges]
            distances = messages.clamp_ranges(
                [m.range for m in msgs],
                min(m.min_range for m in msgs),
                min(m.max_range for m in msgs),
                robot.max_range,
            )
            nearest = float(distances.min())
            t = max(messages.stamp_seconds(m.header.stamp) for m in msgs)
        else:
            scan = messages.decode(self._slots[s.scan].data, messages.LASER_SCAN, self.link.name(s.scan))
            distances = messages.beams(scan, robot.sensor_angles, robot.max_range)
            nearest = messages.nearest(scan, robot.max_range)
            t = messages.stamp_seconds(scan.header.stamp)
        odom = messages.decode(self._slots[s.odom].data, messages.ODOMETRY, self.link.name(s.odom))
        bumper = False
        if s.bumper and self._slots[s.bumper].data is not None:
            bumper = messages.decode(self._slots[s.bumper].data, messages.BOOL, self.link.name(s.bumper)).data
        return distances, nearest, t, messages.pose_of(odom), bool(bumper)

    def _trial(self, req: Request, index: int):
        trial = RobotTrial(
            req.rule_sets[index],
            req.maze.start_pose(req.start),
            req.robot,
            req.fuzzy,
            req.max_steps,
            self.setup.limits,
            int(req.seeds[index]),
            req.blame_window,
        )
        self.state, self.trial_step, self.trial_max_steps = "running", 0, req.max_steps
        started = time.monotonic()
        with self._changed:
            since = {t: self._slots[t].count for t in self._reading_topics}
        last, used = time.monotonic(), None
        self.control_times = []
        while True:
            with self._changed:
                self._next_reading(since, last)
                since = {t: self._slots[t].count for t in self._reading_topics}
                arrived = max(self._slots[t].arrived for t in self._reading_topics)
            reading = self._read(req)
            if used is not None and reading[2] <= used:
                continue  # the same reading again (a robot may repeat its last one): not a new step
            last, used = time.monotonic(), reading[2]
            out = trial.step(*reading)
            if out is None:
                break
            self._twist(messages.twist(*out))
            self.control_times.append(time.monotonic() - arrived)
            self.trial_step = trial.steps
        self.halt()
        result = trial.result(time.monotonic() - started)
        self.say(f"robot {self.setup.robot}: {result.summary(req.robot)}, {result.wall_time:.1f} s wall")
        return result
