"""Where ROS 2 topics and services live on zenoh, for zenoh-bridge-ros2dds and for rmw_zenoh.

bridge (zenoh-bridge-ros2dds): topic ``/r1/cmd_vel`` is key ``r1/cmd_vel``, a
service is a queryable on its name; payloads are the CDR bytes, nothing else.

rmw (rmw_zenoh, Jazzy and later), read from rmw_zenoh's source
(rmw_zenoh_cpp/src/detail/liveliness_utils.cpp, attachment_helpers.cpp,
type_support.cpp):

- data key ``<domain>/<topic without leading />/<pkg>::msg::dds_::<Type>_/RIHS01_<hash>``
  (``TopicInfo``'s ``topic_keyexpr_``);
- every sample and query carries an attachment serialized with zenoh's
  serializer: int64 sequence number (from 1, per publisher), int64 source
  timestamp (ns since the Unix epoch), then the 16-byte source GID as a
  sequence (its length 16, then the bytes) (``AttachmentData::serialize_to_zbytes``);
- the GID is the XXH3-128 hash of the entity's liveliness key, its low 64 bits
  then its high 64 bits, each little-endian (``Entity::Entity``);
- graph liveliness tokens
  ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<NN|MP|MS|SS|SC>/<enclave>/<namespace>/<node>``
  followed, for a publisher, subscription, service or client, by
  ``/<topic>/<type>/<type hash>/<qos>``, with every ``/`` inside a chunk written
  ``%``; the qos chunk ``REL:DUR:HIST,DEPTH:DEADLINE:LIFESPAN:LIVELINESS`` writes
  only the fields that differ from rmw_zenoh's own default (reliable, volatile,
  keep last 42, infinite durations), so the default profile (keep last 10) is
  ``::,10:,:,:,,`` and the sensor-data profile (best effort 2, keep last 5)
  ``2::,5:,:,:,,`` (``qos_to_keyexpr``; rmw_zenoh Jazzy 0.2.3 and later);
- publishers use congestion control DROP unless reliable and keep-all
  (``rmw_publisher_data.cpp``).

Pure string and byte work: the zenoh side is ``worker.robot.link``.
"""

from __future__ import annotations

import time

import xxhash
import zenoh
import zenoh.ext

from shared.ros.messages import type_hash

BRIDGE, RMW = "bridge", "rmw"
MODES = (BRIDGE, RMW)
ADMIN_SPACE = "@ros2_lv"
DEFAULT_QOS = "::,10:,:,:,,"
"""rmw_zenoh's qos chunk for rmw_qos_profile_default (reliable, volatile, keep last 10)."""
SENSOR_DATA_QOS = "2::,5:,:,:,,"
"""rmw_zenoh's qos chunk for rmw_qos_profile_sensor_data (best effort, volatile, keep last 5)."""
LATCHED_QOS = ":1:,1:,:,:,,"
"""rmw_zenoh's qos chunk for a latched topic such as /tf_static (reliable, transient local, keep last 1)."""
GID_SIZE = 16


def topic_name(namespace: str, topic: str) -> str:
    """The fully qualified ROS name: ``/ns/topic``, or ``topic`` itself if it starts with ``/``."""
    if topic.startswith("/"):
        return topic
    return f"/{namespace.strip('/')}/{topic}" if namespace.strip("/") else f"/{topic}"


def dds_type(msgtype: str) -> str:
    """rmw's type name: ``geometry_msgs/msg/Twist`` -> ``geometry_msgs::msg::dds_::Twist_``."""
    pkg, kind, name = msgtype.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def mangle(name: str) -> str:
    """A ROS name as one key chunk: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def data_key(mode: str, name: str, msgtype: str, domain: int = 0) -> str:
    """The zenoh key of topic or service ``name`` (fully qualified) of ``msgtype``."""
    bare = name.strip("/")
    if mode == BRIDGE:
        return bare
    return f"{domain}/{bare}/{dds_type(msgtype)}/{type_hash(msgtype)}"


def node_token(domain: int, zid: str, node_id: int, namespace: str, node: str, enclave: str = "/") -> str:
    """The liveliness key of a node (entity ``NN``)."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    return f"{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{node_id}/NN/{mangle(enclave)}/{mangle(ns)}/{node}"


def entity_token(
    kind: str,
    domain: int,
    zid: str,
    node_id: int,
    entity_id: int,
    namespace: str,
    node: str,
    name: str,
    msgtype: str,
    qos: str = DEFAULT_QOS,
    enclave: str = "/",
) -> str:
    """The liveliness key of a publisher ``MP``, subscription ``MS``, service ``SS`` or client ``SC``."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else "/"
    return (
        f"{ADMIN_SPACE}/{domain}/{zid}/{node_id}/{entity_id}/{kind}/{mangle(enclave)}/{mangle(ns)}/{node}"
        f"/{mangle(name)}/{dds_type(msgtype)}/{type_hash(msgtype)}/{qos}"
    )


def subscription_pattern(domain: int, name: str, msgtype: str) -> str:
    """A key expression matching every subscription token (``MS``) on topic ``name`` of ``msgtype``."""
    return f"{ADMIN_SPACE}/{domain}/*/*/*/MS/*/*/*/{mangle(name)}/{dds_type(msgtype)}/*/*"


def gid(token: str) -> bytes:
    """An entity's 16-byte GID: XXH3-128 of its liveliness key, low then high 64 bits, little-endian."""
    return xxhash.xxh3_128_intdigest(token.encode()).to_bytes(GID_SIZE, "little")


def attachment(sequence_number: int, source_gid: bytes, timestamp_ns: int | None = None) -> bytes:
    """The per-sample (and per-query) attachment rmw_zenoh sends."""
    if timestamp_ns is None:
        timestamp_ns = time.time_ns()
    payload = (zenoh.ext.Int64(sequence_number), zenoh.ext.Int64(timestamp_ns), bytes(source_gid))
    return zenoh.ext.z_serialize(payload).to_bytes()


def read_attachment(data: bytes) -> tuple[int, int, bytes]:
    """(sequence number, source timestamp ns, source GID) of an rmw_zenoh attachment."""
    seq, ts, source = zenoh.ext.z_deserialize(
        tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes], zenoh.ZBytes(data)
    )
    return int(seq), int(ts), bytes(source)
