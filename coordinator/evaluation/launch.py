"""Starting the zenoh side of a run: the session, the embedded local workers, the router, listings.

With no zenoh flags, ``animat evolve`` is self-contained: its session listens on
a free loopback port and it starts ``--workers N`` worker processes (fresh
interpreters: zenoh sessions do not survive fork) that connect to it; it stops
them at the end. With ``--connect`` or a zenoh config it joins that network.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time

import msgpack
import zenoh

from coordinator.evaluation import routing
from coordinator.evaluation.dispatch import EvaluationError, ZenohEvaluator
from coordinator.evaluation.evaluate import TrialSpec
from shared import zenoh_config
from shared.protocol import DEFAULT_NAMESPACE, WorkerInfo, alive_pattern, info_key


def free_loopback_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_local_workers(n: int, endpoint: str, namespace: str) -> list[subprocess.Popen]:
    """``n`` worker processes connecting to ``endpoint`` (client mode, loopback).

    They drain and exit when told (SIGTERM) or when their parent, the coordinator, dies.
    """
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
                "--quiet",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            start_new_session=True,  # a Ctrl-C reaches the coordinator only; it stops its workers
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
    routing.add_arguments(p)
    zenoh_config.add_arguments(p)


class WorkerPool:
    """A zenoh session and, without zenoh flags, its embedded local workers; evaluators share it.

    Several runs in flight at once (``animat experiment``) each take an evaluator
    of their own on the one session: every evaluator sees every worker.
    """

    def __init__(self, args: argparse.Namespace, stop, say) -> None:
        self.args = args
        self.stop = stop
        self.say = say
        self.processes: list[subprocess.Popen] = []
        self.waiting = None
        if zenoh_config.uses_network(args):
            config = zenoh_config.config_from_args(args)
        else:
            endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
            config = zenoh_config.build_config("peer", listen=[endpoint])
        self.session = zenoh_config.open_session(
            config,
            wait=args.wait_router,
            what="coordinator",
            stop=stop,
            longer="--wait-router S waits longer",
        )
        self.reachable = zenoh_config.reachable_at(config)
        """Where another process on this host joins the pool's network (``animat monitor RUN``)."""
        if not zenoh_config.uses_network(args):
            n = args.workers or os.cpu_count() or 1
            self.processes = start_local_workers(n, endpoint, args.namespace)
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
        self, spec: TrialSpec, evaluate_on: str = "sim", on_close=lambda: None, max_inflight: int = 2
    ) -> ZenohEvaluator:
        """An evaluator of ``spec``'s trials on this pool's workers of kind ``evaluate_on`` (sim, robot,
        or any), with at most ``max_inflight`` queries at each worker; closing it leaves the pool open."""
        args = self.args
        return ZenohEvaluator(
            self.session,
            spec,
            args.namespace,
            max_inflight=max_inflight,
            batch_size=args.batch_size,
            timeout=args.timeout,
            wait_workers=args.wait_workers,
            stop=self.stopped,
            say=self.say,
            on_close=on_close,
            waiting=self.waiting,
            kinds=routing.kinds_for(evaluate_on),
            timeouts=routing.timeouts_from(args),
        )

    def close(self) -> None:
        stop_processes(self.processes)
        self.session.close()


def start_zenoh_evaluator(
    args: argparse.Namespace,
    spec: TrialSpec,
    stop,
    say,
    evaluate_on: str = "sim",
    reachable=None,
) -> ZenohEvaluator:
    """The run's zenoh evaluator: embedded local workers unless zenoh flags name a network.

    It sends work only to workers of the kind ``evaluate_on`` (sim, robot, or any).
    ``reachable``, if given, is called with :func:`shared.zenoh_config.reachable_at` once the
    session is open.
    """
    pool = WorkerPool(args, stop, say)
    if reachable is not None:
        reachable(pool.reachable)
    return pool.evaluator(spec, evaluate_on, on_close=pool.close)


def list_workers(session: zenoh.Session, namespace: str, timeout: float = 2.0) -> list[dict]:
    """The workers alive now, with what each says of itself (evaluations served, busy)."""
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
        workers.append({**info.__dict__, **status})
    return sorted(workers, key=lambda w: w["worker_id"])


def run_router(args: argparse.Namespace) -> int:
    """A zenoh router (a Python session in router mode) until SIGINT/SIGTERM."""
    listen = args.listen or ([] if args.zenoh_config else ["tcp/127.0.0.1:7447"])
    config = zenoh_config.build_config(
        "router",
        connect=args.connect,
        listen=listen,
        config_file=args.zenoh_config,
        scout=args.scout,
        extra=args.cfg,
    )
    listen = listen or json.loads(config.get_json("listen/endpoints"))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with zenoh_config.open_session(config, wait=0, what="router"):
        print(f"animat router listening on {', '.join(listen)}", flush=True)
        stop.wait()
    return 0
