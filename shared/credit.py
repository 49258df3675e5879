"""Per-rule credit of a trial (Mich1's credit assignment; docs/model.md, "Mich1 credit").

Besides the totals (D, activity), a trial reports for each rule what its firing
did, so that Mich1 can select on a rule's output, as Michigan-style classifier
systems do:

- progress: the sum over steps of the rule's taking-part strength times the
  step's gain in D (m): credit for firing while the robot got further away.
- blame: after a collision, the sum of the rule's taking-part strengths over
  the last ``blame_window`` steps: blame for firing just before the collision.
- uncovered: the distinct situations met on steps where no rule took part
  (per sensor the input MF of highest membership), with how many steps each:
  what covering makes new rules for.

The trial kernel computes these on the fly (``shared.kernel.trials``).
:func:`trial_credit` computes the same from a trial's per-step record, with the
kernel's arithmetic, for worker kinds that run trials elsewhere (a real robot).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared import kernel
from shared.fuzzy import FuzzySystem
from shared.rules import N_SENSORS

BLAME_WINDOW = 30
"""Steps (of dt = 0.1 s) before a collision in which a taking-part rule is blamed: 3 s, 0.3 m."""


class Credit(NamedTuple):
    """The credit fields of one trial of R rules (the matching TrialResult fields)."""

    progress: np.ndarray
    """(R,) float64, m: sum over steps of taking-part strength × the step's gain in D."""
    blame: np.ndarray
    """(R,) float64: sum of taking-part strengths over the last blame_window steps before a collision."""
    uncovered: np.ndarray
    """(U, 5) int64: input MF ids (1-based, sensor order) of the situations met with no rule taking part,
    in the order first met."""
    uncovered_steps: np.ndarray
    """(U,) int64: steps spent in each uncovered situation."""


def uncovered_situations(codes: np.ndarray, n_input_mfs: int) -> tuple[np.ndarray, np.ndarray]:
    """Distinct situation codes (T,) (-1 = covered step) as MF ids (U, 5) and step counts (U,)."""
    codes = np.asarray(codes)
    codes = codes[codes >= 0]
    if not len(codes):
        return np.zeros((0, N_SENSORS), np.int64), np.zeros(0, np.int64)
    unique, first, counts = np.unique(codes, return_index=True, return_counts=True)
    order = np.argsort(first, kind="stable")
    unique, counts = unique[order], counts[order]
    ids = (unique[:, None] // n_input_mfs ** np.arange(N_SENSORS)) % n_input_mfs + 1
    return ids.astype(np.int64).reshape(-1, N_SENSORS), counts.astype(np.int64)


def trial_credit(
    strengths: np.ndarray,
    distance: np.ndarray,
    collided: bool,
    readings: np.ndarray | None = None,
    fuzzy: FuzzySystem | None = None,
    blame_window: int = BLAME_WINDOW,
) -> Credit:
    """The credit fields of a trial from its per-step record, equal to what the kernel reports.

    strengths: (T, R) the rules' firing strengths on each step (before the cut-off τ, which is
    ``fuzzy.cutoff``); distance: (T,) straight-line distance (m) from the start position after
    each step; collided: the trial ended in a collision; readings: (T, 5) the sensor readings (m)
    the controller used on each step (None: no uncovered situations are reported).
    """
    fuzzy = fuzzy or FuzzySystem()
    strengths = np.ascontiguousarray(strengths, dtype=np.float64)
    distance = np.ascontiguousarray(distance, dtype=np.float64)
    if strengths.ndim != 2 or distance.shape != strengths.shape[:1]:
        raise ValueError(
            f"need strengths (T, R) and distance (T,), got {strengths.shape} and {distance.shape}"
        )
    if blame_window < 0:
        raise ValueError(f"blame_window must be >= 0 steps, got {blame_window}")
    n_steps, n_rules = strengths.shape
    if readings is None:
        mu = np.zeros((n_steps, N_SENSORS, 0))
    else:
        readings = np.asarray(readings, dtype=np.float64)
        if readings.shape != (n_steps, N_SENSORS):
            raise ValueError(f"need readings ({n_steps}, {N_SENSORS}), got {readings.shape}")
        mu = np.ascontiguousarray(fuzzy.input_memberships(readings))
    progress, blame = np.zeros(n_rules), np.zeros(n_rules)
    codes = np.empty(n_steps, dtype=np.int64)
    kernel.credit_many(
        strengths,
        distance,
        bool(collided),
        float(fuzzy.cutoff),
        int(blame_window),
        mu,
        progress,
        blame,
        codes,
    )
    return Credit(progress, blame, *uncovered_situations(codes, fuzzy.n_input_mfs))
