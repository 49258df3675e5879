"""An experiment's figures: median best D with its IQR band per arm, and the ECDF of trials to adequate.

Arms on the same maze and start share a row of panels. The curves are of the
best-so-far D (the best of all generations up to each one: one Mich1 trial a
generation makes the generation's own best too noisy to read); a run that
stopped early (until_adequate, target_fitness) keeps its last value. The ECDF is
the run-length distribution of evolutionary-computation benchmarking (COCO,
IOHprofiler): the fraction of an arm's runs that had found an adequate rule set
within x trials; runs that never did keep it below 1. An arm none of whose runs
got there is drawn along 0 (the y-axis starts below it) and named so in the legend.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from coordinator.results.figures import _pyplot
from coordinator.results.summary import ArmFigures, ArmRuns

BEST_DISTANCE = "best_distance.png"
TRIALS_TO_ADEQUATE = "trials_to_adequate.png"


def _groups(arms: list[ArmFigures]) -> dict[str, list[ArmFigures]]:
    groups: dict[str, list[ArmFigures]] = {}
    for arm in arms:
        if arm.runs:
            groups.setdefault(f"{arm.maze}/{arm.start}", []).append(arm)
    return groups


def best_distance_curves(arm: ArmFigures) -> tuple[np.ndarray, np.ndarray]:
    """(runs, generation limit) best-so-far D after each generation, forward-filled; and the trials
    spent by each generation."""
    limit = max(arm.generation_limit, max(len(r.generation_best) for r in arm.runs))
    d = np.empty((len(arm.runs), limit))
    for i, run in enumerate(arm.runs):
        values = np.maximum.accumulate(run.generation_best)
        d[i, : len(values)] = values
        d[i, len(values) :] = values[-1]
    return d, arm.trials_per_generation * np.arange(1, limit + 1)


def best_distance_figure(arms: list[ArmFigures]):
    """Median best-so-far D with its IQR band per arm, against generations and trials; a row of two
    panels for each maze/start."""
    groups = _groups(arms)
    plt = _pyplot()
    fig, axes = plt.subplots(len(groups), 2, figsize=(11, 3.6 * len(groups)), squeeze=False, dpi=100)
    for (title, group), (ax_g, ax_t) in zip(groups.items(), axes):
        for arm in group:
            d, trials = best_distance_curves(arm)
            q1, med, q3 = np.percentile(d, [25, 50, 75], axis=0)
            gens = np.arange(1, d.shape[1] + 1)
            for ax, x in ((ax_g, gens), (ax_t, trials)):
                (line,) = ax.plot(x, med, label=f"{arm.label} ({len(arm.runs)} runs)")
                ax.fill_between(x, q1, q3, color=line.get_color(), alpha=0.2, lw=0)
        ax_g.set_xlabel("generations")
        ax_t.set_xlabel("trials (log)")
        ax_t.set_xscale("log")
        for ax in (ax_g, ax_t):
            ax.set_ylabel("best-so-far D (m): median, IQR")
            ax.set_title(title)
            ax.grid(alpha=0.3)
        ax_g.legend(
            fontsize="small", loc="upper left", bbox_to_anchor=(0.0, -0.2)
        )  # below: clear of the curves
    fig.tight_layout()
    return fig


def ecdf_figure(arms: list[ArmFigures]):
    """The ECDF of trials to the first adequate rule set per arm, a panel for each maze/start; an arm
    with no adequate run is drawn (dashed, along 0; a second such arm 0.012 below the first, and so on,
    so none hides another) and says so in the legend."""
    groups = _groups(arms)
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(groups), figsize=(5.5 * len(groups), 4), squeeze=False, dpi=100)
    for (title, group), ax in zip(groups.items(), axes[0]):
        top, flat = 1, 0
        for arm in group:
            reached = np.sort([r.trials_to_adequate for r in arm.runs if math.isfinite(r.trials_to_adequate)])
            top = max(top, arm.budget)
            x = np.concatenate([[1], reached, [arm.budget]])
            y = np.concatenate([[0], np.arange(1, len(reached) + 1), [len(reached)]]) / len(arm.runs)
            if not len(reached):  # several arms with none: each a little below the last, all visible
                y = y - 0.012 * flat
                flat += 1
            label = f"{arm.label} ({len(reached)}/{len(arm.runs)}"
            label += ": none adequate)" if not len(reached) else ")"
            style = {"lw": 2.5, "ls": "--", "marker": "|", "markevery": [-1]} if not len(reached) else {}
            ax.step(x, y, where="post", label=label, clip_on=False, **style)
        ax.set_xscale("log")
        ax.set_xlim(1, top)
        ax.set_ylim(
            -0.02 - 0.012 * flat, 1.02
        )  # an arm with no adequate run is drawn along 0, clear of the axis
        ax.set_xlabel("trials (log)")
        ax.set_ylabel("fraction of runs adequate")
        ax.set_title(f"{title}: trials to first adequate (ECDF)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(0.0, -0.2))  # below: clear of the steps
    fig.tight_layout()
    return fig


def save_figures(path: Path, arms: dict[str, ArmRuns]) -> list[str]:
    """Draw both figures into experiment directory ``path``; returns their file names."""
    figures = [a.figures for a in arms.values()]
    if not _groups(figures):
        return []
    plt = _pyplot()
    for name, draw in ((BEST_DISTANCE, best_distance_figure), (TRIALS_TO_ADEQUATE, ecdf_figure)):
        fig = draw(figures)
        fig.savefig(path / name, bbox_inches="tight", pad_inches=0.1)  # the legends below are kept whole
        plt.close(fig)
    return [BEST_DISTANCE, TRIALS_TO_ADEQUATE]
