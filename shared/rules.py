"""Fuzzy rules as data (paper Table 1).

A rule is six integers ``(front, left45, left90, right45, right90, out)``: a
1-based input membership function (MF) id for each distance sensor, in the
sensor order of docs/model.md, and a 1-based output MF id. A rule set is an int
array of shape (R, 6); a batch of rule sets is (B, R, 6).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

FIELDS = ("front", "left45", "left90", "right45", "right90", "out")
N_SENSORS = 5
N_INPUT_MFS = 3
N_OUTPUT_MFS = 17


def validate_rule_set(
    rules: object, n_input_mfs: int = N_INPUT_MFS, n_output_mfs: int = N_OUTPUT_MFS
) -> np.ndarray:
    """Return ``rules`` as an int64 array (R, 6), or raise ValueError naming the bad rule/field."""
    arr = np.asarray(rules)
    if arr.dtype.kind not in "iu":
        raise ValueError(f"rule set must hold integer MF ids, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != len(FIELDS) or arr.shape[0] == 0:
        raise ValueError(f"rule set must have shape (R, 6) with R >= 1, got {arr.shape}")
    arr = arr.astype(np.int64)
    limits = np.array([n_input_mfs] * N_SENSORS + [n_output_mfs])
    bad = np.argwhere((arr < 1) | (arr > limits))
    if len(bad):
        r, f = bad[0]
        raise ValueError(f"rule {r}, field {FIELDS[f]}: MF id {arr[r, f]} out of range 1..{limits[f]}")
    return arr


def validate_rule_sets(
    rule_sets: object, n_input_mfs: int = N_INPUT_MFS, n_output_mfs: int = N_OUTPUT_MFS
) -> np.ndarray:
    """Return ``rule_sets`` as int64 (B, R, 6), validating each rule set (checked as one array)."""
    arr = np.asarray(rule_sets)
    if arr.ndim != 3:
        raise ValueError(f"rule sets must have shape (B, R, 6), got {arr.shape}")
    limits = np.array([n_input_mfs] * N_SENSORS + [n_output_mfs])
    if (
        arr.dtype.kind not in "iu"
        or arr.shape[1:2] == (0,)
        or arr.shape[2] != len(FIELDS)
        or ((arr < 1) | (arr > limits)).any()
    ):
        for b in range(arr.shape[0]):
            try:
                validate_rule_set(arr[b], n_input_mfs, n_output_mfs)
            except ValueError as exc:
                raise ValueError(f"rule set {b}: {exc}") from None
    return arr.astype(np.int64, copy=False)


def random_rule_set(
    rng: np.random.Generator,
    n_rules: int,
    n_input_mfs: int = N_INPUT_MFS,
    n_output_mfs: int = N_OUTPUT_MFS,
    size: tuple[int, ...] = (),
) -> np.ndarray:
    """Uniformly random MF ids: int64 array ``size + (n_rules, 6)``."""
    shape = (*size, n_rules)
    inputs = rng.integers(1, n_input_mfs + 1, size=(*shape, N_SENSORS))
    outputs = rng.integers(1, n_output_mfs + 1, size=(*shape, 1))
    return np.concatenate([inputs, outputs], axis=-1).astype(np.int64)


def load_rule_set(
    path: str | Path, n_input_mfs: int = N_INPUT_MFS, n_output_mfs: int = N_OUTPUT_MFS
) -> np.ndarray:
    """Read a rule set JSON file: ``{"fields": [...], "rules": [[...], ...], ...}`` (as a run's
    best.json), or a bare list of rules."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: no such rule set file") from None
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a rule set JSON file (binary content)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    rules = doc.get("rules") if isinstance(doc, dict) else doc
    if rules is None:
        raise ValueError(f"{path}: missing field 'rules'")
    try:
        _check_json_rules(rules)
        return validate_rule_set(np.asarray(rules), n_input_mfs, n_output_mfs)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _check_json_rules(rules: object) -> None:
    """A ValueError naming the first rule of a JSON rule list that is not 6 integer MF ids."""
    if not isinstance(rules, list) or not rules:
        raise ValueError("'rules' must be a non-empty list of rules")
    for i, rule in enumerate(rules):
        if not isinstance(rule, list) or len(rule) != len(FIELDS):
            raise ValueError(f"rule {i}: expected {len(FIELDS)} MF ids ({', '.join(FIELDS)}), got {rule!r}")
        for field, mf in zip(FIELDS, rule):
            if isinstance(mf, bool) or not isinstance(mf, int):
                raise ValueError(f"rule {i}, field {field}: MF id must be an integer, got {json.dumps(mf)}")
