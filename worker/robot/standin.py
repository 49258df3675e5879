"""``animat robot-sim``: a stand-in ROS 2 robot, the simulator behind a robot's topics.

It publishes, under the robot's namespace, ``scan`` (sensor_msgs/msg/LaserScan,
N beams over 360°, beam 0 straight ahead, range_max the robot's sensor range,
read where nothing is in range), ``odom`` (nav_msgs/msg/Odometry, frame ``odom``
= the start pose), ``bumper`` (std_msgs/msg/Bool: the body touches a wall or
obstacle; the base then stays put until a reset) and ``clock``
(rosgraph_msgs/msg/Clock, its own time); it obeys ``cmd_vel``
(geometry_msgs/msg/Twist) with the robot's kinematics (``shared.sim.drive``,
the kernel's exact arc step), and serves ``reset_positions``
(std_srvs/srv/Empty), which puts the robot back at its start.

Two clocks:
- ``rate`` X: one step of dt every dt / X s of wall time (X times real time);
  a cmd_vel older than 0.5 s of its clock stops the base, as robot bases do.
- ``lockstep``: one step per cmd_vel, so a trial through the whole chain is the
  simulator's trial (ranges travel as float32). While no command comes it
  repeats its last readings (same stamps) every 0.1 s, as a live robot keeps
  publishing.
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from shared.maze import Maze
from shared.ros import messages
from shared.sim import Robot, drive

NODE = "animat_robot_sim"
CMD_TIMEOUT = 0.5
"""s (robot clock): a base stops when its last cmd_vel is older than this."""
REPEAT = 0.1
"""s of wall time between repeats of the last readings while a lockstep robot waits for commands."""


def relative(
    origin: tuple[float, float, float], pose: tuple[float, float, float]
) -> tuple[float, float, float]:
    """``pose`` in the frame of ``origin`` (both x m, y m, heading rad)."""
    dx, dy = pose[0] - origin[0], pose[1] - origin[1]
    c, s = math.cos(origin[2]), math.sin(origin[2])
    dh = (pose[2] - origin[2] + math.pi) % (2 * math.pi) - math.pi
    return c * dx + s * dy, -s * dx + c * dy, dh


class StandIn:
    """The simulated robot and its topics; :meth:`run` until ``stop``."""

    def __init__(
        self,
        link,
        maze: Maze,
        start: str | None = None,
        rate: float | None = 1.0,
        rays: int = 360,
        robot: Robot | None = None,
        cmd_type: str = messages.TWIST,
        laser_yaw: float = 0.0,
    ) -> None:
        """link: a ``worker.robot.link.RosLink`` or ``worker.robot.dds.DdsLink`` in the robot's namespace;
        cmd_type: the one command message the base obeys (Twist, or TwistStamped as ros2_control's
        diff_drive_controller in Jazzy); laser_yaw: the laser's mounting yaw on the base (rad), published
        on /tf_static (base_link -> base_scan), its scan in that turned frame."""
        if rays < 1:
            raise ValueError(f"--scan-rays must be positive, got {rays}")
        if rate is not None and not rate > 0:
            raise ValueError(f"--rate must be positive, got {rate}")
        self.maze, self.robot, self.rate = maze, robot or Robot(), rate
        robot = self.robot
        self.origin = maze.start_pose(start)
        if maze.collides(self.origin[0], self.origin[1], robot.radius):
            raise ValueError(f"{maze.name}: start {self.origin} is within the robot radius of a wall")
        self.link = link
        self.angles = 2 * math.pi * np.arange(rays) / rays
        self._pub = {
            "clock": self.link.publisher("clock", messages.CLOCK),
            "bumper": self.link.publisher("bumper", messages.BOOL),
            "odom": self.link.publisher("odom", messages.ODOMETRY),
            "scan": self.link.publisher("scan", messages.LASER_SCAN, best_effort=True),
        }
        self.laser_yaw = laser_yaw
        if laser_yaw:
            tf = self.link.publisher("/tf_static", messages.TF_MESSAGE, latched=True)
            tf(messages.static_transform("base_link", "base_scan", 0.0, 0.0, laser_yaw))
        self._events: queue.Queue = queue.Queue()
        self.cmd_type = cmd_type
        self.link.subscribe(
            {"cmd_vel": (cmd_type, lambda data: self._events.put(("cmd", data)))}, reliable=True
        )
        self.link.service("reset_positions", self._request_reset)
        self.t = 0.0
        self.cmd = (0.0, 0.0, -math.inf)  # v m/s, ω rad/s, when (robot clock s)
        self.steps = 0
        self._put_back()

    def _put_back(self) -> None:
        self.pose = self.origin
        self.collided = False
        self.velocity = (0.0, 0.0)

    def _request_reset(self) -> None:
        done = threading.Event()
        self._events.put(("reset", done))
        done.wait(5.0)

    def step(self, v: float, omega: float) -> None:
        """dt s of motion at (v, ω), unless the body already touches a wall."""
        dt = self.robot.dt
        self.t += dt
        self.steps += 1
        if self.collided:
            self.velocity = (0.0, 0.0)
            return
        self.pose = drive(*self.pose, v, omega, dt)
        self.velocity = (v, omega)
        self.collided = self.maze.collides(self.pose[0], self.pose[1], self.robot.radius)

    def publish(self) -> None:
        """The robot's readings now: clock, bumper, odometry, then the scan (a worker steps on it).

        A beam that sees nothing within the sensor's range reads range_max, as the simulator's
        sensor does (a valid reading: the worker discards NaN, ±inf and readings out of range)."""
        t = self.t
        self._pub["clock"](messages.clock(t))
        self._pub["bumper"](messages.boolean(self.collided))
        self._pub["odom"](messages.odometry(t, *relative(self.origin, self.pose), *self.velocity))
        max_range = self.robot.max_range
        x, y, h = (np.full(len(self.angles), v) for v in self.pose)
        d = self.maze.sense(x, y, h + self.angles, (0.0,), max_range)[:, 0]
        scan = messages.laser_scan(t, np.minimum(d, max_range), 0.0, max_range, angle_min=-self.laser_yaw)
        self._pub["scan"](
            scan
        )  # beam i points i · 2π/N from the base's x axis: -yaw + i · 2π/N in the laser's

    def _handle(self, event: tuple, lockstep: bool) -> None:
        what, data = event
        if what == "reset":
            self._put_back()
            self.t += self.robot.dt  # its readings are newer than any from before the reset
            self.publish()
            data.set()
            return
        try:
            msg = messages.decode(data, self.cmd_type, self.link.name("cmd_vel"))
        except messages.MessageError as exc:
            print(f"animat robot-sim: {exc}; ignored", flush=True)
            return
        if self.cmd_type == messages.TWIST_STAMPED:
            msg = msg.twist
        self.cmd = (msg.linear.x, msg.angular.z, self.t)
        if lockstep:
            self.step(msg.linear.x, msg.angular.z)
            self.publish()

    def run(self, stop: threading.Event, ready: Callable[[], None] = lambda: None) -> None:
        """Publish and obey until ``stop``: at ``rate`` × real time, or one step per cmd_vel (rate None)."""
        self.publish()
        ready()
        lockstep = self.rate is None
        tick = None if lockstep else self.robot.dt / self.rate
        next_tick = last_publish = time.monotonic()
        while not stop.is_set():
            now = time.monotonic()
            if lockstep:
                if now - last_publish >= REPEAT:
                    self.publish()
                    last_publish = now
                timeout = REPEAT - (now - last_publish)
            else:
                if now >= next_tick:
                    v, omega, since = self.cmd
                    if self.t - since > CMD_TIMEOUT:
                        v = omega = 0.0
                    self.step(v, omega)
                    self.publish()
                    next_tick = max(next_tick + tick, now - 1.0)  # far behind: do not try to catch up
                    continue
                timeout = next_tick - now
            try:
                event = self._events.get(timeout=timeout)
            except queue.Empty:
                continue
            self._handle(event, lockstep)
            if lockstep:
                last_publish = time.monotonic()

    def close(self) -> None:
        self.link.close()
