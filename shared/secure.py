"""The secure deployment's zenoh settings: mutual TLS, and the router's access control by role.

``deploy/make-certs DIR ROLE NAME...`` makes a CA and one *bundle* directory per
certificate (``ca.crt``, ``cert.pem``, ``key.pem``): ``DIR/router``, and
``DIR/workers/ID``, ``DIR/coordinators/NAME``, ``DIR/monitors/NAME``,
``DIR/robots/NAME``, each certificate's common name being the directory's name. A
client opens its session with its bundle (``--tls BUNDLE``); the router (``animat
router --secure DIR``) accepts TLS only, from certificates of the CA, and applies
access control by common name (docs/deploy.md, §3):

- worker ID: may declare only the queryables ``NS/worker/ID/eval`` and
  ``NS/worker/ID/info`` and a token ``NS/alive/worker/ID/KIND/**`` of the kind its
  certificate names (``sim``; ``robot`` for a certificate with ``OU=robot NAME``,
  which may also use robot NAME's topics and hear ``NS/robot/NAME/ready|stop``), is
  sent only the queries on its own two keys, and may watch its own id's tokens and
  the runs' ``alive`` tokens (whose queries it serves first);
- coordinator NAME: may query workers' ``eval`` and ``info``, watch worker tokens,
  stop a robot or say it is ready, publish only its own runs (run ids
  ``NAME:RUN``: ``NS/run/NAME:RUN/generation``, ``status``, the ``history``
  queryable and its replies, the ``alive`` token), and all a monitor may;
- monitor: may only read (follow runs, ask their history, list workers), and stop
  a robot or say it is ready;
- robot NAME (the robot's zenoh side: robot-sim, zenoh-bridge-ros2dds): anything on
  its own topics (``NAME/**``, rmw_zenoh's ``DOMAIN/NAME/**`` and graph tokens of
  namespace ``/NAME``), nothing of animat's.

Everything else is denied. The router reads the names (and a worker's robot) from
the certificates in the bundle directories, so a certificate made later needs a
router restart.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import zenoh

ROLES = ("workers", "coordinators", "monitors", "robots")

ROBOT_UNIT = "robot "
"""A robot worker's certificate names its robot in its organizational unit: ``OU=robot NAME``."""

_OIDS = {bytes.fromhex("550403"): "CN", bytes.fromhex("55040b"): "OU"}
"""The DER of the subject attributes read: commonName (2.5.4.3), organizationalUnitName (2.5.4.11)."""


def bundle_files(bundle: str | Path) -> dict[str, Path]:
    """The CA, certificate and key of a bundle directory; a ``ValueError`` names what is missing."""
    bundle = Path(bundle)
    files = {"ca": bundle / "ca.crt", "cert": bundle / "cert.pem", "key": bundle / "key.pem"}
    missing = [str(path) for path in files.values() if not path.is_file()]
    if missing:
        raise ValueError(
            f"{bundle}: not a certificate bundle of deploy/make-certs (missing {', '.join(missing)})"
        )
    return files


def insert_client_tls(config: zenoh.Config, bundle: str | Path) -> None:
    """Mutual TLS for a client: present the bundle's certificate, trust only its CA."""
    files = bundle_files(bundle)
    _insert(
        config,
        {
            "transport/link/tls/root_ca_certificate": str(files["ca"]),
            "transport/link/tls/connect_certificate": str(files["cert"]),
            "transport/link/tls/connect_private_key": str(files["key"]),
            "transport/link/tls/enable_mtls": True,
        },
    )


def insert_router_security(
    config: zenoh.Config, directory: str | Path, namespace: str
) -> dict[str, list[str]]:
    """TLS only, client certificates of the CA required, and access control for ``namespace``.

    Returns the common names by role that the access control admits; a ``ValueError`` names a
    common name that two certificates of different roles share, or a robot whose topics would
    overlap animat's keys.
    """
    directory = Path(directory)
    files = bundle_files(directory / "router")
    subjects = {role: role_subjects(directory, role) for role in ROLES}
    roles_of: dict[str, list[str]] = {}
    for role, names in subjects.items():
        for name in names:
            roles_of.setdefault(name, []).append(role)
    for name, roles in roles_of.items():
        if len(roles) > 1:
            raise ValueError(
                f"{directory}: certificates of {' and '.join(roles)} share the common name {name!r}: "
                "the router could not tell them apart (make one of them under another name)"
            )
    workers = {name: worker_robot(subject) for name, subject in subjects["workers"].items()}
    _insert(
        config,
        {
            "transport/link/protocols": ["tls"],
            "transport/link/tls/root_ca_certificate": str(files["ca"]),
            "transport/link/tls/listen_certificate": str(files["cert"]),
            "transport/link/tls/listen_private_key": str(files["key"]),
            "transport/link/tls/enable_mtls": True,
            "access_control": access_control(
                namespace, workers, *(sorted(subjects[role]) for role in ROLES[1:])
            ),
        },
    )
    return {role: sorted(names) for role, names in subjects.items()}


def role_subjects(directory: Path, role: str) -> dict[str, dict[str, str]]:
    """The subjects of ``role``'s certificates in a deployment directory, by common name."""
    found = {}
    for path in sorted((directory / role).glob("*/cert.pem")):
        subject = certificate_subject(path)
        if "CN" not in subject:
            raise ValueError(f"{path}: the certificate has no common name")
        found[subject["CN"]] = subject
    return found


def worker_robot(subject: dict[str, str]) -> str | None:
    """The robot a worker certificate's subject names (``OU=robot NAME``), or None: a sim worker."""
    unit = subject.get("OU", "")
    return unit[len(ROBOT_UNIT) :] if unit.startswith(ROBOT_UNIT) else None


def certificate_name(config: zenoh.Config) -> str | None:
    """The common name of the client certificate ``config`` presents over TLS, or None."""
    path = _client_certificate(config)
    return certificate_subject(path).get("CN") if path else None


def worker_identity(config: zenoh.Config, worker_id: str | None, robot: str | None) -> str | None:
    """The id a worker (of ``robot``; None: a sim worker) announces: ``worker_id``, else the common
    name of the certificate ``config`` presents. A ``ValueError`` says why the router would refuse
    this worker under that certificate (another id, another kind, another robot)."""
    path = _client_certificate(config)
    if not path:
        return worker_id
    subject = certificate_subject(path)
    name, named, unit = subject.get("CN"), worker_robot(subject), subject.get("OU", "sim")
    if named is None and unit != "sim":
        raise ValueError(f"{path}: a {unit}'s certificate, not a worker's (OU={unit})")
    if worker_id is not None and worker_id != name:
        raise ValueError(f"--id {worker_id}: {path} is worker {name}'s certificate: it serves only as {name}")
    if named is not None and robot is None:
        raise ValueError(
            f"{path}: robot {named}'s worker certificate: use it with animat robot-worker --robot {named}"
        )
    if robot is not None and named != robot:
        made = f"robot {named}'s worker certificate" if named else "a sim worker's certificate"
        raise ValueError(
            f"{path}: {made}; robot {robot} needs one of deploy/make-certs DIR worker --robot {robot} ID"
        )
    return name


def _client_certificate(config: zenoh.Config) -> str | None:
    return json.loads(config.get_json("transport/link/tls/connect_certificate"))


def certificate_subject(path: str | Path) -> dict[str, str]:
    """The common name (``CN``) and organizational unit (``OU``) of a PEM certificate's subject."""
    try:
        text = Path(path).read_text()
        body = text.split("-----BEGIN CERTIFICATE-----")[1].split("-----END CERTIFICATE-----")[0]
        der = base64.b64decode(body)
        _, start, end = _der(der, 0)  # Certificate
        _, start, end = _der(der, start)  # TBSCertificate
        fields = [f for f in _der_items(der, start, end) if f[0] != 0xA0]  # without the [0] version
        _, start, end = fields[4]  # serialNumber, signature, issuer, validity, subject
        subject = {}
        for _, set_start, set_end in _der_items(der, start, end):
            for _, seq_start, seq_end in _der_items(der, set_start, set_end):
                (_, oid_start, oid_end), (_, value_start, value_end) = _der_items(der, seq_start, seq_end)
                name = _OIDS.get(der[oid_start:oid_end])
                if name:
                    subject[name] = der[value_start:value_end].decode()
    except (OSError, IndexError, ValueError) as exc:  # binascii.Error and UnicodeError are ValueErrors
        raise ValueError(f"{path}: not a readable PEM certificate ({exc})") from None
    return subject


def _der(der: bytes, at: int) -> tuple[int, int, int]:
    """The DER element at ``at``: (tag, start of its value, end of its value)."""
    tag, length, at = der[at], der[at + 1], at + 2
    if length & 0x80:
        size = length & 0x7F
        length, at = int.from_bytes(der[at : at + size], "big"), at + size
    if at + length > len(der):
        raise ValueError("truncated DER")
    return tag, at, at + length


def _der_items(der: bytes, start: int, end: int) -> list[tuple[int, int, int]]:
    """The DER elements between ``start`` and ``end`` (a SEQUENCE's or SET's value)."""
    items = []
    while start < end:
        items.append(_der(der, start))
        start = items[-1][2]
    return items


def _insert(config: zenoh.Config, values: dict) -> None:
    for key, value in values.items():
        config.insert_json5(key, json.dumps(value))


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
"""Every message kind zenoh's access control rules name."""


def robot_keys(namespace: str, robot: str) -> list[str]:
    """Robot ``robot``'s keys: its topics over zenoh-bridge-ros2dds (``NAME/**``) and rmw_zenoh
    (``DOMAIN/NAME/**``), and rmw_zenoh's graph tokens of its namespace and queries for them; a
    ``ValueError`` if they would overlap animat's keys in ``namespace``."""
    keys = [
        f"{robot}/**",
        f"*/{robot}/**",
        f"@ros2_lv/*/*/*/*/*/*/%{robot}/**",
        f"@ros2_lv/*/*/*/*/*/*/*/*/%{robot}%$*/**",
    ]
    ours = [zenoh.KeyExpr(f"{namespace}/{chunk}/**") for chunk in ("worker", "alive", "run", "robot")]
    if any(zenoh.KeyExpr(key).intersects(own) for key in keys for own in ours):
        raise ValueError(
            f"robot {robot!r}: its topics' keys would overlap animat's in namespace {namespace}: "
            "name the robot otherwise"
        )
    return keys


def access_control(
    namespace: str,
    workers: dict[str, str | None],
    coordinators: list[str],
    monitors: list[str],
    robots: list[str],
) -> dict:
    """zenoh's ``access_control`` config (default deny) for a router serving these names.

    ``workers``: worker id -> the robot its certificate names (None: a sim worker). Rules are seen
    from the router: ``ingress`` is what a client sends, ``egress`` what it is sent.
    """
    ns = namespace
    worker_tokens, run_keys = f"{ns}/alive/worker/**", [f"{ns}/run/*/generation", f"{ns}/run/*/status"]
    history, run_alive = f"{ns}/run/*/history", f"{ns}/run/*/alive"
    worker_queries = [f"{ns}/worker/*/eval", f"{ns}/worker/*/info"]
    operator = [f"{ns}/robot/*/ready", f"{ns}/robot/*/stop"]
    rules = [
        _rule("monitor-in", "ingress", ["declare_subscriber"], run_keys),
        _rule("monitor-in-queries", "ingress", ["query"], [history, f"{ns}/worker/*/info"]),
        _rule(
            "monitor-in-liveliness",
            "ingress",
            ["declare_liveliness_subscriber", "liveliness_query"],
            [run_alive, worker_tokens],
        ),
        _rule("monitor-in-operator", "ingress", ["put"], operator),
        _rule("monitor-out", "egress", ["put"], run_keys),
        _rule(
            "monitor-out-replies",
            "egress",
            ["reply"],
            [history, f"{ns}/worker/*/info", worker_tokens, run_alive],
        ),
        _rule("monitor-out-tokens", "egress", ["liveliness_token"], [run_alive, worker_tokens]),
        _rule("coordinator-in-queries", "ingress", ["query"], worker_queries),
        _rule(
            "coordinator-in-liveliness",
            "ingress",
            ["declare_liveliness_subscriber", "liveliness_query"],
            [worker_tokens],
        ),
        _rule("coordinator-out-replies", "egress", ["reply"], [*worker_queries, worker_tokens]),
        _rule("coordinator-out-history", "egress", ["query"], [history]),
        _rule("coordinator-out-interest", "egress", ["declare_subscriber"], run_keys),
        _rule("coordinator-out-queryables", "egress", ["declare_queryable"], worker_queries),
        _rule("coordinator-out-tokens", "egress", ["liveliness_token"], [worker_tokens]),
    ]
    readers = [r["id"] for r in rules if r["id"].startswith("monitor")]
    shared = [r["id"] for r in rules]
    subjects, policies = [], []
    if monitors:
        subjects.append({"id": "monitors", "cert_common_names": monitors})
        policies.append({"rules": readers, "subjects": ["monitors"]})

    def grant(subject: str, name: str, own: list[dict], also: list[str] = ()) -> None:
        rules.extend(own)
        subjects.append({"id": subject, "cert_common_names": [name]})
        policies.append({"rules": [*also, *(r["id"] for r in own)], "subjects": [subject]})

    for name in coordinators:
        runs = f"{ns}/run/{name}:$*"  # run ids NAME:RUN (shared.protocol.run_id_for)
        own = [
            _rule(
                f"coordinator-{name}-in-runs", "ingress", ["put"], [f"{runs}/generation", f"{runs}/status"]
            ),
            _rule(
                f"coordinator-{name}-in-history",
                "ingress",
                ["declare_queryable", "reply"],
                [f"{runs}/history"],
            ),
            _rule(f"coordinator-{name}-in-alive", "ingress", ["liveliness_token"], [f"{runs}/alive"]),
        ]
        grant(f"coordinator-{name}", name, own, shared)
    for name in robots:
        keys = robot_keys(ns, name)
        grant(
            f"robot-{name}",
            name,
            [_rule(f"robot-{name}-{flow}", flow, ALL_MESSAGES, keys) for flow in ("ingress", "egress")],
        )
    for wid, robot in workers.items():
        own = [f"{ns}/worker/{wid}/eval", f"{ns}/worker/{wid}/info"]
        token = f"{ns}/alive/worker/{wid}/{'sim' if robot is None else 'robot'}/**"
        ids = f"{ns}/alive/worker/{wid}/**"  # its own id's tokens, of any session (worker.serve asks)
        granted = [
            _rule(f"worker-{wid}-in", "ingress", ["declare_queryable", "reply"], own),
            _rule(f"worker-{wid}-in-token", "ingress", ["liveliness_token"], [token]),
            _rule(f"worker-{wid}-in-ids", "ingress", ["liveliness_query"], [ids]),
            _rule(  # the live runs, whose queries it serves first (worker.serve)
                f"worker-{wid}-in-runs",
                "ingress",
                ["declare_liveliness_subscriber", "liveliness_query"],
                [run_alive],
            ),
            _rule(f"worker-{wid}-out", "egress", ["query"], own),
            _rule(f"worker-{wid}-out-token", "egress", ["reply"], [ids, run_alive]),
            _rule(f"worker-{wid}-out-runs", "egress", ["liveliness_token"], [run_alive]),
        ]
        if robot is not None:
            keys = robot_keys(ns, robot)
            told = [f"{ns}/robot/{robot}/ready", f"{ns}/robot/{robot}/stop"]
            granted += [
                _rule(f"worker-{wid}-robot-{flow}", flow, ALL_MESSAGES, keys)
                for flow in ("ingress", "egress")
            ]
            granted += [
                _rule(f"worker-{wid}-in-told", "ingress", ["declare_subscriber"], told),
                _rule(f"worker-{wid}-out-told", "egress", ["put"], told),
            ]
        grant(f"worker-{wid}", wid, granted)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
