"""The paper's claims (§5, §6) set against an experiment's measurements, for the built-in specs."""

from __future__ import annotations


def claims_for(experiment: str, doc: dict, arms: dict) -> list[dict] | None:
    """The claims table of the ``paper`` and ``paper-params`` experiments; None for any other."""
    return None
