"""Why Mich1 does not leave the warehouse's closed-in room (issue 17, item 7): evidence, per seed.

Runs Mich1 (default settings, credit ``zcs`` unless --credit) from warehouse/closed through its own
ask/tell loop, replays each generation's trial to see which rules fire on which step, and prints per
seed: how many trials end at the first wall (within 160 steps: the straight run north is 141); the
payoff per unit of firing (progress − λ·blame over activity, the strength target) of the rules that
fired in the last ``blame_window`` steps against the others; whether covering proposed a rule for the
situation of the step before the collision, with a turn (|θ| ≥ π/4), and whether that rule was still a
parent after its next trial; and how many distinct antecedents the rule set and its parents hold.

    python benchmarks/mich1_closed_room.py --seeds 1-5
    python benchmarks/mich1_closed_room.py --sweep --seeds 1-20

``--sweep`` instead runs the configurations of VARIANTS (settings only, no engine change) and prints,
per variant, the runs whose best D got beyond 3 m from warehouse/closed within 200 generations and the
runs adequate on the corridor within 50 (issue 17's targets: 10 of 20 and 15 of 20).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from coordinator.engines.operators import trial_seeds
from coordinator.runs import config as run_config
from shared.fuzzy import FuzzyController
from shared.sim import is_adequate, run_trials

FIRST_WALL = 160
"""Steps: a trial that collides by then hit the room's first wall (the straight run north is 141)."""


def situation(system, ranges: np.ndarray) -> tuple[int, ...]:
    """Per sensor, the input MF of highest membership (1-based): the antecedent covering would make."""
    c = np.asarray(system.input_centres)
    width = np.diff(c)[0]
    member = np.clip(1 - np.abs(ranges[:, None] - c[None]) / width, 0, 1)
    member[:, -1] = np.where(ranges >= c[-1], 1.0, member[:, -1])
    member[:, 0] = np.where(ranges <= c[0], 1.0, member[:, 0])
    return tuple(int(i) + 1 for i in np.argmax(member, axis=1))


def probe(seed: int, credit: str, generations: int = 200) -> dict:
    cfg = run_config.from_dict(
        {"run": {"algorithm": "mich1", "maze": "warehouse", "start": "closed", "seed": seed},
         "mich1": {"credit": credit}}
    )  # fmt: skip
    engine, maze, robot, fuzzy, e = cfg.make_engine(), cfg.maze, cfg.robot, cfg.fuzzy, cfg.engine
    window = cfg.trial.blame_window
    start = maze.start_pose("closed")
    out = {"first_wall": 0, "covered": 0, "covered_turn": 0, "kept": 0, "wall_payoff": [], "other_payoff": []}
    out["next_left"], out["next_right"] = [], []
    out["distances"], out["distinct"], out["distinct_parents"] = [], [], []
    pending = None
    for g in range(generations):
        rules = engine.ask()[0].copy()
        result = run_trials(
            rules[None], maze, start="closed", seeds=[int(trial_seeds(seed, g, 1)[0])], robot=robot,
            fuzzy=fuzzy, max_steps=cfg.trial.max_steps, credit=True, blame_window=window,
        )[0]  # fmt: skip
        poses = np.vstack([start, result.trajectory[:-1].astype(float)])
        ranges = np.array([maze.sense(x, y, p, robot.sensor_angles, robot.max_range) for x, y, p in poses])
        strengths = FuzzyController(rules, fuzzy).strengths(ranges)
        near = np.where(strengths[-window:] >= fuzzy.cutoff, strengths[-window:], 0).sum(0) > 0
        fired = result.activity > 0
        payoff = np.full(len(rules), np.nan)
        payoff[fired] = (result.progress - e.blame_weight * result.blame)[fired] / result.activity[fired]
        if result.collided:
            out["wall_payoff"] += payoff[near & fired].tolist()
        out["other_payoff"] += payoff[~near & fired].tolist()
        uncovered = [tuple(u) for u in np.asarray(result.uncovered).tolist()]
        at_wall = result.collided and result.steps <= FIRST_WALL
        out["first_wall"] += at_wall
        last = situation(fuzzy, ranges[-1])
        engine.tell([result])
        if pending is not None:
            out["kept"] += bool((engine.genes[: e.parents] == pending).all(1).any())
            left = (
                fuzzy.output_centres[pending[5] - 1] < 0
            )  # θ < 0: counter-clockwise, away from the east wall
            out["next_left" if left else "next_right"].append(result.distance)
            pending = None
        if at_wall and last in uncovered and credit in ("zcs", "niche"):
            ranked = np.argsort(-np.asarray(result.uncovered_steps), kind="stable")[: e.covering]
            if uncovered.index(last) in ranked:
                row = next(r for r in engine.genes[e.parents :] if tuple(r[:5]) == last)
                out["covered"] += 1
                out["covered_turn"] += abs(fuzzy.output_centres[row[5] - 1]) >= math.pi / 4
                pending = row.copy()
        out["distances"].append(result.distance)
        out["distinct"].append(len({tuple(r) for r in engine.genes[:, :5].tolist()}))
        out["distinct_parents"].append(len({tuple(r) for r in engine.genes[: e.parents, :5].tolist()}))
    return out


VARIANTS = {
    "zcs (default)": ({}, {}),
    "niche": ({"credit": "niche"}, {}),
    "zcs, 150 parents": ({"parents": 150}, {}),
    "zcs, λ 1 m, blame window 80": ({"blame_weight": 1.0}, {"blame_window": 80}),
    "zcs, 150 parents, λ 1 m, blame window 80": ({"parents": 150, "blame_weight": 1.0}, {"blame_window": 80}),
    "zcs, 150 parents, λ 0.3 m, blame window 80": (
        {"parents": 150, "blame_weight": 0.3},
        {"blame_window": 80},
    ),
    "zcs, β 0.8, 150 parents, λ 1 m, blame window 80": (
        {"rate": 0.8, "parents": 150, "blame_weight": 1.0},
        {"blame_window": 80},
    ),
    "niche, β 0.8, 150 parents, λ 1 m, blame window 80": (
        {"credit": "niche", "rate": 0.8, "parents": 150, "blame_weight": 1.0},
        {"blame_window": 80},
    ),
}
"""Mich1 settings ([mich1], [trial]) tried against the closed-in room."""


def outcome(seed: int, mich1: dict, trial: dict, where: str, generations: int) -> tuple[float, bool]:
    """(best D of the run, whether some generation was adequate) of one Mich1 run."""
    maze, start = where.split("/")
    cfg = run_config.from_dict(
        {"run": {"algorithm": "mich1", "maze": maze, "start": start, "seed": seed}, "mich1": mich1,
         "trial": trial}
    )  # fmt: skip
    engine, t = cfg.make_engine(), cfg.trial
    best, adequate = 0.0, False
    for g in range(generations):
        result = run_trials(
            engine.ask(), cfg.maze, start=start, seeds=[int(trial_seeds(seed, g, 1)[0])], robot=cfg.robot,
            fuzzy=cfg.fuzzy, max_steps=t.max_steps, credit=True, blame_window=t.blame_window,
            record_trajectory=False,
        )[0]  # fmt: skip
        best = max(best, result.distance)
        adequate = adequate or is_adequate(result, cfg.maze, t.max_steps, t.adequate_fraction)
        engine.tell([result])
    return best, adequate


def sweep(seeds: list[int]) -> None:
    for name, (mich1, trial) in VARIANTS.items():
        room = [outcome(s, mich1, trial, "warehouse/closed", 200)[0] for s in seeds]
        corridor = sum(outcome(s, mich1, trial, "corridor/left", 50)[1] for s in seeds)
        print(
            f"{name}: warehouse/closed best D > 3 m in {sum(d > 3 for d in room)}/{len(seeds)} "
            f"(median {np.median(room):.2f} m); corridor adequate within 50 generations "
            f"{corridor}/{len(seeds)}",
            flush=True,
        )


def main(seeds: list[int], credit: str) -> None:
    for seed in seeds:
        o = probe(seed, credit)
        d = np.asarray(o["distances"])
        wall, other = np.nanmedian(o["wall_payoff"]), np.nanmedian(o["other_payoff"])
        print(
            f"seed {seed}: best D {d.max():.2f} m, last {d[-1]:.2f} m; {o['first_wall']}/200 trials end at "
            f"the first wall; payoff per unit firing, median: rules firing in the last steps before a "
            f"collision {wall:.4f} m, the others {other:.4f} m; "
            f"the wall's last situation covered {o['covered']} times ({o['covered_turn']} with a turn), "
            f"kept as a parent after its next trial {o['kept']}; D of that next trial, median: output left "
            f"{np.median(o['next_left'] or [np.nan]):.2f} m ({len(o['next_left'])}), right "
            f"{np.median(o['next_right'] or [np.nan]):.2f} m ({len(o['next_right'])}); "
            "distinct antecedents after generation 0 "
            f"(rule set {o['distinct'][0]}, parents {o['distinct_parents'][0]}), 20 "
            f"({o['distinct'][19]}, {o['distinct_parents'][19]}), 200 ({o['distinct'][-1]}, "
            f"{o['distinct_parents'][-1]})"
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1-5", help="a range A-B of seeds")
    parser.add_argument("--credit", default="zcs")
    parser.add_argument("--sweep", action="store_true", help="run VARIANTS instead")
    args = parser.parse_args()
    a, _, b = args.seeds.partition("-")
    seeds = list(range(int(a), int(b or a) + 1))
    if args.sweep:
        sweep(seeds)
    else:
        main(seeds, args.credit)
