"""The secure deployment's zenoh settings: mutual TLS, and the router's access control by role.

``deploy/make-certs DIR ROLE NAME...`` makes a CA and one *bundle* directory per
certificate (``ca.crt``, ``cert.pem``, ``key.pem``): ``DIR/router``, and
``DIR/workers/ID``, ``DIR/coordinators/NAME``, ``DIR/monitors/NAME``, each
certificate's common name being the directory's name. A client opens its
session with its bundle (``--tls BUNDLE``); the router (``animat router
--secure DIR``) accepts TLS only, from certificates of the CA, and applies
access control by common name (docs/deploy.md):

- worker ID: may declare only the queryables ``NS/worker/ID/eval`` and
  ``NS/worker/ID/info`` and the token ``NS/alive/worker/ID/**``, and is sent
  only the queries on those two keys;
- coordinator: may query workers' ``eval`` and ``info``, watch worker tokens,
  publish its runs (``NS/run/*/generation``, ``status``, the ``history``
  queryable, the ``alive`` token), and all a monitor may;
- monitor: may only read: follow runs, ask their history, list workers.

Everything else is denied. The router reads the names from the bundle
directories, so a certificate made later needs a router restart.
"""

from __future__ import annotations

import json
from pathlib import Path

import zenoh

ROLES = ("workers", "coordinators", "monitors")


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

    Returns the names by role that the access control admits.
    """
    directory = Path(directory)
    files = bundle_files(directory / "router")
    names = {role: role_names(directory, role) for role in ROLES}
    _insert(
        config,
        {
            "transport/link/protocols": ["tls"],
            "transport/link/tls/root_ca_certificate": str(files["ca"]),
            "transport/link/tls/listen_certificate": str(files["cert"]),
            "transport/link/tls/listen_private_key": str(files["key"]),
            "transport/link/tls/enable_mtls": True,
            "access_control": access_control(namespace, **names),
        },
    )
    return names


def role_names(directory: Path, role: str) -> list[str]:
    """The common names of ``role``'s certificates in a deployment directory."""
    return sorted(p.parent.name for p in (directory / role).glob("*/cert.pem"))


def _insert(config: zenoh.Config, values: dict) -> None:
    for key, value in values.items():
        config.insert_json5(key, json.dumps(value))


def _rule(rule_id: str, flow: str, messages: list[str], keys: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": keys}


def access_control(namespace: str, workers: list[str], coordinators: list[str], monitors: list[str]) -> dict:
    """zenoh's ``access_control`` config (default deny) for a router serving these names.

    Rules are seen from the router: ``ingress`` is what a client sends, ``egress`` what it is sent.
    """
    ns = namespace
    worker_tokens, run_keys = f"{ns}/alive/worker/**", [f"{ns}/run/*/generation", f"{ns}/run/*/status"]
    history, run_alive = f"{ns}/run/*/history", f"{ns}/run/*/alive"
    worker_queries = [f"{ns}/worker/*/eval", f"{ns}/worker/*/info"]
    rules = [
        _rule("monitor-in", "ingress", ["declare_subscriber"], run_keys),
        _rule("monitor-in-queries", "ingress", ["query"], [history, f"{ns}/worker/*/info"]),
        _rule(
            "monitor-in-liveliness",
            "ingress",
            ["declare_liveliness_subscriber", "liveliness_query"],
            [run_alive, worker_tokens],
        ),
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
        _rule("coordinator-in-runs", "ingress", ["put"], run_keys),
        _rule("coordinator-in-history", "ingress", ["declare_queryable", "reply"], [history]),
        _rule("coordinator-in-alive", "ingress", ["liveliness_token"], [run_alive]),
        _rule("coordinator-out-replies", "egress", ["reply"], [*worker_queries, worker_tokens]),
        _rule("coordinator-out-history", "egress", ["query"], [history]),
        _rule("coordinator-out-interest", "egress", ["declare_subscriber"], run_keys),
        _rule("coordinator-out-queryables", "egress", ["declare_queryable"], worker_queries),
        _rule("coordinator-out-tokens", "egress", ["liveliness_token"], [worker_tokens]),
    ]
    subjects = [{"id": "coordinators", "cert_common_names": coordinators}] if coordinators else []
    subjects += [{"id": "monitors", "cert_common_names": monitors}] if monitors else []
    policies = []
    if coordinators:
        policies.append({"rules": [r["id"] for r in rules], "subjects": ["coordinators"]})
    if monitors:
        policies.append(
            {"rules": [r["id"] for r in rules if r["id"].startswith("monitor")], "subjects": ["monitors"]}
        )
    for wid in workers:
        own = [f"{ns}/worker/{wid}/eval", f"{ns}/worker/{wid}/info"]
        token = f"{ns}/alive/worker/{wid}/**"
        rules += [
            _rule(f"worker-{wid}-in", "ingress", ["declare_queryable", "reply"], own),
            _rule(f"worker-{wid}-in-token", "ingress", ["liveliness_token", "liveliness_query"], [token]),
            _rule(f"worker-{wid}-out", "egress", ["query"], own),
            _rule(f"worker-{wid}-out-token", "egress", ["reply"], [token]),
        ]
        subjects.append({"id": f"worker-{wid}", "cert_common_names": [wid]})
        policies.append({"rules": [r["id"] for r in rules[-4:]], "subjects": [f"worker-{wid}"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
