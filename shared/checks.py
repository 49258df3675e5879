"""Checks of untrusted values: finite numbers in range, and short descriptions for messages.

Robot, fuzzy and maze settings come from config files and from the wire;
these checks make a bad value a one-line ``ValueError`` naming the field,
never a NaN, an infinity or a traceback further on.
"""

from __future__ import annotations

import numbers as _numbers
import reprlib

LIMIT = 1e6
"""Largest magnitude of any robot, fuzzy or maze number (m, s, rad, m/s, rad/s)."""

_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxlist, _repr.maxdict, _repr.maxstring, _repr.maxother = 3, 6, 4, 40, 40


def short(value: object) -> str:
    """``repr(value)`` cut to about 80 characters, safe for deeply nested values."""
    return _repr.repr(value)


def number(
    what: str, value: object, low: float = -LIMIT, high: float = LIMIT, positive: bool = False
) -> float:
    """``value`` as a float: a real number (not a bool), in [low, high], and > 0 if ``positive``."""
    if not _is_number(value):
        raise ValueError(f"{what} must be a number, got {short(value)}")
    if not low <= value <= high or (positive and not value > 0):  # NaN fails every comparison
        bounds = f"positive and at most {high:g}" if positive else f"a number in [{low:g}, {high:g}]"
        raise ValueError(f"{what} must be {bounds}, got {short(value)}")
    return float(value)


def numbers(what: str, value: object, n: int | None = None, **limits: float) -> tuple[float, ...]:
    """A list or tuple of ``n`` numbers (any count if None), each checked as :func:`number`."""
    if (
        not isinstance(value, (list, tuple))
        or (n is not None and len(value) != n)
        or not all(_is_number(v) for v in value)
    ):
        count = f"{n} numbers" if n is not None else "a list of numbers"
        raise ValueError(f"{what} must be {count}, got {short(value)}")
    return tuple(number(f"{what}[{i}]", v, **limits) for i, v in enumerate(value))


def _is_number(value: object) -> bool:
    kind = type(value)
    if kind is float or kind is int:  # the common case, without the ABC check's cost
        return True
    return isinstance(value, _numbers.Real) and not isinstance(value, bool)
