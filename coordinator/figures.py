"""Figures drawn with matplotlib (the optional ``plot`` extra): mazes and trajectories."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.maze import Maze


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


def save_maze_figure(maze: Maze, path: str | Path, trajectory: np.ndarray | None = None) -> Path:
    """Draw ``maze`` (and optionally a trajectory (T, 3)) to an image file; returns the path."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
    draw_maze(ax, maze)
    if trajectory is not None and len(trajectory):
        ax.plot(trajectory[:, 0], trajectory[:, 1], color="tab:blue", lw=1)
    ax.set_title(f"{maze.name} ({maze.size[0]:g} m x {maze.size[1]:g} m)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
