"""The Mamdani fuzzy logic system of the paper (§2.3, Figure 2; docs/model.md).

Membership functions (MFs) are unit-height triangles forming a partition:
MF k peaks at centre k and falls to 0 at the neighbouring centres; the end
MFs are shoulders (1 beyond their centre on the inputs; half triangles at
the ends of the bounded output range). Firing strength is the product of a
rule's five input memberships; rules below the cut-off τ take no part; each
taking-part rule clips its output MF at its strength (min), the clipped sets
combine by max, and the steering angle θ is their exact centroid
(``shared.kernel.centroid``). With no rule at or above τ, θ = 0.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared import checks, kernel
from shared.rules import N_SENSORS, validate_rule_set

MAX_MFS = 64
"""Most MFs of one partition (the paper uses 3 input and 17 output MFs)."""


def _default_output_centres() -> tuple[float, ...]:
    return tuple(np.linspace(-np.pi, np.pi, 17).tolist())


@dataclass(frozen=True)
class FuzzySystem:
    """MF partitions and cut-off τ. Input centres in m, output centres in rad (+ = clockwise)."""

    input_centres: tuple[float, ...] = (0.0, 2.5, 5.0)
    output_centres: tuple[float, ...] = field(default_factory=_default_output_centres)
    cutoff: float = 0.01

    def __post_init__(self) -> None:
        for name in ("input_centres", "output_centres"):
            c = checks.numbers(name, getattr(self, name))
            if not 2 <= len(c) <= MAX_MFS or any(b <= a for a, b in zip(c, c[1:])):
                raise ValueError(
                    f"{name} must be 2 to {MAX_MFS} strictly increasing numbers, got {checks.short(c)}"
                )
            object.__setattr__(self, name, c)
        object.__setattr__(self, "cutoff", checks.number("cutoff", self.cutoff, low=0.0, high=1.0))

    @property
    def n_input_mfs(self) -> int:
        return len(self.input_centres)

    @property
    def n_output_mfs(self) -> int:
        return len(self.output_centres)

    def input_memberships(self, distances: np.ndarray) -> np.ndarray:
        """Memberships of distances (...) in m -> (..., n_input_mfs); each row sums to 1."""
        return _memberships(distances, self.input_centres)

    def centroid(self, output_strengths: np.ndarray) -> np.ndarray:
        """θ (...) in rad: centroid of the output MFs clipped at strengths (..., K) and max-ed."""
        w = np.asarray(output_strengths, dtype=float)
        flat = np.ascontiguousarray(w.reshape(-1, w.shape[-1]))
        out = np.empty(len(flat))
        kernel.centroid_many(flat, np.array(self.output_centres), out)
        return out.reshape(w.shape[:-1])


def _memberships(values: np.ndarray, centres: tuple[float, ...]) -> np.ndarray:
    v = np.asarray(values, dtype=float)
    out = np.empty((v.size, len(centres)))
    kernel.memberships_many(np.ascontiguousarray(v.ravel()), np.array(centres), out)
    return out.reshape(*v.shape, len(centres))


class FuzzyController:
    """One rule set (R, 6) as a steering controller: distances (..., 5) m -> θ (...) rad."""

    def __init__(self, rules: object, system: FuzzySystem | None = None) -> None:
        self.system = system or FuzzySystem()
        self.rules = validate_rule_set(rules, self.system.n_input_mfs, self.system.n_output_mfs)

    def _flat(self, distances: np.ndarray) -> np.ndarray:
        d = np.asarray(distances, dtype=float)
        if d.shape[-1:] != (N_SENSORS,):
            raise ValueError(f"distances must have shape (..., {N_SENSORS}), got {d.shape}")
        return np.ascontiguousarray(d.reshape(-1, N_SENSORS))

    def strengths(self, distances: np.ndarray) -> np.ndarray:
        """Firing strengths (..., R) of distances (..., 5), before the cut-off."""
        flat = self._flat(distances)
        out = np.empty((len(flat), len(self.rules)))
        kernel.strengths_many(self.rules, flat, np.array(self.system.input_centres), out)
        return out.reshape(*np.shape(distances)[:-1], len(self.rules))

    def steer(self, distances: np.ndarray) -> np.ndarray:
        """Steering angle θ (...) in rad, + = clockwise, within the output range [-π, π]."""
        flat = self._flat(distances)
        out = np.empty(len(flat))
        s = self.system
        kernel.steer_many(
            self.rules, flat, np.array(s.input_centres), np.array(s.output_centres), s.cutoff, out
        )
        return out.reshape(np.shape(distances)[:-1])
