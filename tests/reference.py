"""Slow, obvious second implementations that the tests hold the product against."""

from __future__ import annotations

import functools
import math

import numpy as np


def input_mf(d: float, k: int) -> float:
    """Membership of distance d (m) in input MF k (1-based), straight from docs/model.md."""
    d = min(max(d, 0.0), 5.0)
    if k == 1:
        return max(0.0, 1.0 - d / 2.5)
    if k == 2:
        return max(0.0, 1.0 - abs(d - 2.5) / 2.5)
    return min(1.0, max(0.0, (d - 2.5) / 2.5))


def output_mf(theta: float, k: int) -> float:
    """Membership of θ (rad) in output MF k (1-based): triangles of half-width π/8."""
    c = -math.pi + (k - 1) * math.pi / 8
    return max(0.0, 1.0 - abs(theta - c) / (math.pi / 8))


@functools.cache
def _output_mfs(grid: int) -> tuple[np.ndarray, np.ndarray]:
    """θ on the grid, and output_mf(θ, k) there for k = 1..17 (row k - 1): computed once."""
    thetas = np.linspace(-math.pi, math.pi, grid)
    return thetas, np.array([[output_mf(t, k) for t in thetas] for k in range(1, 18)])


def steer(rules: np.ndarray, distances: np.ndarray, cutoff: float = 0.01, grid: int = 40001) -> float:
    """Per-rule loop, min implication, max aggregation, centroid on a fine grid."""
    thetas, output_mfs = _output_mfs(grid)
    aggregate = np.zeros(grid)
    for rule in rules:
        w = 1.0
        for s in range(5):
            w *= input_mf(float(distances[s]), int(rule[s]))
        if w < cutoff:
            continue
        mf = output_mfs[int(rule[5]) - 1]
        aggregate = np.maximum(aggregate, np.minimum(w, mf))
    step = thetas[1] - thetas[0]
    area = step * (aggregate.sum() - 0.5 * (aggregate[0] + aggregate[-1]))  # trapezoid rule
    moment_terms = aggregate * thetas
    moment = step * (moment_terms.sum() - 0.5 * (moment_terms[0] + moment_terms[-1]))
    return 0.0 if area == 0 else float(moment / area)


def ray_distance(maze, x: float, y: float, direction: float) -> float:
    """Nearest intersection of the ray with every edge segment of the walls and boxes."""
    w, h = maze.size
    boxes = [(0.0, 0.0, w, h), *maze.obstacles]
    dx, dy = math.cos(direction), math.sin(direction)
    best = math.inf
    for x0, y0, x1, y1 in boxes:
        corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
        for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1]):
            ex, ey = bx - ax, by - ay
            denom = dx * ey - dy * ex
            if abs(denom) < 1e-15:
                continue
            t = ((ax - x) * ey - (ay - y) * ex) / denom
            u = ((ax - x) * dy - (ay - y) * dx) / denom
            if t >= 0 and -1e-12 <= u <= 1 + 1e-12:
                best = min(best, t)
    return best
