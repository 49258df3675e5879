"""Figures drawn with matplotlib (the optional ``plot`` extra): mazes and trajectories."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.maze import Maze
from shared.sim import Robot, TrialResult


def _pyplot():
    try:
        import matplotlib
    except ImportError:
        raise SystemExit("animat: drawing needs matplotlib: pip install 'animat[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_maze(ax, maze: Maze) -> None:
    """Walls, obstacles, starts (arrow along the heading) and goal of ``maze`` on axes ``ax``."""
    from matplotlib.patches import Rectangle

    w, h = maze.size
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2, ec="black"))
    for x0, y0, x1, y1 in maze.obstacles:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="0.35", ec="black"))
    arrow = 0.04 * max(w, h)
    for name, (x, y, psi) in maze.starts.items():
        ax.plot(x, y, "o", color="tab:green", ms=6)
        ax.arrow(x, y, arrow * np.cos(psi), arrow * np.sin(psi), width=arrow / 8, color="tab:green")
        ax.annotate(name, (x, y), textcoords="offset points", xytext=(6, 6), color="tab:green")
    if maze.goal is not None:
        ax.plot(*maze.goal, "*", color="tab:orange", ms=12)
    ax.set_xlim(-0.02 * w, 1.02 * w)
    ax.set_ylim(-0.02 * h, 1.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _save(fig, path: str | Path) -> Path:
    path = Path(path)
    fig.savefig(path)
    _pyplot().close(fig)
    return path


def save_maze_figure(maze: Maze, path: str | Path) -> Path:
    """Draw ``maze`` with its starts to an image file (.png, .svg, ...)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
    draw_maze(ax, maze)
    ax.set_title(f"{maze.name} ({maze.size[0]:g} m x {maze.size[1]:g} m)")
    fig.tight_layout()
    return _save(fig, path)


def save_trial_figure(
    maze: Maze,
    start: str | None,
    result: TrialResult,
    path: str | Path,
    title: str,
    robot: Robot | None = None,
    rays: bool = False,
    activity: np.ndarray | None = None,
) -> Path:
    """The paper's figure: maze, trajectory from its start, the end marked (x: a collision).

    rays: draw the five sensor rays at a few points. activity: (steps, R) firing
    strengths; colour each step by its most strongly firing rule.
    """
    plt = _pyplot()
    robot = robot or Robot()
    fig, ax = plt.subplots(figsize=(5.5, 5.5), dpi=100)
    draw_maze(ax, maze)
    x0, y0, psi0 = maze.start_pose(start)
    path_xy = np.vstack([[x0, y0], result.trajectory[:, :2].astype(float)])
    if activity is not None and len(activity):
        dominant = np.where(activity.max(axis=1) > 0, activity.argmax(axis=1), -1)
        top = [int(r) for r in np.unique(dominant[dominant >= 0], return_counts=True)[0]]
        counts = {r: int(np.sum(dominant == r)) for r in top}
        top = sorted(top, key=lambda r: -counts[r])[:8]
        colours = plt.get_cmap("tab10")
        for step in range(len(dominant)):
            r = int(dominant[step])
            colour = colours(top.index(r) % 10) if r in top else "0.7"
            ax.plot(path_xy[step : step + 2, 0], path_xy[step : step + 2, 1], color=colour, lw=1.2)
        for i, r in enumerate(top):
            ax.plot([], [], color=colours(i % 10), label=f"rule {r}")
        ax.plot([], [], color="0.7", label="other / none")
        ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    else:
        ax.plot(path_xy[:, 0], path_xy[:, 1], color="tab:blue", lw=1)
    if rays and len(result.trajectory):
        for row in result.trajectory[np.linspace(0, len(result.trajectory) - 1, 6).astype(int)]:
            x, y, psi = (float(v) for v in row)
            ranges = maze.sense(x, y, psi, robot.sensor_angles, robot.max_range)
            for angle, r in zip(robot.sensor_angles, ranges):
                ax.plot(
                    [x, x + r * np.cos(psi + angle)],
                    [y, y + r * np.sin(psi + angle)],
                    color="tab:red",
                    lw=0.5,
                    alpha=0.6,
                )
    end = path_xy[-1]
    if result.collided:
        ax.plot(*end, "x", color="tab:red", ms=10, mew=2, label="collision")
    else:
        ax.plot(*end, "s", color="tab:purple", ms=6, label="end")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def fitness_labels(runs: list[str]) -> list[str]:
    """Legend labels for run directories: their names, or their paths where names repeat."""
    names = [Path(run).name for run in runs]
    return names if len(set(names)) == len(names) else [str(run) for run in runs]


def draw_reality_gap(ax, label: str, colour, validations: list[dict]) -> None:
    """A run's validation.jsonl: simulator D and robot D of its best rule set against generations."""
    x = [v["generation"] for v in validations]
    sim, robot = [v["sim_distance"] for v in validations], [v["robot_distance"] for v in validations]
    ax.plot(x, sim, "o-", color=colour, lw=1.5, label=f"{label} sim D")
    ax.plot(x, robot, "s--", color=colour, lw=1, label=f"{label} robot D")


def save_fitness_figure(
    runs: dict[str, list[dict]], path: str | Path, validations: dict[str, list[dict]] | None = None
) -> Path:
    """Best / mean / worst fitness per generation and per fitness evaluation, one colour a run.

    validations: per run label, its validation records; if any, a third panel draws the reality gap.
    """
    plt = _pyplot()
    validations = {label: v for label, v in (validations or {}).items() if v}
    panels = 3 if validations else 2
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4), dpi=100, sharey=True)
    colours = plt.get_cmap("tab10")
    for i, (label, records) in enumerate(runs.items()):
        colour = colours(i % 10)
        for ax, key in zip(axes, ("generation", "evaluations")):
            x = [r[key] for r in records]
            ax.plot(x, [r["best"] for r in records], color=colour, lw=1.5, label=f"{label} best")
            ax.plot(x, [r["mean"] for r in records], color=colour, lw=1, ls="--", label=f"{label} mean")
            ax.plot(x, [r["worst"] for r in records], color=colour, lw=0.8, ls=":", label=f"{label} worst")
    axes[0].set_xlabel("generation")
    axes[1].set_xlabel("fitness evaluations (trials)")
    axes[0].set_ylabel("fitness D (m)")
    axes[1].legend(fontsize=7, loc="lower right")
    if validations:
        for i, label in enumerate(runs):
            if label in validations:
                draw_reality_gap(axes[2], label, colours(i % 10), validations[label])
        axes[2].set_xlabel("generation")
        axes[2].set_title("reality gap: the best rule set, simulator D and robot D", fontsize=9)
        axes[2].legend(fontsize=7, loc="lower right")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
