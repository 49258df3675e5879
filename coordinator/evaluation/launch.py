"""Starting the zenoh side of a run: the session, the embedded local workers, the router, listings.

With no zenoh flags, ``animat evolve`` is self-contained: its session listens on a
Unix socket in a directory only its user can enter (no TCP port at all), and it
starts ``--workers N`` worker processes (fresh interpreters: zenoh sessions do not
survive fork) that connect to it; it stops them at the end. With ``--connect`` or
a zenoh config it joins that network.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import msgpack
import zenoh

from coordinator.evaluation import routing
from coordinator.evaluation.dispatch import EvaluationError, ZenohEvaluator
from coordinator.evaluation.evaluate import TrialSpec
from coordinator.evaluation.verify import VERIFY_SHARE
from shared import secure, zenoh_config
from shared.protocol import DEFAULT_NAMESPACE, WorkerInfo, alive_pattern, info_key, run_key

_SUN_PATH_MAX = 107
"""Longest Unix socket path Linux takes (sockaddr_un's 108 bytes, one for the terminating NUL)."""


def private_endpoint() -> tuple[str, str]:
    """A Unix socket endpoint in a fresh directory that only this user can enter (mode 0700), so no
    other user of the host can connect to it; returns (endpoint, directory)."""
    directory = tempfile.mkdtemp(prefix="animat-")
    path = os.path.join(directory, "zenoh.sock")
    if len(path.encode()) > _SUN_PATH_MAX:
        shutil.rmtree(directory)
        raise ValueError(
            f"{path}: too long for a Unix socket ({len(path.encode())} > {_SUN_PATH_MAX} bytes): "
            "set TMPDIR to a shorter directory"
        )
    return f"unixsock-stream/{path}", directory


def free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_PR_SET_PDEATHSIG = 1
"""Linux prctl(2): the signal a process gets when the thread that forked it ends."""


def _die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` that has the child killed (SIGKILL) when this process dies, from before its
    first instruction: Linux's parent-death signal, set between fork and exec; a child whose parent
    died before that exits at once. None where there is no prctl (not Linux) or when called from a
    thread other than the main one (the signal follows the forking thread, not the process)."""
    if not sys.platform.startswith("linux") or threading.current_thread() is not threading.main_thread():
        return None
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None
    prctl.argtypes = [ctypes.c_int, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong, ctypes.c_ulong]
    prctl.restype = ctypes.c_int
    parent = os.getpid()

    def preexec() -> None:  # in the child, between fork and exec: libc calls only
        prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != parent:  # the parent died before the signal was set: nobody would send it
            os._exit(0)

    return preexec


def start_local_workers(n: int, endpoint: str, namespace: str) -> list[subprocess.Popen]:
    """``n`` worker processes connecting to ``endpoint`` (client mode, loopback).

    They drain and exit when told (SIGTERM); they die with their parent, the coordinator, however
    it ends and at any moment, warm-up included: on Linux by the parent-death signal
    (:func:`_die_with_parent`), elsewhere by ``--exit-with-parent`` once warmed up.
    """
    preexec = _die_with_parent()
    return [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "coordinator.cli",
                "worker",
                "--connect",
                endpoint,
                "--namespace",
                namespace,
                "--id",
                f"local-{os.getpid()}-{i}",
                "--exit-with-parent",
                str(os.getpid()),
                "--quiet",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            start_new_session=True,  # a Ctrl-C reaches the coordinator only; it stops its workers
            preexec_fn=preexec,
        )
        for i in range(n)
    ]


def stop_processes(processes: list[subprocess.Popen], grace: float = 10.0) -> None:
    for p in processes:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace
    for p in processes:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def add_router_arguments(p: argparse.ArgumentParser) -> None:
    """``animat router``'s flags."""
    p.add_argument(
        "--secure",
        metavar="DIR",
        help="mutual TLS and access control with the certificates deploy/make-certs made in DIR "
        "(--listen then defaults to tls/127.0.0.1:7447)",
    )
    p.add_argument(
        "--namespace",
        default=DEFAULT_NAMESPACE,
        help="with --secure: the key prefix it guards (default animat)",
    )
    zenoh_config.add_arguments(p, mode=False, listen_default=zenoh_config.LOCAL_ROUTER)


def add_pool_arguments(p: argparse.ArgumentParser) -> None:
    """The flags that choose where trials run: in-process, local workers, or a zenoh network."""
    p.add_argument("--in-process", action="store_true", help="evaluate inside this process (no zenoh)")
    p.add_argument(
        "--workers", type=int, help="local worker processes when no zenoh network is given (default: cores)"
    )
    p.add_argument(
        "--namespace", default=DEFAULT_NAMESPACE, help="key prefix shared with the workers (default animat)"
    )
    p.add_argument(
        "--wait-workers", type=float, metavar="S", help="fail after S seconds with no worker (default: wait)"
    )
    p.add_argument(
        "--wait-router",
        type=float,
        default=5.0,
        metavar="S",
        help="with zenoh flags: retry reaching the network for S seconds (default 5)",
    )
    p.add_argument("--batch-size", type=int, help="candidates per query (default: the worker's capacity)")
    p.add_argument("--timeout", type=float, metavar="S", help="seconds per query (default: by worker kind)")
    p.add_argument(
        "--verify-share",
        type=float,
        default=VERIFY_SHARE,
        metavar="F",
        help="share of the results of workers on a zenoh network re-evaluated on another worker to check "
        f"them, besides each generation's best (default {VERIFY_SHARE:g}: all; less is cheaper, but a lie "
        "outside the share changes the run until its liar is caught); local workers are trusted",
    )
    routing.add_arguments(p)
    zenoh_config.add_arguments(p)


@dataclass(frozen=True)
class PoolOptions:
    """Where a pool's trials run and how it waits for them: :func:`add_pool_arguments`' flags, typed
    (``coordinator.flags.pool_options`` builds them). ``network``: the zenoh network the flags name,
    None for local workers on a private socket; ``timeouts``: per worker kind, s (a kind left out
    takes its default)."""

    network: zenoh.Config | None = None
    namespace: str = DEFAULT_NAMESPACE
    workers: int | None = None
    wait_workers: float | None = None
    wait_router: float = 5.0
    batch_size: int | None = None
    timeout: float | None = None
    timeouts: dict[str, float] = field(default_factory=dict)
    verify_share: float = VERIFY_SHARE


class WorkerPool:
    """A zenoh session and, without a network named, its embedded local workers; evaluators share it.

    Several runs in flight at once (``animat experiment``) each take an evaluator
    of their own on the one session: every evaluator sees every worker.
    """

    def __init__(self, options: PoolOptions, stop, say) -> None:
        self.options = options
        self.stop = stop
        self.say = say
        self.processes: list[subprocess.Popen] = []
        self.waiting = None
        self.private_dir = None
        if options.network is not None:
            config = options.network
        else:
            endpoint, self.private_dir = private_endpoint()
            config = zenoh_config.build_config("peer", listen=[endpoint])
        try:
            self.session = zenoh_config.open_session(
                config,
                wait=options.wait_router,
                what="coordinator",
                stop=stop,
                longer="--wait-router S waits longer",
            )
        except BaseException:
            self._remove_private_dir()
            raise
        self.reachable = zenoh_config.reachable_at(config)
        """Where another process on this host joins the pool's network (``animat monitor RUN``)."""
        if options.network is None:
            n = options.workers or os.cpu_count() or 1
            self.processes = start_local_workers(n, endpoint, options.namespace)
            say(f"started {n} local worker processes on {endpoint}")
            self.waiting = (
                "waiting for the local workers to start (a machine's first run compiles the simulator)"
            )

    def stopped(self) -> bool:
        if self.stop():
            return True
        if self.processes and all(p.poll() is not None for p in self.processes):
            codes = ", ".join(str(p.returncode) for p in self.processes)
            raise EvaluationError(f"every local worker process exited (exit codes {codes})")
        return False

    def evaluator(
        self,
        spec: TrialSpec,
        evaluate_on: str = "sim",
        on_close=lambda: None,
        max_inflight: int = 2,
        **options,
    ) -> ZenohEvaluator:
        """An evaluator of ``spec``'s trials on this pool's workers of kind ``evaluate_on`` (sim, robot,
        or any), with at most ``max_inflight`` queries at each worker; closing it leaves the pool open.
        options: more keyword arguments of :class:`ZenohEvaluator` (quarantine records)."""
        o = self.options
        return ZenohEvaluator(
            self.session,
            spec,
            o.namespace,
            max_inflight=max_inflight,
            batch_size=o.batch_size,
            timeout=o.timeout,
            wait_workers=o.wait_workers,
            stop=self.stopped,
            say=self.say,
            on_close=on_close,
            waiting=self.waiting,
            kinds=routing.kinds_for(evaluate_on),
            timeouts=o.timeouts,
            verify_share=o.verify_share,
            trust_workers=o.network is None,  # its own local workers, on its own network
            **options,
        )

    def close(self) -> None:
        stop_processes(self.processes)
        self.session.close()
        self._remove_private_dir()

    def _remove_private_dir(self) -> None:
        if self.private_dir is not None:
            shutil.rmtree(self.private_dir, ignore_errors=True)


def start_zenoh_evaluator(
    pool_options: PoolOptions,
    spec: TrialSpec,
    stop,
    say,
    evaluate_on: str = "sim",
    reachable=None,
    **options,
) -> ZenohEvaluator:
    """The run's zenoh evaluator: embedded local workers unless ``pool_options`` name a network.

    It sends work only to workers of the kind ``evaluate_on`` (sim, robot, or any).
    ``reachable``, if given, is called with :func:`shared.zenoh_config.reachable_at` once the
    session is open. options: more keyword arguments of :class:`ZenohEvaluator`.
    """
    pool = WorkerPool(pool_options, stop, say)
    if reachable is not None:
        reachable(pool.reachable)
    return pool.evaluator(spec, evaluate_on, on_close=pool.close, **options)


def list_workers(session: zenoh.Session, namespace: str, timeout: float = 2.0) -> list[dict]:
    """The workers alive now, with what each says of itself (evaluations served, busy) and
    ``quarantined``: {run: reason} of the live runs that quarantined it."""
    workers = []
    for reply in session.liveliness().get(alive_pattern(namespace), timeout=timeout):
        if reply.ok is None:
            continue
        try:
            info = WorkerInfo.from_alive_key(namespace, str(reply.ok.key_expr))
        except ValueError:
            continue
        status: dict = {}
        for r in session.get(info_key(namespace, info.worker_id), timeout=timeout):
            if r.ok is not None:
                status = msgpack.unpackb(r.ok.payload.to_bytes(), raw=False)
        workers.append({**info.__dict__, **status, "quarantined": {}})
    for run, quarantined in _quarantines(session, namespace, timeout).items():
        for w in workers:
            if w["worker_id"] in quarantined:
                w["quarantined"][run] = quarantined[w["worker_id"]]
    return sorted(workers, key=lambda w: w["worker_id"])


def _quarantines(session: zenoh.Session, namespace: str, timeout: float) -> dict[str, dict[str, str]]:
    """Per live run, the workers it quarantined (from its history queryable): run -> {worker: reason}."""
    found = {}
    for reply in session.get(run_key(namespace, "*", "history"), timeout=timeout):
        try:
            doc = json.loads(reply.ok.payload.to_bytes())
            found[str(doc["run"])] = {str(w): str(r) for w, r in dict(doc.get("quarantined", {})).items()}
        except (AttributeError, ValueError, KeyError, TypeError):
            continue  # an error reply or a foreign payload
    return found


def run_router(args: argparse.Namespace) -> int:
    """A zenoh router (a Python session in router mode) until SIGINT/SIGTERM.

    With ``--secure DIR`` (shared.secure): TLS only, a client certificate of DIR's CA required,
    and access control by role for ``--namespace``.
    """
    if args.tls:
        raise ValueError("--tls is for clients; the router takes --secure DIR")
    default = "tls/127.0.0.1:7447" if args.secure else "tcp/127.0.0.1:7447"
    listen = args.listen or ([] if args.zenoh_config else [default])
    config = zenoh_config.build_config(
        "router",
        connect=args.connect,
        listen=listen,
        config_file=args.zenoh_config,
        scout=args.scout,
        extra=args.cfg,
    )
    listen = listen or json.loads(config.get_json("listen/endpoints"))
    secured = ""
    if args.secure:
        plain = [e for e in listen if not e.startswith("tls/")]
        if plain:
            raise ValueError(f"--secure: listen on tls/ endpoints only, not {', '.join(plain)}")
        names = secure.insert_router_security(config, args.secure, args.namespace)
        counts = ", ".join(f"{len(v)} {role}" for role, v in names.items())
        secured = f" (mutual TLS, access control for namespace {args.namespace}: {counts})"
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with zenoh_config.open_session(config, wait=0, what="router"):
        print(f"animat router listening on {', '.join(listen)}{secured}", flush=True)
        stop.wait()
    return 0
