"""The ROS 2 messages a robot worker speaks, as CDR bytes, through rosbags' Jazzy typestore.

rosbags carries the real message definitions and their RIHS01 type hashes, so
nothing here packs bytes by hand. The Jazzy store holds messages, not
services: std_srvs/srv/Empty (the reset service: Stage's ``reset_positions``,
Gazebo's ``reset_world``) is registered here as its request, response and
event messages plus the service description rosidl hashes (fields
``request_message``, ``response_message``, ``event_message``). An empty
struct travels as one uint8.

Units follow REP-103: metres, radians, x forward, angles counter-clockwise.
Stamps are (sec, nanosec) pairs; :func:`stamp_seconds` turns them into s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import Stores, get_typestore

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
LASER_SCAN = "sensor_msgs/msg/LaserScan"
RANGE = "sensor_msgs/msg/Range"
ODOMETRY = "nav_msgs/msg/Odometry"
BOOL = "std_msgs/msg/Bool"
CLOCK = "rosgraph_msgs/msg/Clock"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
EMPTY_SERVICE = "std_srvs/srv/Empty"
EMPTY_REQUEST = "std_srvs/srv/Empty_Request"
EMPTY_RESPONSE = "std_srvs/srv/Empty_Response"

STORE = get_typestore(Stores.ROS2_JAZZY)
_NAME, _SEQUENCE = Nodetype.NAME, Nodetype.SEQUENCE
_EVENT_INFO = "service_msgs/msg/ServiceEventInfo"
# rosidl reads a .msg ``char`` as uint8 (ROS's own share/service_msgs/msg/ServiceEventInfo.json gives
# client_gid field type 51, uint8[16]); rosbags keeps it as ``char`` (type 13), so every service hash
# it computes differs from ROS's (std_srvs/srv/Empty: RIHS01_e2b65dd8… instead of RIHS01_5888399d…).
# Same bytes on the wire; only the hash changes. tests/test_ros_graph.py checks every hash against ROS.
STORE.fielddefs[_EVENT_INFO] = (
    STORE.fielddefs[_EVENT_INFO][0],
    [
        (name, (Nodetype.ARRAY, ((Nodetype.BASE, ("uint8", 0)), 16)))
        if name == "client_gid"
        else (name, desc)
        for name, desc in STORE.fielddefs[_EVENT_INFO][1]
    ],
)
STORE.register(
    {
        EMPTY_REQUEST: ([], []),
        EMPTY_RESPONSE: ([], []),
        "std_srvs/srv/Empty_Event": (
            [],
            [
                ("info", (_NAME, "service_msgs/msg/ServiceEventInfo")),
                ("request", (_SEQUENCE, ((_NAME, EMPTY_REQUEST), 1))),
                ("response", (_SEQUENCE, ((_NAME, EMPTY_RESPONSE), 1))),
            ],
        ),
        EMPTY_SERVICE: (
            [],
            [
                ("request_message", (_NAME, EMPTY_REQUEST)),
                ("response_message", (_NAME, EMPTY_RESPONSE)),
                ("event_message", (_NAME, "std_srvs/srv/Empty_Event")),
            ],
        ),
    }
)
_T = STORE.types


class MessageError(ValueError):
    """Bytes that are not the CDR of the expected message; the text names the topic."""


def type_hash(msgtype: str) -> str:
    """The RIHS01 type hash rmw_zenoh puts in its key expressions, e.g. ``RIHS01_9c45…``."""
    return STORE.hash_rihs01(msgtype)


def encode(msg: object, msgtype: str) -> bytes:
    """CDR (little-endian, with its 4-byte encapsulation header) of a typestore message."""
    return bytes(STORE.serialize_cdr(msg, msgtype))


def decode(data: bytes, msgtype: str, topic: str) -> object:
    """The message in ``data``; :class:`MessageError` names ``topic`` if the bytes are not one."""
    try:
        return STORE.deserialize_cdr(data, msgtype)
    except Exception as exc:  # rosbags raises struct.error, IndexError, ... on garbage
        raise MessageError(
            f"topic {topic}: {len(data)} bytes are not a {msgtype} in CDR ({type(exc).__name__})"
        ) from None


# -- stamps and angles ------------------------------------------------------------------------


def stamp(seconds: float) -> object:
    """builtin_interfaces/msg/Time of ``seconds`` >= 0, rounded to the nanosecond."""
    ns = round(seconds * 1e9)
    return _T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def stamp_seconds(t: object) -> float:
    """A builtin_interfaces/msg/Time in s."""
    return t.sec + t.nanosec * 1e-9


def yaw_of(q: object) -> float:
    """Heading (rad, counter-clockwise about z) of a geometry_msgs/msg/Quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _header(seconds: float, frame_id: str) -> object:
    return _T["std_msgs/msg/Header"](stamp=stamp(seconds), frame_id=frame_id)


# -- messages ---------------------------------------------------------------------------------


def twist(linear_x: float, angular_z: float) -> object:
    """geometry_msgs/msg/Twist: forward speed m/s, turn rate rad/s (counter-clockwise +)."""
    v3 = _T["geometry_msgs/msg/Vector3"]
    return _T[TWIST](linear=v3(x=float(linear_x), y=0.0, z=0.0), angular=v3(x=0.0, y=0.0, z=float(angular_z)))


def twist_stamped(seconds: float, frame_id: str, linear_x: float, angular_z: float) -> object:
    """geometry_msgs/msg/TwistStamped of :func:`twist`, stamped ``seconds`` (robot clock) in ``frame_id``."""
    return _T[TWIST_STAMPED](header=_header(max(seconds, 0.0), frame_id), twist=twist(linear_x, angular_z))


def laser_scan(
    seconds: float,
    ranges: np.ndarray,
    range_min: float,
    range_max: float,
    frame_id: str = "base_scan",
    angle_min: float = 0.0,
) -> object:
    """sensor_msgs/msg/LaserScan of N beams evenly over 360° counter-clockwise from ``angle_min`` (rad,
    in the laser's frame: beam 0 straight ahead of the laser at 0)."""
    ranges = np.asarray(ranges, dtype=np.float32)
    inc = 2 * math.pi / len(ranges)
    return _T[LASER_SCAN](
        header=_header(seconds, frame_id),
        angle_min=float(angle_min),
        angle_max=float(angle_min + inc * (len(ranges) - 1)),
        angle_increment=float(inc),
        time_increment=0.0,
        scan_time=0.0,
        range_min=float(range_min),
        range_max=float(range_max),
        ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )


def range_reading(
    seconds: float, distance: float, range_min: float, range_max: float, frame_id: str
) -> object:
    """sensor_msgs/msg/Range of one ultrasound-style sensor."""
    return _T[RANGE](
        header=_header(seconds, frame_id),
        radiation_type=0,
        field_of_view=0.1,
        min_range=float(range_min),
        max_range=float(range_max),
        range=float(distance),
        variance=0.0,
    )


def odometry(seconds: float, x: float, y: float, yaw: float, v: float = 0.0, omega: float = 0.0) -> object:
    """nav_msgs/msg/Odometry: pose (m, rad) in frame ``odom``, twist (m/s, rad/s) of ``base_footprint``."""
    g = "geometry_msgs/msg/"
    half = 0.5 * yaw
    pose = _T[g + "Pose"](
        position=_T[g + "Point"](x=float(x), y=float(y), z=0.0),
        orientation=_T[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
    )
    return _T[ODOMETRY](
        header=_header(seconds, "odom"),
        child_frame_id="base_footprint",
        pose=_T[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=_T[g + "TwistWithCovariance"](twist=twist(v, omega), covariance=np.zeros(36)),
    )


def static_transform(parent: str, child: str, x: float, y: float, yaw: float) -> object:
    """tf2_msgs/msg/TFMessage of one planar transform ``parent`` -> ``child`` (m, rad), as /tf_static
    carries a sensor's mounting on the base."""
    g = "geometry_msgs/msg/"
    half = 0.5 * yaw
    transform = _T[g + "TransformStamped"](
        header=_header(0.0, parent),
        child_frame_id=child,
        transform=_T[g + "Transform"](
            translation=_T[g + "Vector3"](x=float(x), y=float(y), z=0.0),
            rotation=_T[g + "Quaternion"](x=0.0, y=0.0, z=math.sin(half), w=math.cos(half)),
        ),
    )
    return _T[TF_MESSAGE](transforms=[transform])


def mounting_yaw(transforms: list, base_frame: str, frame: str) -> float | None:
    """The yaw (rad) of ``frame`` on ``base_frame`` from /tf_static's geometry_msgs/msg/TransformStamped
    (any number of static links between them; leading ``/`` ignored), or None if they do not connect."""
    parent = {t.child_frame_id.lstrip("/"): t for t in transforms}
    base, at, yaw = base_frame.lstrip("/"), frame.lstrip("/"), 0.0
    for _ in range(len(parent) + 1):
        if at == base:
            return math.remainder(yaw, 2.0 * math.pi)
        link = parent.get(at)
        if link is None:
            return None
        yaw += yaw_of(link.transform.rotation)
        at = link.header.frame_id.lstrip("/")
    return None  # a loop


def boolean(value: bool) -> object:
    """std_msgs/msg/Bool (a bumper)."""
    return _T[BOOL](data=bool(value))


def clock(seconds: float) -> object:
    """rosgraph_msgs/msg/Clock: the simulator's time."""
    return _T[CLOCK](clock=stamp(seconds))


def empty_request() -> object:
    return _T[EMPTY_REQUEST]()


def empty_response() -> object:
    return _T[EMPTY_RESPONSE]()


# -- what the worker reads ---------------------------------------------------------------------


@dataclass(frozen=True)
class Pose:
    """A planar pose from Odometry: x, y in m, yaw in rad, at robot time ``t`` s."""

    t: float
    x: float
    y: float
    yaw: float


def pose_of(odom: object) -> Pose:
    """The planar pose of a nav_msgs/msg/Odometry."""
    p = odom.pose.pose
    return Pose(stamp_seconds(odom.header.stamp), p.position.x, p.position.y, yaw_of(p.orientation))


BEAM_WINDOW_DEG = 3.0
"""Default half-width (degrees) of the window of beams around each sensor angle (``--beam-window``)."""


def scan_readings(
    scan: object,
    angles: tuple[float, ...],
    max_range: float,
    topic: str,
    window: float = math.radians(BEAM_WINDOW_DEG),
    laser_yaw: float = 0.0,
) -> tuple[np.ndarray, float]:
    """(distances (m) at ``angles``, nearest range (m)) of a sensor_msgs/msg/LaserScan.

    As sensor_msgs/msg/LaserScan defines them, a beam outside [range_min,
    range_max], NaN or ±inf has no valid return and is discarded (TurtleBot3's
    LDS-01 sends 0.0 for no echo). Each sensor angle (rad, REP-103, in the
    base frame) reads the valid beam nearest it in angle within ±``window``
    rad, else ``max_range`` (nothing seen); nearest is the smallest valid beam
    of the whole scan, else ``max_range``. Beam i points at angle_min + i ·
    angle_increment (negative for a clockwise scanner) in the laser's frame,
    which is rotated ``laser_yaw`` rad from the base. MessageError, naming
    ``topic``, for a scan with no beams, a ranges length its angles disagree
    with, or one that has no beam within the window of a sensor angle.
    """
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    n, inc = len(ranges), float(scan.angle_increment)
    if n == 0 or not math.isfinite(inc) or inc == 0.0:
        raise MessageError(f"topic {topic}: LaserScan with {n} beams and angle_increment {inc:g}")
    expected = (scan.angle_max - scan.angle_min) / inc + 1.0
    if not abs(expected - n) <= 1.0 + 1e-6:
        raise MessageError(
            f"topic {topic}: LaserScan has {n} ranges but its angles "
            f"({scan.angle_min:g}..{scan.angle_max:g} rad by {inc:g}) give {expected:.0f}"
        )
    lo_r, hi_r = scan.range_min, scan.range_max
    base = scan.angle_min + laser_yaw  # beam 0's direction on the base
    reach = int(window / abs(inc)) + 1
    turn = 2.0 * math.pi
    full = n * abs(inc) >= turn - 1e-6
    values = ranges.tolist()
    distances = np.empty(len(angles))
    for s, a in enumerate(angles):  # a few candidate beams around each sensor, not the whole scan
        ahead = (a - base) % turn if inc > 0 else -((base - a) % turn)  # rad from beam 0, scan's way
        centre = round(ahead / inc)
        starts = (centre,) if full else (centre, centre - round(turn / abs(inc)))
        covered, best, reading = False, math.inf, max_range
        for c in starts:
            for j in range(c - reach, c + reach + 1):
                k = j % n if full else j
                if not 0 <= k < n:
                    continue
                off = abs(math.remainder(base + inc * k - a, turn))
                if off > window:
                    continue
                covered = True
                r = values[k]
                if off < best and lo_r <= r <= hi_r:  # NaN and ±inf fail the comparison
                    best, reading = off, r
        if not covered:
            lo, hi = sorted(math.degrees(e) for e in (base, base + inc * (n - 1)))
            raise MessageError(
                f"topic {topic}: the scan spans {lo:+.1f}°..{hi:+.1f}° of the base "
                f"(laser yaw {math.degrees(laser_yaw):+.1f}°): no beam within ±{math.degrees(window):g}° "
                f"of the sensor at {math.degrees(a):+.1f}°"
            )
        distances[s] = min(reading, max_range)
    valid = (ranges >= lo_r) & (ranges <= hi_r)  # NaN compares False; ±inf lie outside
    nearest = float(min(ranges[valid].min(), max_range)) if valid.any() else float(max_range)
    return distances, nearest


def range_distance(reading: object, max_range: float) -> float:
    """The distance (m) of one sensor_msgs/msg/Range: a reading within [min_range, max_range];
    -inf (REP-117: an object too close to measure) reads min_range; NaN, +inf or any other
    reading outside the range has no valid return and reads ``max_range`` (nothing seen)."""
    r = float(reading.range)
    if r == -math.inf:
        return min(float(reading.min_range), max_range)
    if math.isfinite(r) and reading.min_range <= r <= reading.max_range:
        return min(r, max_range)
    return float(max_range)
