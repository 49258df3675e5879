"""A ROS 2 node's zenoh side, without ROS: publish, subscribe, call and serve std_srvs/srv/Empty.

``RosLink`` speaks either convention of ``shared.ros.names``: ``bridge``
(zenoh-bridge-ros2dds: plain CDR on the topic's name) or ``rmw`` (rmw_zenoh:
typed keys, an attachment on every sample and query, and graph liveliness
tokens for the node and each of its publishers, subscriptions, services and
clients, so ``ros2 topic list`` / ``ros2 node info`` on an rmw_zenoh host see
this node).
"""

from __future__ import annotations

import contextlib
import itertools
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh
import zenoh.ext

from shared.ros import messages, names

SERVICE_RETRY = 0.2
"""s between service calls while nothing serves the service."""

MODES = ("bridge", "rmw", "dds")
"""``--ros``: zenoh-bridge-ros2dds, rmw_zenoh, or a ROS 2 node of its own through rclpy."""


class ServiceError(RuntimeError):
    """A service call that got no good answer; the text names the service."""


@dataclass(frozen=True)
class Publisher:
    """Publishes on one topic: ``publish(msg)``, ``publish(msg, final=True)`` for a message that must
    get through (a stop); ``matched()``: does a subscription of the same type listen?"""

    publish: Callable[..., None]
    matched: Callable[[], bool]

    def __call__(self, msg: object, final: bool = False) -> None:
        self.publish(msg, final)


class RosLink:
    """One ROS node (``node`` in namespace ``namespace``) on a zenoh session."""

    def __init__(self, session: zenoh.Session, mode: str, namespace: str, node: str, domain: int = 0) -> None:
        if mode not in names.MODES:
            raise ValueError(f"--ros must be one of {', '.join(names.MODES)}, got {mode!r}")
        if domain < 0:
            raise ValueError(f"--domain must be 0 or more, got {domain}")
        self.session, self.mode, self.namespace, self.node, self.domain = (
            session,
            mode,
            namespace,
            node,
            domain,
        )
        self._entities = itertools.count(1)
        self._declared: list = []
        self._zid = str(session.info.zid())
        if mode == names.RMW:
            self._token(names.node_token(domain, self._zid, 0, namespace, node))

    def name(self, topic: str) -> str:
        """The fully qualified ROS name of ``topic`` (relative names live under the namespace)."""
        return names.topic_name(self.namespace, topic)

    def key(self, topic: str, msgtype: str) -> str:
        """The zenoh key of ``topic`` of ``msgtype``."""
        return names.data_key(self.mode, self.name(topic), msgtype, self.domain)

    def _token(self, key: str) -> None:
        self._declared.append(self.session.liveliness().declare_token(key))

    def _entity(self, kind: str, topic: str, msgtype: str, qos: str = names.DEFAULT_QOS) -> bytes:
        """Declare an rmw entity's token; its GID (or no bytes in bridge mode)."""
        if self.mode != names.RMW:
            return b""
        token = names.entity_token(
            kind,
            self.domain,
            self._zid,
            0,
            next(self._entities),
            self.namespace,
            self.node,
            self.name(topic),
            msgtype,
            qos,
        )
        self._token(token)
        return names.gid(token)

    def where(self, topic: str, msgtype: str) -> str:
        """Where ``topic`` lives, for messages: its zenoh key."""
        return f"zenoh key {self.key(topic, msgtype)}"

    def publisher(
        self, topic: str, msgtype: str, best_effort: bool = False, latched: bool = False
    ) -> Publisher:
        """A :class:`Publisher` of ``msgtype`` on ``topic``.

        Samples go with congestion control DROP, as rmw_zenoh sends a keep-last
        topic (a stalled link never stalls the control loop); a ``final`` one
        (the zero command that stops the robot) goes with BLOCK, so it is never
        dropped. ``latched``: transient local, keep last 1 (as /tf_static): the last sample is kept
        for subscriptions that come later (zenoh's advanced publisher with a cache, as rmw_zenoh and
        zenoh-bridge-ros2dds serve a transient-local topic).
        """
        key = self.key(topic, msgtype)
        if latched:
            pub = zenoh.ext.declare_advanced_publisher(
                self.session, key, cache=zenoh.ext.CacheConfig(max_samples=1), publisher_detection=True
            )
            qos = names.LATCHED_QOS
        else:
            pub = self.session.declare_publisher(key, congestion_control=zenoh.CongestionControl.DROP)
            qos = names.SENSOR_DATA_QOS if best_effort else names.DEFAULT_QOS
        self._declared.append(pub)
        gid = self._entity("MP", topic, msgtype, qos)
        sequence = itertools.count(1)
        lock = threading.Lock()
        name = self.name(topic)

        def publish(msg: object, final: bool = False) -> None:
            data = messages.encode(msg, msgtype)
            with lock:
                extra = {"attachment": names.attachment(next(sequence), gid)} if gid else {}
                if final:
                    self.session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK, **extra)
                else:
                    pub.put(data, **extra)

        def matched() -> bool:
            if self.mode == names.BRIDGE:  # the bridge subscribes on zenoh for each DDS reader
                return bool(pub.matching_status.matching)
            pattern = names.subscription_pattern(self.domain, name, msgtype)
            return any(r.ok is not None for r in self.session.liveliness().get(pattern, timeout=1.0))

        return Publisher(publish, matched)

    def subscribe(
        self,
        topics: dict[str, tuple[str, Callable[[bytes], None]]],
        reliable: bool = False,
        latched: bool = False,
    ) -> None:
        """For each ``topic: (msgtype, on_data)``, call ``on_data(cdr_bytes)`` (on zenoh's thread) per
        sample; one subscriber on each topic's exact key, nothing else of the robot. The tokens
        advertise the sensor-data profile unless ``reliable``; ``latched`` (transient local, as
        /tf_static) also takes the samples publishers kept from before."""
        if latched:
            for topic, (msgtype, on_data) in topics.items():
                self._entity("MS", topic, msgtype, names.LATCHED_QOS)
                self._declared.append(
                    zenoh.ext.declare_advanced_subscriber(
                        self.session,
                        self.key(topic, msgtype),
                        lambda sample, f=on_data: f(sample.payload.to_bytes()),
                        history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
                    )
                )
            return
        for topic, (msgtype, on_data) in topics.items():
            self._entity("MS", topic, msgtype, names.DEFAULT_QOS if reliable else names.SENSOR_DATA_QOS)
            # On zenoh's own receiving thread (indirect=False), not one Python thread per subscriber, so
            # samples of different topics are taken in the order the robot sent them: a bumper or
            # odometry published before a scan is never read after it.
            handler = zenoh.handlers.Callback(
                lambda sample, f=on_data: f(sample.payload.to_bytes()), indirect=False
            )
            self._declared.append(self.session.declare_subscriber(self.key(topic, msgtype), handler))

    def client(self, service: str) -> Callable[[float], None]:
        """A function calling the std_srvs/srv/Empty service ``service``; ServiceError if unanswered."""
        key = self.key(service, messages.EMPTY_SERVICE)
        gid = self._entity("SC", service, messages.EMPTY_SERVICE)
        sequence = itertools.count(1)
        request = messages.encode(messages.empty_request(), messages.EMPTY_REQUEST)
        where = f"service {self.name(service)} (zenoh key {key})"

        def call(timeout: float) -> None:
            deadline = time.monotonic() + timeout
            while True:  # a get that no server matches ends at once: ask again until the timeout
                extra = {"attachment": names.attachment(next(sequence), gid)} if gid else {}
                left = max(deadline - time.monotonic(), 0.001)
                for reply in self.session.get(key, payload=request, timeout=left, **extra):
                    if reply.ok is None:
                        raise ServiceError(f"{where} answered with an error: {reply.err.payload.to_string()}")
                    messages.decode(reply.ok.payload.to_bytes(), messages.EMPTY_RESPONSE, self.name(service))
                    return
                if time.monotonic() >= deadline - SERVICE_RETRY:
                    raise ServiceError(f"{where} did not answer within {timeout:g} s (nothing serves it)")
                time.sleep(SERVICE_RETRY)

        return call

    def service(self, service: str, handler: Callable[[], None]) -> None:
        """Serve std_srvs/srv/Empty ``service``: each request runs ``handler()``, then gets the response."""
        response = messages.encode(messages.empty_response(), messages.EMPTY_RESPONSE)
        key = self.key(service, messages.EMPTY_SERVICE)
        self._entity("SS", service, messages.EMPTY_SERVICE)

        def answer(query: zenoh.Query) -> None:
            with query:
                handler()
                extra = {}
                if self.mode == names.RMW and query.attachment is not None:
                    extra["attachment"] = query.attachment  # rmw_zenoh echoes the client's sequence number
                query.reply(key, response, **extra)

        self._declared.append(self.session.declare_queryable(key, answer, complete=True))

    def close(self) -> None:
        """Withdraw every token, publisher, subscriber and queryable."""
        for entity in reversed(self._declared):
            with contextlib.suppress(zenoh.ZError):  # already gone with its session
                entity.undeclare()
        self._declared.clear()


def open_link(mode: str, session: zenoh.Session | None, namespace: str, node: str, domain: int | None):
    """The robot side of a worker or stand-in: a :class:`RosLink` on ``session`` (bridge, rmw), or a
    ``worker.robot.dds.DdsLink`` (dds; domain None: ``ROS_DOMAIN_ID``)."""
    if mode == "dds":
        from worker.robot.dds import DdsLink

        return DdsLink(namespace, node, domain)
    return RosLink(session, mode, namespace, node, 0 if domain is None else domain)
