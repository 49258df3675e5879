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


_LABEL_PLACES = [  # offset (points) and alignment beside the start point; the first that fits wins
    ((6, 6), "left", "bottom"),
    ((-6, 6), "right", "bottom"),
    ((6, -6), "left", "top"),
    ((-6, -6), "right", "top"),
    ((0, -9), "center", "top"),
    ((0, 9), "center", "bottom"),
    ((8, -16), "right", "top"),
    ((-8, -16), "left", "top"),
    ((8, 16), "right", "bottom"),
    ((-8, 16), "left", "bottom"),
]


def draw_maze(ax, maze: Maze) -> None:
    """Walls, obstacles, starts (arrow along the heading) and goal of ``maze`` on axes ``ax``.

    Call it on axes of their final size: a start's label goes where it fits inside the walls,
    clear of the obstacles and of the start's arrow.
    """
    from matplotlib.patches import Rectangle

    w, h = maze.size
    ax.set_xlim(-0.02 * w, 1.02 * w)
    ax.set_ylim(-0.02 * h, 1.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=2, ec="black"))
    for x0, y0, x1, y1 in maze.obstacles:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fc="0.35", ec="black"))
    arrow = 0.04 * max(w, h)
    for name, (x, y, psi) in maze.starts.items():
        ax.plot(x, y, "o", color="tab:green", ms=6)
        tip = (x + arrow * np.cos(psi), y + arrow * np.sin(psi))
        ax.arrow(x, y, tip[0] - x, tip[1] - y, width=arrow / 8, color="tab:green")
        pad = arrow / 8
        shaft = (min(x, tip[0]) - pad, min(y, tip[1]) - pad, max(x, tip[0]) + pad, max(y, tip[1]) + pad)
        _label_start(ax, name, (x, y), (w, h), [*map(tuple, maze.obstacles), shaft])
    if maze.goal is not None:
        ax.plot(*maze.goal, "*", color="tab:orange", ms=12)


def _label_start(ax, name: str, at: tuple, size: tuple, blocked: list[tuple]) -> None:
    """Annotate ``at`` with ``name`` at the first place of _LABEL_PLACES inside the walls (``size``
    m) and clear of the ``blocked`` boxes (x0, y0, x1, y1) in m; if none is, where it covers least."""
    renderer = ax.figure.canvas.get_renderer()
    margin = 0.01 * max(size)
    inner = (margin, margin, size[0] - margin, size[1] - margin)
    costs = []
    for offset, ha, va in _LABEL_PLACES:
        label = ax.annotate(
            name, at, textcoords="offset points", xytext=offset, ha=ha, va=va, color="tab:green"
        )
        box = label.get_window_extent(renderer).transformed(ax.transData.inverted())
        box = (box.x0, box.y0, box.x1, box.y1)
        cost = _area(box) - _overlap(box, inner) + sum(_overlap(box, b) for b in blocked)
        if cost <= 0:
            return
        label.remove()
        costs.append(cost)
    offset, ha, va = _LABEL_PLACES[int(np.argmin(costs))]
    ax.annotate(name, at, textcoords="offset points", xytext=offset, ha=ha, va=va, color="tab:green")


def _area(box: tuple) -> float:
    return max(0.0, box[2] - box[0]) * max(0.0, box[3] - box[1])


def _overlap(a: tuple, b: tuple) -> float:
    return _area((max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3])))


def _save(fig, path: str | Path, tight: bool = False) -> Path:
    """``tight``: the file grows to what is drawn (a legend beside the axes is kept whole)."""
    path = Path(path)
    fig.savefig(path, **({"bbox_inches": "tight", "pad_inches": 0.1} if tight else {}))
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
    """:func:`trial_figure` to an image file (.png, .svg, ...)."""
    return _save(
        trial_figure(maze, start, result, title, robot, rays, activity), path, tight=activity is not None
    )


def trial_figure(
    maze: Maze,
    start: str | None,
    result: TrialResult,
    title: str,
    robot: Robot | None = None,
    rays: bool = False,
    activity: np.ndarray | None = None,
):
    """The paper's figure: maze, trajectory from its start, the end marked (x: a collision).

    rays: draw the five sensor rays at a few points. activity: (steps, R) firing
    strengths; colour each step by its most strongly firing rule (legend beside the maze).
    """
    plt = _pyplot()
    robot = robot or Robot()
    fig, ax = plt.subplots(figsize=(7.0 if activity is not None else 5.5, 5.5), dpi=100)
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
        # beside the axes: inside, it would cover starts and obstacles
        ax.legend(
            loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0, fontsize=7, title="most active"
        )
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
    if result.collided:  # not clipped: a collision in a corner is drawn whole
        ax.plot(*end, "x", color="tab:red", ms=10, mew=2, label="collision", clip_on=False, zorder=5)
    else:
        ax.plot(*end, "s", color="tab:purple", ms=6, label="end", clip_on=False, zorder=5)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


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


LENGTH_RATIO = 2
"""Runs whose lengths (generations or trials) differ by more than this factor get a row of panels
each: on one shared axis the shorter would shrink to a sliver of it."""


def save_fitness_figure(
    runs: dict[str, list[dict]], path: str | Path, validations: dict[str, list[dict]] | None = None
) -> Path:
    """:func:`fitness_figure` to an image file (grown to hold the legends beside the panels)."""
    return _save(fitness_figure(runs, validations), path, tight=True)


def _spans_differ(runs: dict[str, list[dict]]) -> bool:
    for key in ("generation", "evaluations"):
        spans = [max(r[key] for r in records) + 1 for records in runs.values()]
        if max(spans) > LENGTH_RATIO * min(spans):
            return True
    return False


def fitness_figure(runs: dict[str, list[dict]], validations: dict[str, list[dict]] | None = None):
    """Fitness per generation (left) and per fitness evaluation (right), one colour a run.

    Each run: its best so far (thick), and each generation's best / mean / worst; a run that
    spends one trial a generation (Mich1) has one per-generation series, that trial's D.
    Runs of lengths that differ more than LENGTH_RATIO-fold get a row each (the D axis shared), so
    a short run is as readable as a long one; else they share one row of panels. The legends sit
    beside the panels, never over a line.
    validations: per run label, its validation records; if any, a third panel draws the reality gap.
    """
    plt = _pyplot()
    from matplotlib.lines import Line2D

    validations = {label: v for label, v in (validations or {}).items() if v}
    panels = 3 if validations else 2
    rows = len(runs) if len(runs) > 1 and _spans_differ(runs) else 1
    fig, grid = plt.subplots(
        rows, panels, figsize=(5 * panels, 4.4 if rows == 1 else 2.8 * rows), dpi=100, sharey=True,
        squeeze=False,
    )  # fmt: skip
    colours = plt.get_cmap("tab10")
    one_trial = False
    for i, (label, records) in enumerate(runs.items()):
        axes = grid[i if rows > 1 else 0]
        colour = colours(i % 10)
        best_so_far = np.maximum.accumulate([r["best"] for r in records])
        single = all(r.get("evaluations_in_generation", 2) == 1 for r in records)
        one_trial |= single
        for ax, key in zip(axes, ("generation", "evaluations")):
            x = [r[key] for r in records]
            ax.plot(x, best_so_far, color=colour, lw=2)
            if single:
                ax.plot(x, [r["best"] for r in records], color=colour, lw=0.7, alpha=0.45)
                continue
            ax.plot(x, [r["best"] for r in records], color=colour, lw=0.9)
            ax.plot(x, [r["mean"] for r in records], color=colour, lw=0.9, ls="--")
            ax.plot(x, [r["worst"] for r in records], color=colour, lw=0.8, ls=":")
        if rows > 1:
            axes[0].set_title(label, fontsize=9, loc="left")
        if label in validations:
            draw_reality_gap(axes[2], label, colour, validations[label])
    for axes in grid:
        axes[0].set_ylabel("fitness D (m)")
        for ax in axes:
            ax.grid(alpha=0.3)
    grid[-1][0].set_xlabel("generation")
    grid[-1][1].set_xlabel("fitness evaluations (trials)")
    run_keys = [Line2D([], [], color=colours(i % 10), lw=2, label=label) for i, label in enumerate(runs)]
    series = [
        Line2D([], [], color="0.3", lw=2, label="best so far"),
        Line2D([], [], color="0.3", lw=0.9, label="generation's best"),
        Line2D([], [], color="0.3", lw=0.9, ls="--", label="generation's mean"),
        Line2D([], [], color="0.3", lw=0.8, ls=":", label="generation's worst"),
    ]
    if one_trial:
        series.append(Line2D([], [], color="0.3", lw=0.7, alpha=0.45, label="the generation's one trial"))
    if validations:
        grid[-1][2].set_xlabel("generation")
        grid[0][2].set_title("reality gap: the best rule set, simulator D and robot D", fontsize=9)
        series += [
            Line2D([], [], color="0.3", marker="o", lw=1.5, label="sim D (validation)"),
            Line2D([], [], color="0.3", marker="s", ls="--", lw=1, label="robot D (validation)"),
        ]
    fig.suptitle(f"fitness of {', '.join(runs)}", fontsize=10)
    fig.tight_layout()
    top = grid[0][-1].get_position()
    keys = fig.legend(
        handles=run_keys, fontsize=7, title="run", title_fontsize=7, loc="upper left",
        bbox_to_anchor=(top.x1 + 0.01, top.y1),
    )  # fmt: skip
    fig.canvas.draw()
    below = keys.get_window_extent().transformed(fig.transFigure.inverted())
    fig.legend(
        handles=series, fontsize=7, title="series", title_fontsize=7, loc="upper left",
        bbox_to_anchor=(top.x1 + 0.01, below.y0 - 0.02),
    )  # fmt: skip
    return fig
