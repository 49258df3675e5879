"""Figures as a person reads them: labels inside the walls, legends clear of the maze, whole
markers, titles that name the file, and the fitness plot's series."""

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.transforms import Bbox

from coordinator.results.figures import draw_maze, fitness_figure, save_trial_figure, trial_figure
from coordinator.results.saved import load_saved
from shared.maze import Maze
from shared.rules import random_rule_set
from shared.sim import TrialResult
from tests.helpers import animat, write_rule_set


def data_box(ax, artist) -> Bbox:
    return artist.get_window_extent(ax.figure.canvas.get_renderer()).transformed(ax.transData.inverted())


@pytest.mark.parametrize("name", ["warehouse", "corridor"])
def test_start_labels_lie_inside_the_walls_and_clear_of_obstacles(name):
    maze = Maze.builtin(name)
    fig, ax = plt.subplots(figsize=(5, 5), dpi=100)
    draw_maze(ax, maze)
    fig.tight_layout()
    labels = [t for t in ax.texts if t.get_text() in maze.starts]
    assert len(labels) == len(maze.starts)
    w, h = maze.size
    for label in labels:
        box = data_box(ax, label)
        assert box.x0 > 0 and box.x1 < w and box.y0 > 0 and box.y1 < h, label.get_text()
        assert not any(box.overlaps(Bbox.from_extents(*o)) for o in maze.obstacles), label.get_text()
    plt.close(fig)


def corner_crash(maze: Maze) -> TrialResult:
    """A made-up trial from ``closed`` into the top right corner, ending in a collision."""
    x0, y0, _ = maze.start_pose("closed")
    steps = 40
    xy = np.linspace([x0, y0], [maze.size[0] - 0.02, maze.size[1] - 0.02], steps)
    trajectory = np.column_stack([xy, np.zeros(steps)]).astype(np.float32)
    return TrialResult(1.5, 1.5, True, steps, np.zeros(50), trajectory)


def test_activity_legend_beside_the_maze_and_a_corner_collision_drawn_whole(tmp_path):
    maze = Maze.builtin("warehouse")
    result = corner_crash(maze)
    activity = np.random.default_rng(0).random((result.steps, 50))
    fig = trial_figure(maze, "closed", result, "t", activity=activity)
    ax = fig.axes[0]
    fig.canvas.draw()
    legend = ax.get_legend().get_window_extent()
    assert not legend.overlaps(ax.get_window_extent()), "the legend covers the maze"
    (cross,) = [line for line in ax.lines if line.get_marker() == "x"]
    assert not cross.get_clip_on()
    plt.close(fig)
    out = save_trial_figure(maze, "closed", result, tmp_path / "a.png", "t", activity=activity)
    image = matplotlib.image.imread(out)
    assert image.shape[1] > 1.15 * image.shape[0]  # the legend's column is kept in the file


def test_replay_title_names_the_file_not_its_path(tmp_path):
    path = tmp_path / "deep" / "er" / "rules.json"
    path.parent.mkdir(parents=True)
    write_rule_set(path, random_rule_set(np.random.default_rng(0), 20))
    assert load_saved(path).name == "rules.json"
    run = tmp_path / "a-run"
    animat("evolve", "--generations", 2, "--in-process", "--quiet", "--out", run)
    assert load_saved(run / "best.json").name == "a-run/best.json"
    assert load_saved(run / "generations" / "0001.json").name == "a-run/generations/0001.json"


def _records(fitness: list[float], per_generation: int) -> list[dict]:
    n = per_generation
    return [
        {"generation": g, "evaluations": n * (g + 1), "evaluations_in_generation": n,
         "best": f, "mean": f / 2, "worst": f / 4}
        for g, f in enumerate(fitness)
    ]  # fmt: skip


def test_fitness_plot_has_a_title_legends_beside_the_panels_and_best_so_far():
    swings = [3.0, 6.0, 2.0, 7.0, 1.0, 5.0]  # Mich1's one trial a generation goes up and down
    fig = fitness_figure({"pitt1-run": _records([2.0, 4.0, 4.0, 5.0], 1), "mich1-run": _records(swings, 1)})
    assert "pitt1-run" in fig._suptitle.get_text() and "mich1-run" in fig._suptitle.get_text()
    left, right = fig.axes
    runs, series = fig.legends
    assert [t.get_text() for t in runs.get_texts()] == ["pitt1-run", "mich1-run"]
    assert "best so far" in [t.get_text() for t in series.get_texts()]
    assert "the generation's one trial" in [t.get_text() for t in series.get_texts()]
    fig.canvas.draw()
    for legend in fig.legends:
        box = legend.get_window_extent()
        assert not any(box.overlaps(ax.get_window_extent()) for ax in fig.axes), "a legend covers a panel"
    assert not runs.get_window_extent().overlaps(series.get_window_extent())
    drawn = [list(line.get_ydata()) for line in left.lines]
    assert [3.0, 6.0, 6.0, 7.0, 7.0, 7.0] in drawn and swings in drawn  # best so far, and each trial's D
    assert [1.5, 3.0, 1.0, 3.5, 0.5, 2.5] not in drawn  # no mean of a single trial
    plt.close(fig)


def test_runs_of_different_lengths_get_a_row_each_on_their_own_axes():
    short, long = (
        _records([1.0 + g for g in range(20)], 40),
        _records([0.5 + 0.01 * g for g in range(200)], 1),
    )
    fig = fitness_figure({"pitt1-run": short, "mich1-run": long})
    assert len(fig.axes) == 4
    (gen_a, trials_a), (gen_b, trials_b) = fig.axes[:2], fig.axes[2:]
    assert gen_a.get_xlim()[1] < 25 and gen_b.get_xlim()[1] > 190  # each run fills its own panel
    assert trials_a.get_xlim()[1] > 790 and trials_b.get_xlim()[1] < 220
    assert gen_a.get_ylim() == gen_b.get_ylim()  # D still compares across runs
    assert [gen_a.get_title(loc="left"), gen_b.get_title(loc="left")] == ["pitt1-run", "mich1-run"]
    plt.close(fig)
    same = fitness_figure({"a": _records([1.0] * 20, 40), "b": _records([2.0] * 30, 40)})
    assert len(same.axes) == 2  # within 2x: one shared row
    plt.close(same)


def test_ecdf_draws_and_names_an_arm_with_no_adequate_run():
    from coordinator.results.report_figures import ecdf_figure
    from coordinator.results.summary import ArmFigures, RunSummary

    def arm(name, gens):
        runs = tuple(RunSummary(f"r{i}", i, (1.0,), g, 40 * g) for i, g in enumerate(gens))
        return ArmFigures(name, "pitt1", "corridor", "left", 50, 40, 2.26, 5.66, runs=runs)

    fig = ecdf_figure([arm("some", [2, 5, math.inf]), arm("none", [math.inf] * 3)])
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["some (2/3)", "none (0/3: none adequate)"]
    flat = ax.lines[1]
    assert set(flat.get_ydata()) == {0.0} and ax.get_ylim()[0] < 0  # along 0, above the axis line
    assert not ax.get_legend().get_window_extent().overlaps(ax.get_window_extent())  # below the panel
    assert flat.get_xdata()[-1] == 2000  # to the arm's trial budget
    plt.close(fig)
