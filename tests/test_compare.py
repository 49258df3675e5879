"""benchmarks/compare.py: two revisions' benchmarks side by side (figures' values never asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def compare(*args: str, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "benchmarks/compare.py", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def worktrees() -> str:
    return subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "list"], capture_output=True, text=True, check=True
    ).stdout


def test_a_bad_revision_is_one_line_and_fails():
    before = worktrees()
    proc = compare("no-such-revision-xyz", "--only", "trials", timeout=60)
    assert proc.returncode != 0
    assert proc.stdout == ""
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "no-such-revision-xyz" in lines[0]
    assert worktrees() == before


def test_a_bad_second_revision_is_one_line_and_fails():
    proc = compare("HEAD", "no-such-revision-xyz", "--only", "trials", timeout=60)
    assert proc.returncode != 0
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_head_against_the_working_tree_prints_both_columns_and_ratios():
    before = worktrees()
    proc = compare("HEAD", "--repeats", "1", "--quick", "--only", "trials", timeout=600)
    assert proc.returncode == 0, proc.stderr
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    header = next(line for line in proc.stdout.splitlines() if line.startswith("| figure |"))
    assert header.count(f"= {head}") == 2 and "B/A" in header
    rows = [line for line in proc.stdout.splitlines() if line.startswith("| trials: batched run_trials")]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert "(higher is better)" in cells[0]
    assert all(cells[1:]) and "missing" not in rows[0]
    float(cells[3].split()[0])  # the ratio, then its range over rounds
    assert "Load average" in proc.stdout and "at end" in proc.stdout
    assert worktrees() == before  # the temporary worktree is gone
