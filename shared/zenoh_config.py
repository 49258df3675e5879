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

LEASE_MS = 2000
"""Session lease: a frozen or cut-off peer is declared gone after about this long."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    g = parser.add_argument_group("zenoh")
    g.add_argument("--mode", choices=("peer", "client", "router"), help="session mode (default: see docs)")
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
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument("-c", "--zenoh-config", metavar="FILE", help="zenoh JSON5 config file; flags apply on top")
    g.add_argument("--scout", action="store_true", help="enable multicast scouting (peer-to-peer on a LAN)")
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
    return bool(args.connect or args.listen or args.zenoh_config or args.scout or args.mode)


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
    return build_config(args.mode or mode, args.connect, args.listen, args.zenoh_config, args.scout, args.cfg)


class Stopped(Exception):
    """Asked to stop (a signal) while waiting for the router."""


def open_session(
    config: zenoh.Config, wait: float | None = None, what: str = "zenoh", stop=lambda: False
) -> zenoh.Session:
    """Open a session, retrying while the router is not up (for ``wait`` s; None: forever).

    Raises Stopped as soon as ``stop()`` is true while waiting.
    """
    zenoh.init_log_from_env_or("error")
    deadline = None if wait is None else time.monotonic() + wait
    delay, last_said = 0.1, 0.0
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as exc:
            if stop():
                raise Stopped() from None
            now = time.monotonic()
            if deadline is not None and now >= deadline:
                raise ValueError(f"{what}: cannot open a zenoh session ({exc})") from None
            if now - last_said > 10:
                print(f"animat: {what}: waiting for the zenoh router ({exc})", file=sys.stderr)
                last_said = now
            time.sleep(delay)
            delay = min(delay * 2, 2.0)
