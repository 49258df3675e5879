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
from collections.abc import Callable

import zenoh

from shared.ros import messages, names


class ServiceError(RuntimeError):
    """A service call that got no good answer; the text names the service."""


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

    def _entity(self, kind: str, topic: str, msgtype: str) -> bytes:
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
        )
        self._token(token)
        return names.gid(token)

    def publisher(self, topic: str, msgtype: str) -> Callable[[object], None]:
        """A function that publishes one message of ``msgtype`` on ``topic``."""
        pub = self.session.declare_publisher(
            self.key(topic, msgtype), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._declared.append(pub)
        gid = self._entity("MP", topic, msgtype)
        sequence = itertools.count(1)
        lock = threading.Lock()

        def publish(msg: object) -> None:
            data = messages.encode(msg, msgtype)
            with lock:
                if gid:
                    pub.put(data, attachment=names.attachment(next(sequence), gid))
                else:
                    pub.put(data)

        return publish

    def subscribe(self, topics: dict[str, tuple[str, Callable[[bytes], None]]]) -> None:
        """For each ``topic: (msgtype, on_data)``, call ``on_data(cdr_bytes)`` (on zenoh's thread) per sample.

        Topics under one namespace share one zenoh subscriber on ``prefix/**``, so
        their samples arrive in the order the robot sent them (separate
        subscribers' callbacks may run out of order: a scan before the odometry
        published ahead of it).
        """
        by_key = {self.key(t, msgtype): on_data for t, (msgtype, on_data) in topics.items()}
        for topic, (msgtype, _) in topics.items():
            self._entity("MS", topic, msgtype)
        chunks = 1 if self.mode == names.BRIDGE else 2  # the namespace's first chunk (after the domain)
        heads = {"/".join(key.split("/")[:chunks]) for key in by_key}
        if len(heads) == 1:
            (head,) = heads

            def route(sample: zenoh.Sample) -> None:
                on_data = by_key.get(str(sample.key_expr))
                if on_data is not None:
                    on_data(sample.payload.to_bytes())

            self._declared.append(self.session.declare_subscriber(f"{head}/**", route))
            return
        for key, on_data in by_key.items():
            self._declared.append(
                self.session.declare_subscriber(key, lambda sample, f=on_data: f(sample.payload.to_bytes()))
            )

    def client(self, service: str) -> Callable[[float], None]:
        """A function calling the std_srvs/srv/Empty service ``service``; ServiceError if unanswered.

        In rmw mode the query's key leaves the type hash as ``*``, so it reaches
        the server whatever hash its ROS distribution computed.
        """
        key = self.key(service, messages.EMPTY_SERVICE)
        if self.mode == names.RMW:
            key = key.rsplit("/", 1)[0] + "/*"
        gid = self._entity("SC", service, messages.EMPTY_SERVICE)
        sequence = itertools.count(1)
        request = messages.encode(messages.empty_request(), messages.EMPTY_REQUEST)
        where = f"service {self.name(service)} (zenoh key {key})"

        def call(timeout: float) -> None:
            extra = {"attachment": names.attachment(next(sequence), gid)} if gid else {}
            for reply in self.session.get(key, payload=request, timeout=timeout, **extra):
                if reply.ok is None:
                    raise ServiceError(f"{where} answered with an error: {reply.err.payload.to_string()}")
                messages.decode(reply.ok.payload.to_bytes(), messages.EMPTY_RESPONSE, self.name(service))
                return
            raise ServiceError(f"{where} did not answer within {timeout:g} s")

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
