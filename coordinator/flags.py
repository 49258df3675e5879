"""Numeric command-line flags checked before any work, shared by the ``animat`` commands."""

from __future__ import annotations

import argparse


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
