"""The command line's edge, shared by the ``animat`` commands: numeric flags checked before any work,
and flags turned into the typed options the library takes."""

from __future__ import annotations

import argparse

from coordinator.evaluation.launch import PoolOptions
from shared import zenoh_config


def check_flags(
    args: argparse.Namespace,
    positive: tuple[str, ...] = (),
    non_negative: tuple[str, ...] = (),
    fractions: tuple[str, ...] = (),
) -> None:
    """Numeric flags out of range fail before any work, naming the flag."""
    for name in fractions:
        value = getattr(args, name)
        if not 0 <= value <= 1:
            raise ValueError(f"--{name.replace('_', '-')} must lie in [0, 1], got {value}")
    for name in positive + non_negative:
        value = getattr(args, name, None)
        if value is not None and (value <= 0 if name in positive else value < 0):
            kind = "positive" if name in positive else "zero or more"
            raise ValueError(f"--{name.replace('_', '-')} must be {kind}, got {value}")


def timeouts_from(args: argparse.Namespace) -> dict[str, float]:
    """Per-kind query timeouts given on the command line (s); a kind left out takes its default."""
    given = {"sim": args.sim_timeout, "robot": args.robot_timeout}
    return {kind: seconds for kind, seconds in given.items() if seconds is not None}


def pool_options(args: argparse.Namespace) -> PoolOptions:
    """The pool flags (``add_pool_arguments``) as :class:`PoolOptions`."""
    return PoolOptions(
        network=zenoh_config.config_from_args(args) if zenoh_config.uses_network(args) else None,
        namespace=args.namespace,
        workers=args.workers,
        wait_workers=args.wait_workers,
        wait_router=args.wait_router,
        batch_size=args.batch_size,
        timeout=args.timeout,
        timeouts=timeouts_from(args),
        verify_share=args.verify_share,
    )
