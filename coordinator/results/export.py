"""A rule set as portable fuzzy controllers: fuzzylite's FLL and IEC 61131-7 FCL, and in words.

Both formats carry the MF partitions, product AND, min implication, max
aggregation and the centroid. FLL also carries the cut-off τ (fuzzylite's
``Threshold`` activation); IEC 61131-7 has no cut-off, so the FCL notes it in
a comment and a PLC tool will let sub-τ rules steer slightly.
"""

from __future__ import annotations

from fractions import Fraction
from math import pi

import numpy as np

from shared.fuzzy import FuzzySystem
from shared.rules import FIELDS, N_SENSORS

INPUT_WORDS = {3: ("near", "medium", "far")}
"""Names of the input MFs, left to right, by MF count; other counts use mf1, mf2, ..."""


def input_terms(system: FuzzySystem) -> list[str]:
    n = system.n_input_mfs
    return list(INPUT_WORDS.get(n, [f"mf{k}" for k in range(1, n + 1)]))


def output_terms(system: FuzzySystem) -> list[str]:
    return [f"mf{k:02d}" for k in range(1, system.n_output_mfs + 1)]


def steering_words(theta: float) -> str:
    """A steering angle in rad as words: 'straight', 'steer 3π/8 right', 'steer π left'."""
    if abs(theta) < 1e-9:
        return "straight"
    side = "right" if theta > 0 else "left"
    frac = Fraction(abs(theta) / pi).limit_denominator(64)
    if abs(float(frac) * pi - abs(theta)) > 1e-6:
        return f"steer {abs(theta):.3f} rad {side}"
    num = "" if frac.numerator == 1 else str(frac.numerator)
    den = "" if frac.denominator == 1 else f"/{frac.denominator}"
    return f"steer {num}π{den} {side}"


def rule_words(rule: np.ndarray, system: FuzzySystem) -> str:
    """``IF front IS near AND ... THEN steer 3π/8 right`` (+ θ = clockwise = right)."""
    names = input_terms(system)
    conditions = " AND ".join(f"{FIELDS[s]} IS {names[rule[s] - 1]}" for s in range(N_SENSORS))
    return f"IF {conditions} THEN {steering_words(system.output_centres[rule[N_SENSORS] - 1])}"


def _shape(centres: tuple[float, ...], k: int) -> tuple[float, float, float]:
    """(left foot, peak, right foot) of partition MF k (0-based); the ends mirror their neighbour."""
    c = centres
    left = c[k - 1] if k > 0 else 2 * c[0] - c[1]
    right = c[k + 1] if k < len(c) - 1 else 2 * c[-1] - c[-2]
    return left, c[k], right


def to_fll(rules: np.ndarray, system: FuzzySystem | None = None, name: str = "animat") -> str:
    """fuzzylite FLL text of the controller."""
    system = system or FuzzySystem()
    ic, oc = system.input_centres, system.output_centres
    lines = [f"Engine: {name}", "  description: animat rule set (product AND, cut-off, centroid)"]
    in_names = input_terms(system)
    for field in FIELDS[:N_SENSORS]:
        lines += [
            f"InputVariable: {field}",
            "  enabled: true",
            f"  range: {ic[0]:.6f} {ic[-1]:.6f}",
            "  lock-range: true",
        ]
        for k, term in enumerate(in_names):
            left, peak, right = _shape(ic, k)
            if k == 0:
                lines.append(f"  term: {term} Ramp {right:.6f} {peak:.6f}")
            elif k == len(in_names) - 1:
                lines.append(f"  term: {term} Ramp {left:.6f} {peak:.6f}")
            else:
                lines.append(f"  term: {term} Triangle {left:.6f} {peak:.6f} {right:.6f}")
    lines += [
        "OutputVariable: steer",
        "  description: steering angle in rad, + = clockwise",
        "  enabled: true",
        f"  range: {oc[0]:.9f} {oc[-1]:.9f}",
        "  lock-range: false",
        "  aggregation: Maximum",
        "  defuzzifier: Centroid 10000",
        "  default: 0.000000",
        "  lock-previous: false",
    ]
    for k, term in enumerate(output_terms(system)):
        left, peak, right = _shape(oc, k)
        lines.append(f"  term: {term} Triangle {left:.9f} {peak:.9f} {right:.9f}")
    lines += [
        "RuleBlock: rules",
        "  enabled: true",
        "  conjunction: AlgebraicProduct",
        "  disjunction: none",
        "  implication: Minimum",
        f"  activation: Threshold >= {system.cutoff:.6f}",
    ]
    out_names = output_terms(system)
    for rule in np.asarray(rules):
        conditions = " and ".join(f"{FIELDS[s]} is {in_names[rule[s] - 1]}" for s in range(N_SENSORS))
        lines.append(f"  rule: if {conditions} then steer is {out_names[rule[N_SENSORS] - 1]}")
    return "\n".join(lines) + "\n"


def _fcl_points(centres: tuple[float, ...], k: int, digits: int) -> str:
    """IEC 61131-7 points of partition MF k (0-based): shoulders at the ends, triangles between."""
    left, peak, right = _shape(centres, k)
    if k == 0:
        points = [(peak, 1), (right, 0)]
    elif k == len(centres) - 1:
        points = [(left, 0), (peak, 1)]
    else:
        points = [(left, 0), (peak, 1), (right, 0)]
    return " ".join(f"({x:.{digits}f}, {y})" for x, y in points)


def to_fcl(rules: np.ndarray, system: FuzzySystem | None = None, name: str = "animat") -> str:
    """IEC 61131-7 FCL text of the controller (the cut-off τ is a comment: FCL cannot express it)."""
    system = system or FuzzySystem()
    ic, oc = system.input_centres, system.output_centres
    in_names, out_names = input_terms(system), output_terms(system)
    inputs = FIELDS[:N_SENSORS]
    lines = [f"FUNCTION_BLOCK {name}", "", "VAR_INPUT"]
    lines += [f"    {f} : REAL; (* distance, m *)" for f in inputs]
    lines += [
        "END_VAR",
        "",
        "VAR_OUTPUT",
        "    steer : REAL; (* steering angle, rad, + = clockwise *)",
        "END_VAR",
        "",
    ]
    for f in inputs:
        lines.append(f"FUZZIFY {f}")
        lines += [f"    TERM {term} := {_fcl_points(ic, k, 6)};" for k, term in enumerate(in_names)]
        lines += [f"    RANGE := ({ic[0]:.6f} .. {ic[-1]:.6f});", "END_FUZZIFY", ""]
    lines.append("DEFUZZIFY steer")
    lines += [f"    TERM {term} := {_fcl_points(oc, k, 9)};" for k, term in enumerate(out_names)]
    lines += [
        "    ACCU : MAX;",
        "    METHOD : COG;",
        "    DEFAULT := 0;",
        f"    RANGE := ({oc[0]:.9f} .. {oc[-1]:.9f});",
        "END_DEFUZZIFY",
        "",
        "RULEBLOCK rules",
        "    AND : PROD;",
        "    ACT : MIN;",
        f"    (* animat's cut-off: rules with strength below {system.cutoff:g} take no part; *)",
        "    (* IEC 61131-7 cannot express this, so here they steer a little. *)",
    ]
    for i, rule in enumerate(np.asarray(rules), start=1):
        conditions = " AND ".join(f"{inputs[s]} IS {in_names[rule[s] - 1]}" for s in range(N_SENSORS))
        lines.append(f"    RULE {i} : IF {conditions} THEN steer IS {out_names[rule[N_SENSORS] - 1]};")
    lines += ["END_RULEBLOCK", "", "END_FUNCTION_BLOCK"]
    return "\n".join(lines) + "\n"
