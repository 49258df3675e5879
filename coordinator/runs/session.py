"""What ``animat evolve`` and every run of ``animat experiment`` share around the generation loop.

The signals that stop a run, the description its publisher gives monitors, why it
stopped, its quarantine (``quarantine.jsonl``, kept across resumes) and the
network it ran on (``network.json``, so ``--resume`` joins that network again).
"""

from __future__ import annotations

import argparse
import json
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from coordinator.runs.config import RunConfig
from coordinator.runs.evolve import StopFlag
from coordinator.runs.rundir import RunDirectory, atomic_write
from shared.protocol import DEFAULT_NAMESPACE

STOP_REASONS = {
    "generations": "generation limit",
    "adequate": "adequate rule set",
    "target": "target fitness",
}
"""An :class:`~coordinator.runs.evolve.Outcome` reason (but ``stopped``) in words."""


@contextmanager
def stop_on_signals(stop: StopFlag) -> Iterator[StopFlag]:
    """Within the block SIGINT and SIGTERM set ``stop`` (the run stops between generations) instead
    of raising; the previous handlers come back after it."""

    def on_signal(signum: int, _frame: object) -> None:
        stop.signal = signum

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def about(config: RunConfig) -> dict:
    """What a run's publisher says of it to monitors (docs/protocol.md §8)."""
    return {
        "algorithm": config.run.algorithm,
        "maze": config.maze.name,
        "start": config.run.start or config.maze.default_start,
        "generations": config.run.generations,
    }


class Quarantine:
    """A run's quarantined workers: those its directory records (a resumed run keeps distrusting
    them) and each new one, appended to ``quarantine.jsonl`` with the generation it happened in and
    told to the run's publisher, if it has one."""

    def __init__(self, run_dir: RunDirectory, generation: Callable[[], int]) -> None:
        self.run_dir = run_dir
        self.generation = generation
        self.publisher = None

    def known(self) -> dict[str, str]:
        """The workers quarantined so far in the run: id -> reason."""
        return self.run_dir.quarantined()

    def __call__(self, worker: str, reason: str) -> None:
        self.run_dir.append_quarantine(worker, reason, self.generation())
        if self.publisher is not None:
            self.publisher.quarantined[worker] = reason

    def publish_to(self, publisher) -> None:
        """Tell ``publisher`` (a RunPublisher) the quarantined workers, now and as they come."""
        publisher.quarantined.update(self.known())
        self.publisher = publisher


NETWORK_FILE = "network.json"
NETWORK_FLAGS = {
    "connect": "--connect",
    "listen": "--listen",
    "zenoh_config": "--zenoh-config",
    "mode": "--mode",
    "scout": "--scout",
    "tls": "--tls",
    "cfg": "--cfg",
    "namespace": "--namespace",
}
"""The flags that name a run's zenoh network: args attribute -> flag."""


def _network_given(args: argparse.Namespace) -> dict:
    """The network flags of ``args`` that differ from their defaults (files as absolute paths)."""
    given = {}
    for name in NETWORK_FLAGS:
        value = getattr(args, name, None)
        if not value or (name == "namespace" and value == DEFAULT_NAMESPACE):
            continue
        given[name] = str(Path(value).resolve()) if name in ("zenoh_config", "tls") else value
    return given


def record_network(directory: Path, args: argparse.Namespace) -> None:
    """Keep the network flags a run (or experiment) started with in ``directory``/network.json (none:
    local workers or in-process, and no file)."""
    given = _network_given(args)
    if args.in_process or not given:
        return
    atomic_write(directory / NETWORK_FILE, (json.dumps(given, indent=1) + "\n").encode(), mode=0o600)


def _as_flags(doc: dict) -> str:
    """Recorded network flags as the command line gives them."""
    words = []
    for name, value in doc.items():
        flag = NETWORK_FLAGS.get(name)
        if flag is None:
            continue
        if value is True:
            words.append(flag)
        else:
            words += [f"{flag} {v}" for v in (value if isinstance(value, list) else [value])]
    return " ".join(words)


def restore_network(directory: Path, args: argparse.Namespace, warn: Callable[[str], None]) -> None:
    """On ``--resume``: with no network flags (nor ``--in-process``) given, set ``args``' network
    flags to those ``directory`` recorded; flags given instead override the record. Either way, when
    there is a record, ``warn`` says which network the resumed run uses."""
    path = directory / NETWORK_FILE
    if not path.exists():
        return
    try:
        recorded = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise ValueError(f"{path}: not JSON") from None
    flags = _as_flags(recorded)
    if args.in_process or _network_given(args):
        warn(f"animat: resuming on the network the flags name, not the one {directory} recorded ({flags})")
        return
    for name, value in recorded.items():
        if name in NETWORK_FLAGS:
            setattr(args, name, value)
    warn(f"animat: resuming on the network {directory} recorded: {flags}")
