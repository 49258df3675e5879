"""A run directory on disk: what a run records, and the checkpoint it resumes from.

Layout::

    config.json          the full resolved configuration (maze included)
    generations.jsonl    one JSON record per generation
    best.json            the best rule set ever found, with its trial's summary
    best_trajectory.npy  its trajectory, float32 (steps, 3): x m, y m, heading rad
    adequate.json, adequate.npy   the first adequate rule set (if one was found) and its trajectory
    generations/NNNN.json, NNNN.npy   the best rule set of generation NNNN and its trajectory
    checkpoint.msgpack   engine and run state after the last finished generation
    quarantine.jsonl     workers quarantined in the run: {"worker", "reason", "generation", "time"} (Unix s);
                         kept on resume
    validation.jsonl     with [run] validate_on: one JSON record per validation on a robot
                         (coordinator/evaluation/validate.py); kept on resume
    network.json         the zenoh network flags the run started with (``connect``, ``listen``, ``namespace``,
                         ``zenoh_config``, ``tls`` ...; files as absolute paths), which ``--resume`` reuses
                         unless given others; absent for a run on local workers or in-process; mode 0600
    .lock                locked (lockf) by the process running the run, so no two run it at once
    endpoint.json        while a run on zenoh runs: where its network is reached (``connect``
                         endpoints), its ``namespace`` and ``run`` id (and ``tls``: the coordinator's
                         certificate bundle, in secure mode), for ``animat monitor/workers RUN``;
                         mode 0600 (its owner's only)

Every file but the .jsonl logs is written to a temporary name, fsynced and
renamed, so a crash leaves the old or the new version, never a torn one; the
logs are appended and fsynced a line at a time, and a torn last line is
dropped on reading (the checkpoint, not the log, decides where a
resumed run continues).
"""

from __future__ import annotations

import errno
import fcntl
import io
import json
import os
import time
from pathlib import Path

import msgpack
import numpy as np

from shared.rules import FIELDS
from shared.sim import TrialResult

CHECKPOINT_VERSION = 3
"""2: the engines' mutation draws changed (geometric gaps); 3: a Mich1 engine keeps per-rule strength."""


def atomic_write(path: Path, data: bytes, mode: int | None = None) -> None:
    """Write ``data`` to ``path`` via a fsynced temporary file and a rename; ``mode``: its permissions
    (set before any byte is written), else the umask's."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        if mode is not None:
            os.fchmod(f.fileno(), mode)
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _npy_bytes(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def trial_summary(result: TrialResult) -> dict:
    """A TrialResult's scalar fields and activity as JSON-able data."""
    return {
        "distance": result.distance,
        "fitness": result.fitness,
        "collided": result.collided,
        "steps": result.steps,
        "seed": result.seed,
        "activity": result.activity.tolist(),
    }


def _read_log(path: Path) -> list[dict]:
    """The JSON lines of ``path`` (none if it does not exist); a torn last line is dropped."""
    if not path.exists():
        return []
    lines = [line for line in path.read_text().splitlines() if line]
    records = []
    for i, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if i < len(lines) - 1:
                raise ValueError(f"{path}: line {i + 1} is not JSON") from None
    return records


def _append_log(path: Path, record: dict) -> None:
    """Append one JSON line to ``path`` and fsync it."""
    with open(path, "a") as f:
        f.write(json.dumps(record, allow_nan=False) + "\n")
        f.flush()
        os.fsync(f.fileno())


class RunDirectory:
    """The files of one run (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._lock: int | None = None

    def lock(self) -> None:
        """Hold the directory for this process until it exits, or fail if another process holds it.

        A POSIX record lock: it belongs to the process, so a second RunDirectory on the
        same path in the same process (a resume after a run) shares it.
        """
        if self._lock is not None:
            return
        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path / ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EACCES, errno.EAGAIN):
                raise
            os.close(fd)
            raise ValueError(f"{self.path} is in use by another animat evolve") from None
        self._lock = fd

    def in_use(self) -> bool:
        """Whether a process holds the directory's lock now (a coordinator is running the run).

        For other processes (monitor, workers): probing closes the descriptor, which would drop a
        lock this process itself held.
        """
        try:
            fd = os.open(self.path / ".lock", os.O_RDWR)
        except FileNotFoundError:
            return False
        try:
            fcntl.lockf(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno in (errno.EACCES, errno.EAGAIN):
                return True
            raise
        finally:
            os.close(fd)  # closing drops a lock this probe took
        return False

    @property
    def endpoint_path(self) -> Path:
        return self.path / "endpoint.json"

    def write_endpoint(self, doc: dict) -> None:
        """Readable by its owner only: it says where the run's network is reached."""
        atomic_write(self.endpoint_path, (json.dumps(doc) + "\n").encode(), mode=0o600)

    def clear_endpoint(self) -> None:
        self.endpoint_path.unlink(missing_ok=True)

    def endpoint(self) -> dict:
        """Where the run's network is reached while it runs; a ValueError says why there is none."""
        self.config()  # a run directory at all?
        if not self.in_use():
            done = len(self.records())
            raise ValueError(
                f"{self.path}: no animat evolve is running it now ({done} generation{'s' * (done != 1)} "
                f"recorded; see them with: animat plot {self.path})"
            )
        try:
            return json.loads(self.endpoint_path.read_text())
        except FileNotFoundError:
            raise ValueError(
                f"{self.path}: its run evaluates in-process (or is starting): no network to watch"
            ) from None

    def check_unused(self, probe: bool = False) -> None:
        """Refuse (ValueError) a directory that holds a run that finished a generation; with
        ``probe`` (a process that does not hold the lock), one that a coordinator is running too."""
        if probe and self.in_use():
            raise ValueError(f"{self.path} is in use by another animat evolve")
        if (self.path / "config.json").exists() and self.started():
            raise ValueError(f"{self.path} already holds a run: resume it with --resume, or choose --out")

    def started(self) -> bool:
        """Whether a run here has finished a generation (a checkpoint or a record exists)."""
        return self.checkpoint_path.exists() or bool(self.records())

    @property
    def checkpoint_path(self) -> Path:
        return self.path / "checkpoint.msgpack"

    @property
    def generations_path(self) -> Path:
        return self.path / "generations.jsonl"

    @property
    def validation_path(self) -> Path:
        return self.path / "validation.jsonl"

    def create(self, config: dict) -> None:
        """Start a new run here; refuses a directory that holds a run that finished a generation.

        A directory whose run never finished one (its start failed) is started afresh.
        """
        self.lock()
        self.check_unused()
        for stale in [*self.path.glob("*.json"), *self.path.glob("*.npy"), *self.path.glob("generations/*")]:
            stale.unlink()  # what a start that failed before its first record left
        self.validation_path.unlink(missing_ok=True)
        self.quarantine_path.unlink(missing_ok=True)
        (self.path / "generations").mkdir(parents=True, exist_ok=True)
        atomic_write(
            self.path / "config.json", (json.dumps(config, indent=1, allow_nan=False) + "\n").encode()
        )
        self.generations_path.write_text("")

    def config(self) -> dict:
        try:
            return json.loads((self.path / "config.json").read_text())
        except FileNotFoundError:
            raise ValueError(f"{self.path}: not a run directory (no config.json)") from None

    def records(self) -> list[dict]:
        """The generation records written so far (a torn last line, from a crash mid-append, is dropped)."""
        return _read_log(self.generations_path)

    def append_record(self, record: dict) -> None:
        _append_log(self.generations_path, record)

    @property
    def quarantine_path(self) -> Path:
        return self.path / "quarantine.jsonl"

    def append_quarantine(self, worker_id: str, reason: str, generation: int) -> None:
        """Record that ``worker_id`` gets no more work in this run (kept across resumes)."""
        doc = {"worker": worker_id, "reason": reason, "generation": generation, "time": time.time()}
        _append_log(self.quarantine_path, doc)

    def quarantined(self) -> dict[str, str]:
        """The workers quarantined so far in this run: id -> reason."""
        return {q["worker"]: q["reason"] for q in _read_log(self.quarantine_path)}

    def validations(self) -> list[dict]:
        """The validation records written so far (validation.jsonl; none if the run validates nothing)."""
        return _read_log(self.validation_path)

    def append_validation(self, record: dict) -> None:
        _append_log(self.validation_path, record)

    def keep_records_before(self, generation: int) -> None:
        """Drop records of generations >= ``generation`` (written after the last checkpoint)."""
        kept = [r for r in self.records() if r["generation"] < generation]
        atomic_write(
            self.generations_path, "".join(json.dumps(r, allow_nan=False) + "\n" for r in kept).encode()
        )

    def save_rule_set(self, stem: str, rules: np.ndarray, result: TrialResult, **meta: object) -> None:
        """``stem``.json (rules + trial summary) and its trajectory as a .npy beside it."""
        doc = {
            "fields": list(FIELDS),
            "rules": np.asarray(rules).tolist(),
            **meta,
            "trial": trial_summary(result),
        }
        atomic_write(self.path / f"{stem}.json", (json.dumps(doc, allow_nan=False) + "\n").encode())
        trajectory_name = "best_trajectory.npy" if stem == "best" else f"{stem}.npy"
        atomic_write(self.path / trajectory_name, _npy_bytes(result.trajectory))

    def write_checkpoint(self, state: dict) -> None:
        atomic_write(
            self.checkpoint_path, msgpack.packb({"version": CHECKPOINT_VERSION, **state}, use_bin_type=True)
        )

    def read_checkpoint(self) -> dict | None:
        """The last checkpoint, or None before the first generation finished."""
        if not self.checkpoint_path.exists():
            return None
        try:
            state = msgpack.unpackb(self.checkpoint_path.read_bytes(), raw=False, strict_map_key=False)
        except (ValueError, msgpack.UnpackException) as exc:
            raise ValueError(f"{self.checkpoint_path}: not a readable checkpoint ({exc})") from None
        if not isinstance(state, dict):
            raise ValueError(f"{self.checkpoint_path}: not a readable checkpoint (not a map)")
        if state.get("version") != CHECKPOINT_VERSION:
            raise ValueError(
                f"{self.checkpoint_path}: checkpoint version {state.get('version')} not supported "
                f"(this animat resumes version {CHECKPOINT_VERSION} exactly; start the run afresh)"
            )
        return state
