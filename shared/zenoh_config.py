"""The one place that turns command-line flags into a zenoh session (zenoh-python's example flags).

Flags: ``--mode``, ``-e/--connect``, ``-l/--listen``, ``-c/--zenoh-config``,
``--scout`` (multicast scouting, off by default), ``--cfg KEY:VALUE``.
Nothing listens unless asked: ``listen/endpoints`` is always set explicitly.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import zenoh

from shared import secure

LEASE_MS = 2000
"""Session lease: a frozen or cut-off peer is declared gone after about this long."""


def add_arguments(
    parser: argparse.ArgumentParser, mode: bool = True, listen_default: str | None = None
) -> None:
    """The zenoh flags; ``mode=False`` for a command whose mode is fixed (the router)."""
    g = parser.add_argument_group("zenoh")
    if mode:
        g.add_argument(
            "--mode",
            choices=("peer", "client", "router"),
            help="session mode (default: client when only --connect is given, else peer)",
        )
    g.add_argument(
        "-e",
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="endpoint to connect to, e.g. tcp/10.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "-l",
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help=f"endpoint to listen on (repeatable; default {listen_default})"
        if listen_default
        else "endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument("-c", "--zenoh-config", metavar="FILE", help="zenoh JSON5 config file; flags apply on top")
    g.add_argument("--scout", action="store_true", help="enable multicast scouting (peer-to-peer on a LAN)")
    g.add_argument(
        "--tls",
        metavar="BUNDLE",
        help="mutual TLS with this certificate bundle of deploy/make-certs (with --connect tls/HOST:PORT)",
    )
    g.add_argument(
        "--cfg",
        action="append",
        default=[],
        metavar="KEY:VALUE",
        help="set a zenoh config key to a JSON5 value, e.g. transport/link/tx/lease:5000",
    )


LOCAL_ROUTER = "tcp/127.0.0.1:7447"
"""Where a worker, ``animat workers`` and ``animat monitor`` look when given no zenoh flags."""


def uses_network(args: argparse.Namespace) -> bool:
    """Whether the user pointed this process at a zenoh network (else: the embedded default)."""
    return bool(
        args.connect
        or args.listen
        or args.zenoh_config
        or args.scout
        or getattr(args, "mode", None)
        or getattr(args, "tls", None)
    )


def run_owner(args: argparse.Namespace) -> str | None:
    """The common name of the client certificate the flags present (``--tls``, or a config file's
    TLS settings): in secure mode a coordinator's run ids start with it; None without one."""
    return secure.certificate_name(config_from_args(args)) if uses_network(args) else None


def config_or_local_router(args: argparse.Namespace) -> zenoh.Config:
    """The network the flags name; with none, a client of the local router :data:`LOCAL_ROUTER`."""
    if not uses_network(args):
        return build_config(connect=[LOCAL_ROUTER], extra=args.cfg)
    return config_from_args(args)


def build_config(
    mode: str | None = None,
    connect: list[str] = (),
    listen: list[str] = (),
    config_file: str | None = None,
    scout: bool = False,
    extra: list[str] = (),
) -> zenoh.Config:
    """A zenoh.Config. Default mode: client when only connecting, else peer."""
    if config_file:
        try:
            config = zenoh.Config.from_file(config_file)
        except Exception as exc:
            raise ValueError(f"{config_file}: cannot read zenoh config ({exc})") from None
    else:
        config = zenoh.Config()
    if mode is None and not config_file:
        mode = "client" if connect and not listen else "peer"
    if mode:
        config.insert_json5("mode", json.dumps(mode))
    if connect or not config_file:
        _insert_endpoints(config, "connect", connect)
    if listen or not config_file:
        _insert_endpoints(config, "listen", listen)
    if scout or not config_file:
        config.insert_json5("scouting/multicast/enabled", json.dumps(bool(scout)))
    if not config_file:
        config.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    for item in extra:
        key, sep, value = item.partition(":")
        if not sep:
            raise ValueError(f"--cfg {item!r}: expected KEY:VALUE")
        try:
            config.insert_json5(key, value)
        except Exception as exc:
            raise ValueError(f"--cfg {item!r}: {exc}") from None
    return config


def _insert_endpoints(config: zenoh.Config, flag: str, endpoints: list[str]) -> None:
    """Set ``connect`` or ``listen`` endpoints; a ``ValueError`` names a malformed one."""
    for endpoint in endpoints:
        protocol, sep, address = endpoint.partition("/")
        if not (sep and protocol and address):
            raise ValueError(
                f"--{flag} {endpoint!r}: an endpoint is PROTOCOL/ADDRESS, e.g. tcp/192.168.1.10:7447"
            )
    try:
        config.insert_json5(f"{flag}/endpoints", json.dumps(list(endpoints)))
    except zenoh.ZError as exc:
        raise ValueError(f"--{flag} {' '.join(endpoints)}: {str(exc).splitlines()[0]}") from None


def config_from_args(args: argparse.Namespace, mode: str | None = None) -> zenoh.Config:
    mode = getattr(args, "mode", None) or mode
    config = build_config(mode, args.connect, args.listen, args.zenoh_config, args.scout, args.cfg)
    tls = getattr(args, "tls", None)
    if tls:
        if not all(e.startswith("tls/") for e in args.connect) or not (args.connect or args.zenoh_config):
            raise ValueError("--tls needs --connect tls/HOST:PORT (the router's TLS endpoint)")
        secure.insert_client_tls(config, tls)
    elif any(e.startswith("tls/") for e in args.connect) and not args.zenoh_config:
        raise ValueError(
            "--connect tls/...: give --tls BUNDLE too (a certificate bundle of deploy/make-certs)"
        )
    return config


def reachable_at(config: zenoh.Config) -> list[str]:
    """Endpoints another process on this host connects to for the network ``config`` joins:
    its connect endpoints, else its listen endpoints (a wildcard address as loopback)."""
    endpoints = json.loads(config.get_json("connect/endpoints")) or json.loads(
        config.get_json("listen/endpoints")
    )
    if isinstance(endpoints, dict):  # per-mode endpoints in a zenoh config file
        endpoints = [e for v in endpoints.values() for e in v]
    return [e.replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:") for e in endpoints]


class Stopped(Exception):
    """Asked to stop (a signal) while waiting for the router."""


def waited(seconds: float) -> str:
    """A wait in a person's units: 40 s, 3 min, 2 h."""
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.0f} h"


def init_log() -> None:
    """zenoh's own log (to stdout, in colour) stays off, so our output is ours; ``RUST_LOG`` turns it on."""
    zenoh.init_log_from_env_or("off")


def open_session(
    config: zenoh.Config,
    wait: float | None = None,
    what: str = "zenoh",
    stop=lambda: False,
    longer: str | None = None,
) -> zenoh.Session:
    """Open a session, retrying while the router is not up (for ``wait`` s; None: forever).

    Waiting forever (or over 10 s), it says so on stderr after 2 s, then less and less often
    (pauses of 10 s, 20 s, 40 s, ... at most 10 min), with how long it has waited. Raises Stopped
    as soon as ``stop()`` is true while waiting; a ValueError in one line when ``wait`` runs out
    (``longer``: how to wait longer).
    """
    init_log()
    endpoints = (
        ", ".join(json.loads(config.get_json("connect/endpoints")) or []) or "the configured endpoints"
    )
    started = time.monotonic()
    deadline = None if wait is None else started + wait
    delay, say_at, pause = 0.1, started + 2.0, 10.0
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if stop():
                raise Stopped() from None
            now = time.monotonic()
            unreachable = "Unable to connect" in str(exc)
            if deadline is not None and now >= deadline:
                if unreachable:
                    hint = (
                        f" (tried for {waited(wait)}; {longer})" if longer else f" (tried for {waited(wait)})"
                    )
                    raise ValueError(
                        f"{what}: nothing answers at {endpoints}: is a zenoh router there?{hint}"
                    ) from None
                reason = str(exc).split("  at ")[0].strip().rstrip(".!")  # without zenoh's source path
                raise ValueError(f"{what}: cannot open a zenoh session: {reason}") from None
            if now >= say_at and (wait is None or wait > 10):
                print(
                    f"animat: {what}: waiting for a zenoh router at {endpoints} "
                    f"({waited(now - started)} so far)",
                    file=sys.stderr,
                    flush=True,
                )
                say_at, pause = now + pause, min(2 * pause, 600.0)
            time.sleep(delay)
            delay = min(delay * 2, 2.0)
