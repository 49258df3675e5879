"""Where a run's trials go: which worker kinds evaluate it, and how long a query may take per kind.

A worker announces its kind in its liveliness token (docs/protocol.md §1):
``sim`` (the simulator) or ``robot`` (a real robot, or ``animat robot-sim`` behind
one). A run evaluates on one kind or on any (``[run] evaluate_on``); the
dispatcher sends nothing to a worker of another kind. A robot trial runs in
real time, plus the robot's reset, so each kind has its own query timeout.
"""

from __future__ import annotations

import argparse

from shared.protocol import describe_arena

EVALUATE_ON = ("sim", "robot", "any")
"""``[run] evaluate_on`` / ``--evaluate-on``: the worker kind that evaluates a run's candidates."""

VALIDATE_ON = ("robot",)
"""``[run] validate_on`` / ``--validate-on``: the worker kind that re-runs the best rule set."""


def kinds_for(evaluate_on: str) -> frozenset[str] | None:
    """The worker kinds a run evaluating on ``evaluate_on`` uses; None: every kind."""
    return None if evaluate_on == "any" else frozenset({evaluate_on})


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags for worker kinds and per-kind timeouts (``animat evolve``, ``animat experiment``)."""
    g = parser.add_argument_group("worker kinds (docs/robot.md)")
    g.add_argument(
        "--evaluate-on",
        choices=EVALUATE_ON,
        help="the kind of worker that evaluates the run: sim, robot or any (default sim; [run] evaluate_on)",
    )
    g.add_argument(
        "--sim-timeout",
        type=float,
        metavar="S",
        help="seconds per query to a sim worker (default 30 + 0.01 x candidates x max_steps / 2000)",
    )
    g.add_argument(
        "--robot-timeout",
        type=float,
        metavar="S",
        help="seconds per query to a robot worker (default candidates x (2 x max_steps x dt + 300))",
    )


def add_validation_arguments(parser: argparse.ArgumentParser) -> None:
    """``animat evolve``'s flags for validation on a robot (coordinator/evaluation/validate.py)."""
    g = parser.add_argument_group("validation on a robot (docs/config.md)")
    g.add_argument(
        "--validate-on",
        choices=VALIDATE_ON,
        help="every --validate-every generations, re-run the best rule set on a worker of this kind "
        "and append sim D against its D to validation.jsonl (default: no validation; [run] validate_on)",
    )
    g.add_argument(
        "--validate-every",
        type=int,
        metavar="K",
        help="validate at generations 0, K, 2K, ... and the last (default 10; [run] validate_every)",
    )
    g.add_argument(
        "--validate-wait",
        type=float,
        default=300.0,
        metavar="S",
        help="at the run's end, wait at most S seconds for validations still out (default 300)",
    )


def worker_activity(worker: dict) -> str:
    """What a worker does now, from its ``info`` reply: a robot's name, state and trial progress.

    A robot worker's info carries ``robot``, ``state`` (idle | resetting | running), ``trial_step``
    and ``trial_max_steps``; any other worker is ``busy`` or ``idle``. A worker announcing an
    arena (``arena``, docs/protocol.md §1) adds where it stands: ``r1: idle, in corridor (start left)``.
    """
    if worker.get("kind") == "robot" or "robot" in worker:
        state = str(worker.get("state", "?"))
        text = f"{worker.get('robot', '?')}: {state}"
        step, total = worker.get("trial_step"), worker.get("trial_max_steps")
        if state == "running" and isinstance(step, int) and isinstance(total, int) and total > 0:
            text += f" {step}/{total} ({100 * step / total:.0f} %)"
    else:
        busy = worker.get("busy")
        text = "?" if busy is None else ("busy" if busy else "idle")
    arena = worker.get("arena")
    return f"{text}, in {describe_arena(arena)}" if isinstance(arena, str) and arena else text


def check_reachable(
    evaluate_on: str, in_process: bool, network: bool, validate_on: str | None = None
) -> None:
    """A run on robot workers needs a zenoh network they can join: not --in-process, not the local pool."""
    for flag, kind in (("--evaluate-on", evaluate_on), ("--validate-on", validate_on)):
        if kind != "robot":
            continue
        if in_process:
            raise ValueError(f"{flag} {kind} needs workers over zenoh, not --in-process")
        if not network:
            raise ValueError(
                f"{flag} {kind} needs a zenoh network a robot worker can join "
                "(--connect, --listen or --zenoh-config): the local workers are simulated"
            )
