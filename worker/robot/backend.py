"""The robot worker's backend: a ROS 2 robot reached over zenoh runs each candidate's trial.

Per candidate: reset the robot (``manual``: the operator puts it back and
presses Enter, or something puts on ``NS/robot/NAME/ready``; ``service:NAME``:
a std_srvs/srv/Empty call), then run :class:`worker.robot.trial.RobotTrial`
on the readings as they come: one control step per new range reading (a
LaserScan, or all five Range topics new since the last step).

Safety: a zero Twist at every trial's end, on every error, on a stop
(``NS/robot/NAME/stop``, SIGINT/SIGTERM) and at exit; range data or odometry
older than ``stale`` s (wall clock) during a trial stops the robot at once
and fails the trial with a one-line error, a retryable reply: the robot's
fault, not the candidate's, so the coordinator sends the candidate again (on
another worker when there is one) and never quarantines the robot for it.
After an operator stop the next reset waits for the operator whatever
``reset`` says.
"""

from __future__ import annotations

import contextlib
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import zenoh

from shared.fuzzy import FuzzyController
from shared.protocol import Request, arena_accepts, check_candidate, describe_arena
from shared.ros import messages
from shared.ros.messages import MessageError
from shared.sim import Robot
from worker.robot.link import ServiceError
from worker.robot.trial import Limits, RobotTrial
from worker.serve import Retryable

NODE = "animat_robot_worker"
SERVICE_TIMEOUT = 30.0
"""s to wait for the reset service's answer."""
WAIT_NOTICE = 5.0
"""s between "waiting for topic" notices (the first after 1 s)."""
CMD_TYPES = {"twist": messages.TWIST, "twist-stamped": messages.TWIST_STAMPED}
"""``--cmd-type``: the command message (Jazzy's diff_drive_controller takes TwistStamped only)."""
MIN_STALE = 0.5
"""s: the least ``--stale`` the worker sets itself."""
STALE_PERIODS = 3
"""The measured scan periods the default ``--stale`` covers."""
TF_WAIT = 2.0
"""s the worker waits at start for /tf_static to place the laser on the base."""
RATE_SAMPLES = 6
"""Readings timed at start to measure the scan rate (or 3 s, whichever comes first)."""
MATCH_WAIT = 3.0
"""s a trial waits for a subscriber on the command topic (DDS discovery takes a moment)."""
STILL = 1e-3
"""m (and rad): odometry that never moved farther while commands were sent has not moved."""
STILL_STEPS = 20
"""Commands sent (2 s at 10 Hz) after which a robot that has not moved is reported as such."""


def robot_key(namespace: str, robot: str, what: str) -> str:
    """``NS/robot/NAME/stop`` (stops the robot and its trial) or ``NS/robot/NAME/ready`` (reset done)."""
    return f"{namespace}/robot/{robot}/{what}"


@dataclass(frozen=True)
class RobotSetup:
    """How to reach one robot: its name (the ROS namespace), topics (relative to it), reset, limits."""

    robot: str
    mode: str = "bridge"
    domain: int | None = None
    scan: str = "scan"
    ranges: tuple[str, ...] = ()
    odom: str = "odom"
    cmd: str = "cmd_vel"
    cmd_type: str = "twist"
    base_frame: str = "base_link"
    bumper: str | None = None
    reset: str = "manual"
    stale: float | None = None
    """s; None: three periods of the scan rate measured at start, at least MIN_STALE."""
    beam_window: float = messages.BEAM_WINDOW_DEG
    """degrees either side of a sensor angle within which its beam is read."""
    laser_yaw: float | None = None
    """rad: the laser frame's yaw on the base; None: from ``tf_static``, else 0."""
    tf_static: str = "/tf_static"
    """tf2_msgs/msg/TFMessage topic of the robot's static transforms."""
    arena: str = ""
    """The arena the robot stands in (``shared.protocol.arena_of``); empty: any maze."""
    limits: Limits = Limits()

    def __post_init__(self) -> None:
        if self.cmd_type not in CMD_TYPES:
            raise ValueError(f"--cmd-type must be one of {', '.join(CMD_TYPES)}, got {self.cmd_type!r}")
        if not 0 < self.beam_window <= 180:
            raise ValueError(f"--beam-window must be in (0, 180] degrees, got {self.beam_window:g}")
        if self.ranges and len(self.ranges) != 5:
            raise ValueError(
                f"--ranges needs 5 topics (front,left45,left90,right45,right90), got {len(self.ranges)}"
            )
        if self.reset != "manual" and not (self.reset.startswith("service:") and len(self.reset) > 8):
            raise ValueError(f"--reset must be 'manual' or 'service:NAME', got {self.reset!r}")
        if self.stale is not None and not self.stale > 0:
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
        link,
        setup: RobotSetup,
        namespace: str,
        stop: threading.Event,
        say: Callable[[str], None] = lambda line: print(line, flush=True),
    ) -> None:
        """link: the robot side, a ``worker.robot.link.RosLink`` or ``worker.robot.dds.DdsLink``;
        session: the pool's zenoh session (stop and ready keys)."""
        self.setup, self.stop, self.say, self.link = setup, stop, say, link
        self._cmd_type = CMD_TYPES[setup.cmd_type]
        self._cmd = link.publisher(setup.cmd, self._cmd_type)
        self._commanding = threading.RLock()
        """Held to send a command: no trial's command goes out after a stop's zero (:meth:`halt`)."""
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
        self._arrivals: list[float] = []  # the first readings' arrival times (monotonic s): the scan rate
        self.laser_yaw = setup.laser_yaw or 0.0
        self._static: dict[str, object] = {}  # /tf_static's transforms by child frame
        self._tf_note = ""
        if not setup.ranges and setup.laser_yaw is None:
            try:
                link.subscribe({setup.tf_static: (messages.TF_MESSAGE, self._on_static)}, latched=True)
            except OSError as exc:  # --ros dds without tf2_msgs (the PyPI wheels have none)
                self._tf_note = f"{setup.tf_static} not read: {exc}"
        self.link.subscribe(
            {
                topic: (msgtype, lambda data, topic=topic: self._arrive(topic, data))
                for topic, msgtype in kinds
            }
        )
        self.stale = setup.stale if setup.stale is not None else MIN_STALE
        self._operator_stop = False
        self._hold = False
        self._ready = False
        self._stamp = 0.0  # robot time (s) of the latest reading used: the command's stamp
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

    # -- callbacks (zenoh's or rclpy's threads) -------------------------------------------------

    def _arrive(self, topic: str, data: bytes) -> None:
        with self._changed:
            slot = self._slots[topic]
            slot.data, slot.arrived, slot.count = data, time.monotonic(), slot.count + 1
            if topic == self._reading_topics[-1] and len(self._arrivals) < RATE_SAMPLES:
                self._arrivals.append(slot.arrived)
            self._changed.notify_all()

    def _on_static(self, data: bytes) -> None:
        try:
            msg = messages.decode(data, messages.TF_MESSAGE, self.link.name(self.setup.tf_static))
        except MessageError as exc:
            self.say(f"robot {self.setup.robot}: {exc}; ignored")
            return
        with self._changed:
            self._static.update({t.child_frame_id.lstrip("/"): t for t in msg.transforms})
            self._changed.notify_all()

    def _place_laser(self) -> str:
        """Set the laser's yaw from /tf_static (waiting up to TF_WAIT s) unless --laser-yaw gave it;
        the start line's words for where it came from."""
        s = self.setup
        if s.ranges:
            return ""
        if s.laser_yaw is not None:
            return f"; laser yaw {s.laser_yaw:+.3f} rad (--laser-yaw)"
        name = self.link.name(s.scan)
        frame = messages.decode(self._slots[s.scan].data, messages.LASER_SCAN, name).header.frame_id
        deadline = time.monotonic() + TF_WAIT
        with self._changed:
            while True:
                yaw = messages.mounting_yaw(list(self._static.values()), s.base_frame, frame)
                if yaw is not None or self._tf_note or time.monotonic() >= deadline or self.stop.is_set():
                    break
                self._changed.wait(0.1)
        if yaw is not None:
            self.laser_yaw = yaw
            return f"; laser yaw {yaw:+.3f} rad ({s.base_frame} -> {frame} on {self.link.name(s.tf_static)})"
        why = (
            self._tf_note
            or f"no {s.base_frame} -> {frame} on {self.link.name(s.tf_static)} within {TF_WAIT:g} s"
        )
        return f"; laser yaw 0 ({why}; --laser-yaw sets it)"

    def _on_stop(self, _sample: zenoh.Sample) -> None:
        with self._commanding:  # the trial sees the stop before it sends another command
            with self._changed:
                self._operator_stop = self._hold = True
                self._ready = False  # a ready sent before the stop does not answer it
                self._changed.notify_all()
            self.halt()
        self.say(f"robot {self.setup.robot}: stopped by the operator")

    def _on_ready(self, _sample: zenoh.Sample | None) -> None:
        with self._changed:
            self._ready = True  # kept until a reset takes it
            self._changed.notify_all()

    def _read_terminal(self) -> None:
        for _line in sys.stdin:
            self._on_ready(None)

    # -- safety -------------------------------------------------------------------------------

    def _command(self, v: float, w: float) -> object:
        if self._cmd_type == messages.TWIST:
            return messages.twist(v, w)
        return messages.twist_stamped(self._stamp, self.setup.base_frame, v, w)

    def halt(self) -> None:
        """Publish a zero command that is never dropped (safe from any thread)."""
        with self._commanding, contextlib.suppress(zenoh.ZError):  # closing: nothing more can be sent
            self._cmd(self._command(0.0, 0.0), final=True)

    def status(self) -> dict:
        """The info reply's robot fields (docs/protocol.md §6)."""
        return {
            "robot": self.setup.robot,
            "state": self.state,
            "trial_step": self.trial_step,
            "trial_max_steps": self.trial_max_steps,
            "arena": self.setup.arena,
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

    def _where(self, topic: str) -> str:
        return f"{self.link.name(topic)} ({self._types[topic]}, {self.link.where(topic, self._types[topic])})"

    def warm_up(self) -> None:
        """Load the inference kernels, wait until the robot is heard on its range and odometry topics
        (on a stop: return at once), check the scan covers every sensor and time its rate.

        MessageError (the robot stopped first) if the scan cannot serve the sensors.
        """
        FuzzyController(np.ones((1, 6), dtype=np.int64)).steer(np.ones(5))
        FuzzyController(np.ones((1, 6), dtype=np.int64)).strengths(np.ones(5))
        next_notice = time.monotonic() + 1.0  # a robot that is up answers within a second
        with self._changed:
            while self._missing() and not self.stop.is_set():
                now = time.monotonic()
                if now >= next_notice:
                    for topic in self._missing():
                        self.say(f"robot {self.setup.robot}: waiting for {self._where(topic)}")
                    next_notice = now + WAIT_NOTICE
                self._changed.wait(0.2)
            deadline = time.monotonic() + 3.0
            while (
                len(self._arrivals) < RATE_SAMPLES and time.monotonic() < deadline and not self.stop.is_set()
            ):
                self._changed.wait(0.1)
        if self.stop.is_set():
            return
        placed = self._place_laser()
        try:
            self._read(Robot())
        except MessageError:
            self.halt()
            raise
        rate = ""
        if len(self._arrivals) >= 2:
            period = float(np.median(np.diff(self._arrivals)))
            rate = f", readings at {1 / period:.1f} Hz" if period > 0 else ""
            if self.setup.stale is None:
                self.stale = max(MIN_STALE, STALE_PERIODS * period)
        how = (
            "--stale"
            if self.setup.stale is not None
            else f"--stale default: {STALE_PERIODS} periods, >= {MIN_STALE:g} s"
        )
        self.say(
            f"robot {self.setup.robot}: heard the robot{rate}; stale after {self.stale:.2f} s ({how})"
            f"{placed}; joining the pool"
        )
        if not self._cmd.matched():
            self.say(f"robot {self.setup.robot}: note: nothing subscribes to {self._where_cmd()} yet")

    def _where_cmd(self) -> str:
        s = self.setup
        return f"{self.link.name(s.cmd)} ({self._cmd_type}, {self.link.where(s.cmd, self._cmd_type)})"

    # -- one candidate ------------------------------------------------------------------------

    def evaluate(self, req: Request, abandon: Callable[[], bool] | None = None) -> list:
        """Per candidate a TrialResult (or the candidate's own error).

        ``abandon`` is not polled: a robot trial stops on the worker's stop event itself.
        Retryable, with the one-line reason, the robot stopped first, for everything that is the
        robot's doing: stale or malformed data, a failed reset, an operator stop, a base that does not
        move or that nothing on the command topic listens to, shutdown.
        """
        if self.stop.is_set():
            raise Retryable(f"robot worker for {self.setup.robot} is shutting down")
        if not arena_accepts(self.setup.arena, req.maze, req.start):
            start = req.start or req.maze.default_start
            raise ValueError(
                f"robot {self.setup.robot} stands in arena {describe_arena(self.setup.arena)}, "
                f"not in maze {req.maze.name} (start {start}): refused"
            )
        outcomes = []
        for i in range(len(req.rule_sets)):
            error = check_candidate(req, i)
            if error is not None:
                outcomes.append(error)
                continue
            try:
                self._reset(req)
                self._check_listened()
                outcomes.append(self._trial(req, i))
            except (TrialFailed, MessageError, ServiceError) as exc:
                # the robot's fault, not the candidate's: the coordinator sends the candidate again
                # (to this robot once it rests, or another), never to a simulator in its place
                self.halt()  # before anything else
                self.say(f"robot {self.setup.robot}: trial failed: {exc}")
                raise Retryable(f"robot {self.setup.robot}: {exc}") from None
            except Retryable as exc:
                self.halt()
                self.say(f"robot {self.setup.robot}: {exc}")
                raise
            finally:
                self.halt()
                self.state, self.trial_step = "idle", 0
        return outcomes

    def _check_listened(self) -> None:
        """Retryable, naming the topic and type, if no subscription of the command's type listens."""
        deadline = time.monotonic() + MATCH_WAIT
        while not self._cmd.matched():
            if time.monotonic() >= deadline or self.stop.is_set():
                raise Retryable(
                    f"nothing subscribes to {self._where_cmd()}: the base would not move "
                    "(is --cmd / --cmd-type what the base listens to?)"
                )
            time.sleep(0.1)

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
            self._ready = False

    def _reset(self, req: Request) -> None:
        self.state = "resetting"
        self.halt()
        with self._changed:
            self._operator_stop = False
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
        stale = self.stale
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

    def _paired_odometry(self, t: float, arrived: float, used: float | None) -> messages.Pose:
        """The odometry that goes with the reading of stamp ``t`` (s) that arrived at ``arrived``: the
        latest one stamped at ``t`` or later, or (clocks apart) one that arrived after the reading and
        is newer than the last one used. Waits for it up to ``stale``; TrialFailed beyond."""
        topic = self.setup.odom
        name = self.link.name(topic)
        give_up = time.monotonic() + self.stale
        with self._changed:
            while True:
                slot = self._slots[topic]
                pose = messages.pose_of(messages.decode(slot.data, messages.ODOMETRY, name))
                if pose.t >= t or (slot.arrived > arrived and (used is None or pose.t > used)):
                    return pose
                if self._operator_stop:
                    raise TrialFailed("stopped by the operator")
                if self.stop.is_set():
                    raise Retryable(f"robot worker for {self.setup.robot} is shutting down")
                now = time.monotonic()
                if now >= give_up:
                    raise TrialFailed(
                        f"odometry {name} is stale (none at or after the reading of {t:.3f} s "
                        f"within --stale {self.stale:g} s)"
                    )
                self._changed.wait(min(0.05, give_up - now))

    def _read(self, robot) -> tuple[np.ndarray, float, float]:
        """Decode the latest range readings: (five distances m, nearest range m, stamp s)."""
        s = self.setup
        if s.ranges:
            msgs = [messages.decode(self._slots[t].data, messages.RANGE, self.link.name(t)) for t in s.ranges]
            distances = np.array([messages.range_distance(m, robot.max_range) for m in msgs])
            return (
                distances,
                float(distances.min()),
                max(messages.stamp_seconds(m.header.stamp) for m in msgs),
            )
        name = self.link.name(s.scan)
        scan = messages.decode(self._slots[s.scan].data, messages.LASER_SCAN, name)
        distances, nearest = messages.scan_readings(
            scan, robot.sensor_angles, robot.max_range, name, math.radians(s.beam_window), self.laser_yaw
        )
        return distances, nearest, messages.stamp_seconds(scan.header.stamp)

    def _bumper(self) -> bool:
        s = self.setup
        if not s.bumper or self._slots[s.bumper].data is None:
            return False
        return bool(messages.decode(self._slots[s.bumper].data, messages.BOOL, self.link.name(s.bumper)).data)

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
            req.credit,
        )
        self.state, self.trial_step, self.trial_max_steps = "running", 0, req.max_steps
        started = time.monotonic()
        with self._changed:
            since = {t: self._slots[t].count for t in self._reading_topics}
        # The first step reads nothing older than the newest reading heard once the reset was done: a
        # reading from before the reset that is delivered late (after the service's answer) is passed over.
        floor = self._read(req.robot)[2]
        last, used, used_odom = time.monotonic(), None, None
        first_pose = None
        moved = 0.0
        self.control_times = []
        while True:
            with self._changed:
                self._next_reading(since, last)
                since = {t: self._slots[t].count for t in self._reading_topics}
                arrived = max(self._slots[t].arrived for t in self._reading_topics)
            distances, nearest, t = self._read(req.robot)
            if (used is not None and t <= used) or t < floor:
                continue  # the same reading again (a robot may repeat its last one), or one from before
            pose = self._paired_odometry(t, arrived, used_odom)
            last, used, used_odom = time.monotonic(), t, pose.t
            first_pose = first_pose or pose
            turned = abs(math.remainder(pose.yaw - first_pose.yaw, math.tau))
            moved = max(moved, math.hypot(pose.x - first_pose.x, pose.y - first_pose.y), turned)
            out = trial.step(distances, nearest, t, pose, self._bumper())
            if out is None:
                break
            if trial.steps > STILL_STEPS and moved < STILL:
                raise TrialFailed(
                    f"odometry {self.link.name(self.setup.odom)} has not moved in {STILL_STEPS} steps while "
                    f"{self._where_cmd()} was commanded: the base does not obey it "
                    "(wrong --cmd or --cmd-type?)"
                )
            with self._commanding:
                if self._operator_stop or self.stop.is_set():
                    continue  # stopped since the reading: the next wait says so; the robot got its zero
                self._stamp = t
                self._cmd(self._command(*out))
            self.control_times.append(time.monotonic() - arrived)
            self.trial_step = trial.steps
        self.halt()
        result = trial.result(time.monotonic() - started)
        self.say(f"robot {self.setup.robot}: {result.summary(req.robot)}, {result.wall_time:.1f} s wall")
        return result
