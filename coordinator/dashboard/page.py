"""The dashboard's page: Bokeh models drawn from a :class:`~coordinator.dashboard.state.Snapshot`.

Each open page checks the board every :data:`REFRESH_MS` ms and, when its ``version`` moved, sets
its models from the snapshot: a run's fitness rows and a robot's path are streamed (only the new
rows go to the browser), the rest replaced. A page's one control picks which run it details;
nothing on it reaches a run, a worker or a robot. Models carry names for tests and for reading the
page with ``Bokeh.documents[0].get_model_by_name``: the Divs ``header``, ``summary``, ``rules``,
``robot_info``, ``report``; the sources ``fitness``, ``best_path``, ``validation``, ``robot_path``,
``robot_ranges`` and ``runs_source``, ``workers_source``, ``experiment_grid_source`` (the tables').
"""

from __future__ import annotations

import base64
import html

from bokeh.document import Document
from bokeh.layouts import column, row
from bokeh.models import ColumnDataSource, DataTable, Div, Select, TableColumn
from bokeh.plotting import figure

from coordinator.dashboard.state import Board, RunView, Snapshot
from shared.maze import Maze
from shared.rules import FIELDS

SENSORS = list(FIELDS[:5])

REFRESH_MS = 500
"""ms between a page's looks at the board"""

RUN_COLUMNS = {
    "run": "run",
    "algorithm": "algorithm",
    "where": "maze/start",
    "seed": "seed",
    "credit": "credit",
    "generation": "generation",
    "best": "best D (m)",
    "adequate": "first adequate",
    "state": "state",
    "quarantined": "quarantined workers",
}
WORKER_COLUMNS = {
    "worker": "worker",
    "kind": "kind",
    "host": "host",
    "capacity": "capacity",
    "served": "served",
    "busy": "busy",
    "errors": "errors",
    "quarantine": "quarantined by",
    "now": "now",
    "state": "state",
}


def _table(name: str, columns: dict[str, str], height: int = 200) -> DataTable:
    source = ColumnDataSource({k: [] for k in columns}, name=f"{name}_source")
    return DataTable(
        source=source,
        columns=[TableColumn(field=k, title=t) for k, t in columns.items()],
        name=name,
        height=height,
        sizing_mode="stretch_width",
        index_position=None,
        editable=False,
    )


def _maze_figure(title: str, name: str) -> tuple[figure, ColumnDataSource, ColumnDataSource]:
    """A figure for a maze (walls and obstacles, source ``NAME_maze``) and a path (source ``NAME``)."""
    fig = figure(
        title=title,
        match_aspect=True,
        width=420,
        height=420,
        x_axis_label="x (m)",
        y_axis_label="y (m)",
        tools="pan,wheel_zoom,reset,save",
    )
    maze = ColumnDataSource({"left": [], "right": [], "bottom": [], "top": []}, name=f"{name}_maze")
    path = ColumnDataSource({"x": [], "y": []}, name=name)
    fig.quad(
        source=maze,
        left="left",
        right="right",
        bottom="bottom",
        top="top",
        fill_color="#595959",
        line_color="black",
    )
    fig.line(source=path, x="x", y="y", line_width=2, color="#1f77b4")
    return fig, maze, path


def _maze_data(maze: Maze | None) -> dict:
    """Quads (m) of the maze's four walls (5 cm thick, outside it) and its obstacles."""
    if maze is None:
        return {"left": [], "right": [], "bottom": [], "top": []}
    w, h, t = *maze.size, 0.05
    boxes = [(-t, -t, w + t, 0), (-t, h, w + t, h + t), (-t, 0, 0, h), (w, 0, w + t, h)]
    boxes += [tuple(b) for b in maze.obstacles]
    return {
        "left": [b[0] for b in boxes],
        "bottom": [b[1] for b in boxes],
        "right": [b[2] for b in boxes],
        "top": [b[3] for b in boxes],
    }


def _extend(source: ColumnDataSource, data: dict, key: str) -> None:
    """Give ``source`` ``data``: only its new rows (streamed) when it extends what the source holds in
    column ``key``, else all of it (a page keeps up with a fast run by sending only what is new)."""
    held = list(source.data[key])
    n = len(held)
    if 0 < n <= len(data[key]) and held == data[key][:n]:
        if len(data[key]) > n:
            source.stream({k: v[n:] for k, v in data.items()})
    else:
        source.data = data


def _run_rows(runs: list[RunView]) -> dict:
    return {
        "run": [r.run for r in runs],
        "algorithm": [r.algorithm for r in runs],
        "where": [f"{r.maze}/{r.start}" for r in runs],
        "seed": ["" if r.seed is None else str(r.seed) for r in runs],
        "credit": [r.credit for r in runs],
        "generation": ["" if r.generation is None else str(r.generation) for r in runs],
        "best": ["" if r.best_distance is None else f"{r.best_distance:.3f}" for r in runs],
        "adequate": ["" if r.adequate is None else f"gen {r.adequate}" for r in runs],
        "state": [r.state for r in runs],
        "quarantined": [", ".join(sorted(r.quarantined)) for r in runs],
    }


def _fitness_data(run: RunView | None) -> dict:
    """Per generation: evaluations so far, best so far, best, mean, worst fitness (m)."""
    records = [run.records[g] for g in sorted(run.records)] if run is not None else []
    best_so_far, top = [], float("-inf")
    for r in records:
        top = max(top, r["best"])
        best_so_far.append(top)
    return {
        "generation": [r["generation"] for r in records],
        "evaluations": [r["evaluations"] for r in records],
        "best_so_far": best_so_far,
        "best": [r["best"] for r in records],
        "mean": [r["mean"] for r in records],
        "worst": [r["worst"] for r in records],
    }


def _summary(run: RunView | None) -> str:
    if run is None:
        return "<b>no run yet</b>"
    gen = "no generation yet" if run.generation is None else f"generation <b>{run.generation}</b>"
    limit = "" if run.limit is None else f" (limit {run.limit})"
    best = "" if run.best_distance is None else f", best D <b>{run.best_distance:.3f}</b> m"
    adequate = "" if run.adequate is None else f", first adequate at generation {run.adequate}"
    where = f" ({html.escape(run.directory)})" if run.directory else ""
    return (
        f"<b>{html.escape(run.run)}</b>: {html.escape(run.label)}{where}: {gen}{limit}{best}{adequate}; "
        f"state <b>{html.escape(run.state)}</b>"
    )


def _rules_html(run: RunView | None) -> str:
    if run is None or run.best is None:
        return "<i>no best rule set read yet (its run directory shows it)</i>"
    lines = "".join(f"<li>{a:.2f}: {html.escape(words)}</li>" for a, words in run.best.rules)
    return f"<b>active rules of the best rule set</b> (activity: summed firing strength)<ol>{lines}</ol>"


def _worker_rows(snap: Snapshot) -> dict:
    ws = snap.workers
    return {
        "worker": [w.worker_id for w in ws],
        "kind": [w.kind for w in ws],
        "host": [w.host for w in ws],
        "capacity": [str(w.capacity) for w in ws],
        "served": ["?" if w.served is None else str(w.served) for w in ws],
        "busy": ["?" if w.busy is None else ("yes" if w.busy else "no") for w in ws],
        "errors": ["?" if w.errors is None else str(w.errors) for w in ws],
        "quarantine": ["; ".join(f"{run}: {why}" for run, why in sorted(w.quarantined.items())) for w in ws],
        "now": ["" if w.gone else w.now for w in ws],
        "state": ["gone" if w.gone else "alive" for w in ws],
    }


def build(doc: Document, board: Board) -> None:
    """Lay out the page in ``doc`` and keep it drawn from ``board``."""
    # Divs changing while a run goes are of a fixed height: a new text then lays out nothing else
    header = Div(name="header", sizing_mode="stretch_width", height=70)
    runs = _table("runs", RUN_COLUMNS)
    pick = Select(title="run shown below", options=[], name="run_select")
    summary = Div(name="summary", sizing_mode="stretch_width", height=40)

    fitness = ColumnDataSource(_fitness_data(None), name="fitness")
    by_gen = figure(
        title="fitness per generation",
        width=520,
        height=320,
        x_axis_label="generation",
        y_axis_label="fitness D (m)",
        tools="pan,wheel_zoom,reset,save",
    )
    by_eval = figure(
        title="fitness per evaluation",
        width=520,
        height=320,
        x_axis_label="evaluations",
        y_axis_label="fitness D (m)",
        tools="pan,wheel_zoom,reset,save",
    )
    for fig, x in ((by_gen, "generation"), (by_eval, "evaluations")):
        fig.line(x, "best_so_far", source=fitness, line_width=3, color="black", legend_label="best so far")
        for y, colour in (("best", "#1f77b4"), ("mean", "#2ca02c"), ("worst", "#d62728")):
            fig.line(x, y, source=fitness, color=colour, legend_label=y)
        fig.legend.location = "bottom_right"

    best_fig, best_maze, best_path = _maze_figure("best rule set's trial", "best_path")
    rules = Div(name="rules", width=640, height=420, styles={"overflow-y": "auto"})
    validation = ColumnDataSource({"generation": [], "sim": [], "robot": []}, name="validation")
    val_fig = figure(
        title="validation: simulator D and robot D",
        width=520,
        height=260,
        x_axis_label="generation",
        y_axis_label="D (m)",
        tools="pan,wheel_zoom,reset,save",
    )
    val_fig.scatter("generation", "sim", source=validation, legend_label="simulator", color="#1f77b4", size=7)
    val_fig.scatter(
        "generation",
        "robot",
        source=validation,
        legend_label="robot",
        color="#ff7f0e",
        size=7,
        marker="triangle",
    )

    workers = _table("workers", WORKER_COLUMNS, height=160)
    robot_fig, robot_maze, robot_path = _maze_figure("a robot's trial, live", "robot_path")
    ranges = ColumnDataSource({"sensor": SENSORS, "range": [0.0] * len(SENSORS)}, name="robot_ranges")
    range_fig = figure(
        title="its range readings (m)", x_range=SENSORS, width=360, height=260, y_range=(0, 5.2), tools="save"
    )
    range_fig.vbar(x="sensor", top="range", source=ranges, width=0.7)
    robot_info = Div(name="robot_info", width=400, height=80)

    grid = _table("experiment_grid", {"arm": "arm"}, height=180)
    report = Div(name="report", sizing_mode="stretch_width")

    doc.title = "animat dashboard"
    doc.add_root(
        column(
            header,
            Div(text="<h3>Runs</h3>"),
            runs,
            pick,
            summary,
            row(by_gen, by_eval),
            row(best_fig, rules),
            val_fig,
            Div(text="<h3>Workers</h3>"),
            workers,
            Div(text="<h3>Robot trial</h3>"),
            row(robot_fig, column(range_fig, robot_info)),
            Div(text="<h3>Experiments</h3>"),
            grid,
            report,
            sizing_mode="stretch_width",
        )
    )
    shown = {"version": -1, "run": None, "best": None, "robot": None, "seeds": None, "report": None}

    def redraw(force: bool = False) -> None:
        if board.version == shown["version"] and not force:
            return
        snap = board.snapshot()
        shown["version"] = snap.version
        header.text = (
            f"<h2>animat dashboard</h2>read-only; network: {html.escape(snap.network)}; "
            f"{len(snap.runs)} runs, {sum(not w.gone for w in snap.workers)} workers alive"
        )
        runs.source.data = _run_rows(snap.runs)
        names = [r.run for r in snap.runs]
        if pick.options != names:
            pick.options = names
        if pick.value not in names and names:
            running = [r.run for r in snap.runs if r.state == "running"]
            pick.value = (running or names)[0]
        run = next((r for r in snap.runs if r.run == pick.value), None)
        summary.text = _summary(run)
        if run is not None and shown["run"] == run.run:
            _extend(fitness, _fitness_data(run), "generation")
        else:
            shown["run"], fitness.data = run.run if run else None, _fitness_data(run)
        key = (run.run, run.best_version) if run is not None else None
        if key != shown["best"]:
            shown["best"] = key
            best_maze.data = _maze_data(run.maze_map if run else None)
            best_path.data = {"x": run.best.x, "y": run.best.y} if run and run.best else {"x": [], "y": []}
            best_fig.title.text = (
                f"best rule set's trial: D {run.best.distance:.3f} m"
                + (", collided" if run.best.collided else "")
                if run and run.best
                else "best rule set's trial"
            )
            rules.text = _rules_html(run)
        vals = run.validations if run else []
        validation.data = {
            "generation": [v["generation"] for v in vals],
            "sim": [v["sim_distance"] for v in vals],
            "robot": [v["robot_distance"] for v in vals],
        }
        workers.source.data = _worker_rows(snap)
        _draw_robot(snap, shown, robot_maze, robot_path, ranges, robot_info)
        _draw_experiment(snap, shown, grid, report)

    pick.on_change("value", lambda _attr, _old, _new: redraw(force=True))
    redraw()
    doc.add_periodic_callback(redraw, REFRESH_MS)


def _draw_robot(
    snap: Snapshot,
    shown: dict,
    maze: ColumnDataSource,
    path: ColumnDataSource,
    ranges: ColumnDataSource,
    info: Div,
) -> None:
    if not snap.robots:
        info.text = "<i>no robot worker seen</i>"
        return
    robot = snap.robots[0]
    if shown["robot"] != robot.robot:
        shown["robot"] = robot.robot
        maze.data = _maze_data(robot.maze)
    _extend(path, {"x": robot.x, "y": robot.y}, "x")
    if robot.ranges:
        ranges.data = {"sensor": SENSORS, "range": robot.ranges}
    where = robot.maze.name if robot.maze is not None else "an unknown maze (odometry frame)"
    worker = next((w for w in snap.workers if w.robot == robot.robot), None)
    now = html.escape(worker.now) if worker is not None else "?"
    info.text = (
        f"robot <b>{html.escape(robot.robot)}</b> in {html.escape(where)}: {now}; "
        f"path <b>{len(robot.x)}</b> points"
        + (f"; {len(snap.robots) - 1} more robots" if len(snap.robots) > 1 else "")
    )


def _draw_experiment(snap: Snapshot, shown: dict, grid: DataTable, report: Div) -> None:
    if not snap.experiments:
        report.text = "<i>no experiment directory named</i>"
        return
    exp = snap.experiments[0]
    if shown["seeds"] != exp.seeds:
        shown["seeds"] = exp.seeds
        grid.columns = [TableColumn(field="arm", title=f"{exp.name}: arm \\ seed")] + [
            TableColumn(field=f"s{s}", title=str(s)) for s in exp.seeds
        ]
    grid.source.data = {
        "arm": exp.arms,
        **{f"s{s}": [exp.states[a, s] for a in exp.arms] for s in exp.seeds},
    }
    key = (exp.path, exp.report, tuple(exp.figures))
    if key != shown["report"]:
        shown["report"] = key
        images = "".join(
            f'<img alt="{html.escape(n)}" style="max-width:48%" '
            f'src="data:image/png;base64,{base64.b64encode(b).decode()}">'
            for n, b in exp.figures.items()
        )
        text = html.escape(exp.report) if exp.report else "no report yet (animat report DIR writes it)"
        report.text = f"<h4>report of {html.escape(exp.path)}</h4><pre>{text}</pre>{images}"
