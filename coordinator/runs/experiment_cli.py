"""``animat experiment`` and ``animat report``: their flags and handlers."""

from __future__ import annotations

import argparse
import signal
import sys
import time
from collections.abc import Callable

from coordinator.evaluation import routing
from coordinator.evaluation.launch import add_pool_arguments
from coordinator.flags import check_flags, pool_options
from shared import zenoh_config
from worker.serve import MAX_QUEUED


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiment",
        help="run every arm of an experiment spec on every seed, many runs at once, and report",
        description="Run an experiment spec (docs/experiments.md): each arm on each seed is a run "
        "directory DIR/runs/ARM-seedS; DIR/report.md, report.json and figures summarize them.",
    )
    p.add_argument(
        "spec", nargs="?", metavar="SPEC", help="spec TOML file, or a built-in spec: paper, paper-params"
    )
    p.add_argument("--out", metavar="DIR", help="experiment directory (default: experiments/NAME-TIME)")
    p.add_argument("--resume", metavar="DIR", help="continue the experiment in DIR (keeps finished runs)")
    p.add_argument(
        "--jobs",
        type=int,
        metavar="K",
        help=f"runs in flight at once (default: 1 in-process, else 4 per worker, at most {MAX_QUEUED}, a "
        "worker's default queue)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar or per-run lines; only the summary")
    add_pool_arguments(p)
    p.set_defaults(func=cmd_experiment)

    p = sub.add_parser(
        "report",
        help="rebuild an experiment's report.md, report.json and figures from its run directories",
    )
    p.add_argument("dir", metavar="DIR", help="experiment directory")
    p.set_defaults(func=cmd_report)


def _default_jobs(args: argparse.Namespace, pool) -> int:
    """--jobs, else 1 in-process, else 4 runs per worker (local, or alive on the network now), at most
    a worker's queue (MAX_QUEUED): each run keeps one query at every worker, and a worker answers
    queries beyond its queue "busy", which makes a run give the worker up."""
    from shared.protocol import alive_pattern

    if args.jobs:
        return args.jobs
    if pool is None:
        return 1
    if pool.processes:
        return min(MAX_QUEUED, 4 * len(pool.processes))
    replies = pool.session.liveliness().get(alive_pattern(args.namespace), timeout=2)
    return min(MAX_QUEUED, 4 * max(1, sum(r.ok is not None for r in replies)))


def cmd_experiment(args: argparse.Namespace) -> int:
    from coordinator.evaluation.evaluate import InProcessEvaluator
    from coordinator.runs import experiment_spec
    from coordinator.runs.evolve import StopFlag, trial_spec
    from coordinator.runs.experiment import Experiment, budget, run_all
    from coordinator.runs.experiment_progress import ExperimentProgress
    from coordinator.runs.session import record_network, restore_network, stop_on_signals

    check_flags(
        args,
        positive=("workers", "batch_size", "timeout", "sim_timeout", "robot_timeout", "jobs"),
        non_negative=("wait_workers", "wait_router"),
    )
    if args.resume:
        if args.spec:
            raise ValueError("give a SPEC or --resume DIR, not both (a resumed experiment keeps its spec)")
        exp = Experiment.open(args.resume)
        restore_network(exp.path, args, lambda message: print(message, file=sys.stderr))
        _check_arms(exp.arms.values(), args)
    else:
        if not args.spec:
            raise ValueError("give a SPEC (a TOML file, or paper / paper-params), or --resume DIR")
        spec = experiment_spec.load(args.spec, {"evaluate_on": args.evaluate_on})
        _check_arms(spec.arms, args)  # before the directory is made
        out = args.out or f"experiments/{spec.name}-{time.strftime('%Y%m%d-%H%M%S')}"
        exp = Experiment.create(out, spec)
        record_network(exp.path, args)
    arms = {name: len(exp.seeds) for name in exp.arms}
    budgets = {name: budget(arm) for name, arm in exp.arms.items()}
    done = {name: len(exp.finished(name)) for name in exp.arms}
    pool = None
    started = time.monotonic()
    with stop_on_signals(StopFlag()) as stop:
        try:
            with ExperimentProgress(arms, budgets, done, quiet=args.quiet) as progress:
                n_runs = len(exp.seeds) * len(exp.arms)
                progress.say(
                    f"experiment {exp.name}: {len(exp.arms)} arms x {len(exp.seeds)} seeds = {n_runs} runs, "
                    f"{sum(done.values())} already finished; directory {exp.path}"
                )
                if args.in_process:

                    def make_evaluator(config, run, quarantine):
                        return InProcessEvaluator(trial_spec(config))
                else:
                    from coordinator.evaluation.launch import WorkerPool

                    pool = WorkerPool(pool_options(args), lambda: stop.requested, _once(progress.say))

                    def make_evaluator(config, run, quarantine):
                        return pool.evaluator(
                            trial_spec(config),
                            config.run.evaluate_on,
                            max_inflight=1,
                            run_id=run_id(exp, run, args),
                            quarantined=quarantine.known(),
                            on_quarantine=quarantine,
                        )

                jobs = _default_jobs(args, pool)
                progress.say(f"{jobs} runs in flight at once")
                if pool is not None and jobs > MAX_QUEUED:
                    progress.say(
                        f"warning: --jobs {jobs} keeps more queries at each worker than its default queue of "
                        f"{MAX_QUEUED}: start the workers with --max-queued {jobs} or more"
                    )
                hooks = _Hooks(exp, progress, pool, args.namespace, lambda run: run_id(exp, run, args))
                ends = run_all(
                    exp,
                    make_evaluator,
                    jobs,
                    stop,
                    on_start=hooks.start,
                    on_generation=hooks.generation,
                    on_end=hooks.end,
                )
        finally:
            if pool is not None:
                pool.close()
    wall = time.monotonic() - started
    if stop.requested:
        finished = sum(len(exp.finished(name)) for name in exp.arms)
        print(
            f"animat: stopped with {finished} of {len(exp.runs())} runs finished; "
            f"resume with: animat experiment --resume {exp.path}",
            file=sys.stderr,
        )
        return 128 + (stop.signal or signal.SIGINT)
    from coordinator.results.report import write_report  # scipy.stats: a second or two to import

    written = write_report(exp.path)
    errors = {e.arm: e.detail for e in ends if e.state == "failed"}
    ran = sum(e.state == "finished" for e in ends)
    trials = progress.trials_now
    print(
        f"experiment {exp.name}: {ran} runs in {wall:.1f} s ({trials} trials, "
        f"{trials / max(wall, 1e-9):,.0f} trials/s); report {written[1]}"
    )
    for arm, error in errors.items():
        print(f"animat: arm {arm} failed: {error}", file=sys.stderr)
    return 1 if errors else 0


def _check_arms(arms, args: argparse.Namespace) -> None:
    """Refuse, before any run, an arm whose runs the flags cannot evaluate, or that validates on a
    robot: an experiment's many runs at once would queue their validations at the one robot, and its
    report does not read them (validate a run of ``animat evolve`` instead)."""
    network = zenoh_config.uses_network(args)
    for arm in arms:
        s = arm.config(0).run
        if s.validate_on is not None:
            raise ValueError(
                f"arm {arm.name}: run.validate_on: an experiment does not validate on a robot "
                "(drop validate_on; animat evolve --validate-on validates one run)"
            )
        routing.check_reachable(s.evaluate_on, args.in_process, network)


def run_id(exp, run: str, args: argparse.Namespace) -> str:
    """The zenoh id of an experiment's run: the experiment directory's name and the run's (after the
    coordinator certificate's common name in secure mode)."""
    from shared import zenoh_config
    from shared.protocol import run_id_for

    return run_id_for(f"{exp.path.name}.{run}", zenoh_config.run_owner(args))


def _once(say):
    """``say`` each distinct message once: every run's evaluator says the same things of the pool."""
    said: set[str] = set()

    def say_once(message: str) -> None:
        if message not in said:
            said.add(message)
            say(message)

    return say_once


class _Hooks:
    """The progress display and, on zenoh, each run's :class:`RunPublisher` (so ``animat monitor``
    follows an experiment's runs, as ``EXPERIMENT.ARM-seedS``)."""

    def __init__(self, exp, progress, pool, namespace: str, run_id: Callable[[str], str]) -> None:
        self.exp, self.progress, self.pool, self.namespace = exp, progress, pool, namespace
        self.run_id = run_id
        self.publishers: dict = {}

    def start(self, run: str, arm: str, quarantine) -> None:
        self.progress.start(run, arm)
        if self.pool is None:
            return
        from coordinator.evaluation.publish import RunPublisher
        from coordinator.runs.session import about

        publisher = RunPublisher(
            self.pool.session,
            self.namespace,
            self.run_id(run),
            about(self.exp.arms[arm].config(0)),
        )
        quarantine.publish_to(publisher)
        self.publishers[run] = publisher

    def generation(self, run: str, record: dict) -> None:
        self.progress.generation(run, record)
        if run in self.publishers:
            self.publishers[run].record(record)

    def end(self, end) -> None:
        self.progress.end(end)
        publisher = self.publishers.pop(end.run, None)
        if publisher is not None:
            extra = {"error": end.detail} if end.state == "failed" else {}
            publisher.status(end.state, **extra)
            publisher.close()


def cmd_report(args: argparse.Namespace) -> int:
    from coordinator.results.report import write_report

    for path in write_report(args.dir):
        print(f"wrote {path}")
    return 0
