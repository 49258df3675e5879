"""Compiled (numba) kernels: the one implementation of geometry, inference and the trial loop.

Everything here is scalar code over plain numpy arrays, compiled once per
machine (``cache=True``). Each robot of a batch is simulated by its own loop
with its own arithmetic, so a trial's result never depends on its batch.
``shared.maze``, ``shared.fuzzy`` and ``shared.sim`` wrap these with
validated, documented interfaces; nothing else should call them.

Conventions: lengths m, angles rad, boxes (K, 4) float64 rows (x0, y0, x1, y1),
MF centres float64 increasing, rules int64 (R, 6) with 1-based MF ids.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, fastmath=False)
_TINY = 1e-12
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_TWO_PI = 2.0 * math.pi
_2_POW_M53 = 2.0**-53
_SLACK = 1.0 + 1e-9
"""A box is skipped only beyond this factor of the reach: its computed hit is then surely farther."""


@_jit
def ray_distance(x, y, direction, width, height, boxes, near, reach):
    """min(reach, distance from (x, y) inside the walls along ``direction`` to the first wall or box edge).

    near: (K,) lower bounds on each box's distance from (x, y) (``box_gaps``; zeros: none
    known); a box more than ``reach`` (or the nearest hit so far) away is not tested.
    """
    dx, dy = math.cos(direction), math.sin(direction)
    t = reach
    if dx > _TINY:
        t = min(t, (width - x) / dx)
    elif dx < -_TINY:
        t = min(t, -x / dx)
    if dy > _TINY:
        t = min(t, (height - y) / dy)
    elif dy < -_TINY:
        t = min(t, -y / dy)
    flat_x, flat_y = abs(dx) <= _TINY, abs(dy) <= _TINY
    inv_x = 0.0 if flat_x else 1.0 / dx
    inv_y = 0.0 if flat_y else 1.0 / dy
    for k in range(boxes.shape[0]):
        if near[k] > t * _SLACK:
            continue
        x0, y0, x1, y1 = boxes[k, 0], boxes[k, 1], boxes[k, 2], boxes[k, 3]
        if flat_x:
            if x < x0 or x > x1:
                continue
            tx0, tx1 = -math.inf, math.inf
        else:
            a, b = (x0 - x) * inv_x, (x1 - x) * inv_x
            tx0, tx1 = min(a, b), max(a, b)
        if flat_y:
            if y < y0 or y > y1:
                continue
            ty0, ty1 = -math.inf, math.inf
        else:
            a, b = (y0 - y) * inv_y, (y1 - y) * inv_y
            ty0, ty1 = min(a, b), max(a, b)
        enter, leave = max(tx0, ty0), min(tx1, ty1)
        if enter <= leave and leave >= 0.0:
            t = min(t, max(enter, 0.0))
    return t


@_jit
def box_gaps(x, y, radius, boxes, near):
    """Per box k, near[k] = max of its x and y gaps from (x, y) (a lower bound on its distance);
    True at once (near partly written) if a box lies within ``radius`` of (x, y)."""
    for k in range(boxes.shape[0]):
        gx = max(max(boxes[k, 0] - x, x - boxes[k, 2]), 0.0)
        gy = max(max(boxes[k, 1] - y, y - boxes[k, 3]), 0.0)
        if math.sqrt(gx * gx + gy * gy) <= radius:
            return True
        near[k] = max(gx, gy)
    return False


@_jit
def clearance(x, y, width, height, boxes):
    """Distance from (x, y) to the nearest wall or box (0 inside a box, < 0 outside the walls)."""
    d = min(min(x, width - x), min(y, height - y))
    for k in range(boxes.shape[0]):
        gx = max(max(boxes[k, 0] - x, x - boxes[k, 2]), 0.0)
        gy = max(max(boxes[k, 1] - y, y - boxes[k, 3]), 0.0)
        d = min(d, math.sqrt(gx * gx + gy * gy))
    return d


@_jit
def overlapping_boxes(boxes, events, start_rank, end_rank):
    """A pair (i, j), i < j, of boxes sharing positive area, or (-1, -1): O(K log K).

    Sweep over x: ``events`` (2K,) visits box k's right edge as k and its
    left edge as K + k, sorted by x with right edges first at equal x (so
    touching boxes never meet). While no pair is found, the boxes the sweep
    line crosses have disjoint y ranges, so a new box [y0, y1) can only
    overlap the crossed box with the largest y0 below y1. A Fenwick tree over
    the boxes' sorted distinct y0 values finds it: ``start_rank[k]`` is box
    k's y0 rank, ``end_rank[k]`` the number of distinct y0 values below its y1.
    """
    n = boxes.shape[0]
    tree = np.zeros(n + 1, np.int64)
    owner = np.full(n, -1, np.int64)
    top = 1
    while top * 2 <= n:
        top *= 2
    for e in events:
        k = e - n if e >= n else e
        p = start_rank[k]
        if e >= n:
            c, i = 0, end_rank[k]
            while i > 0:  # crossed boxes with y0 below this box's y1
                c += tree[i]
                i -= i & -i
            if c > 0:
                pos, step = 0, top  # the c-th smallest crossed y0
                while step > 0:
                    if pos + step <= n and tree[pos + step] < c:
                        pos += step
                        c -= tree[pos]
                    step //= 2
                j = owner[pos]
                if boxes[j, 3] > boxes[k, 1]:
                    return min(j, k), max(j, k)
            owner[p] = k
            delta = 1
        else:
            owner[p] = -1
            delta = -1
        i = p + 1
        while i <= n:
            tree[i] += delta
            i += i & -i
    return -1, -1


@_jit
def splitmix64(seed, i):
    """Output ``i`` (from 0) of SplitMix64 seeded with ``seed``, both uint64: random access.

    z = seed + (i + 1) * 0x9E3779B97F4A7C15; z = (z ^ z >> 30) * 0xBF58476D1CE4E5B9;
    z = (z ^ z >> 27) * 0x94D049BB133111EB; out = z ^ z >> 31, all mod 2**64.
    """
    z = seed + (i + np.uint64(1)) * _GOLDEN
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@_jit
def sensor_normal(seed, step, sensor, n_sensors):
    """A standard normal for (trial seed, step, sensor): counter-based, docs/model.md gives the algorithm.

    k = step * n_sensors + sensor; a, b = SplitMix64 outputs 2k and 2k + 1;
    u1 = ((a >> 11) + 1) / 2**53 in (0, 1], u2 = (b >> 11) / 2**53 in [0, 1);
    Box-Muller: sqrt(-2 ln u1) * cos(2π u2).
    """
    k = np.uint64(step) * np.uint64(n_sensors) + np.uint64(sensor)
    a = splitmix64(seed, k + k)
    b = splitmix64(seed, k + k + np.uint64(1))
    u1 = (float(a >> np.uint64(11)) + 1.0) * _2_POW_M53
    u2 = float(b >> np.uint64(11)) * _2_POW_M53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(_TWO_PI * u2)


@_jit
def sensor_normals(seeds, steps, sensors, n_sensors, out):
    """sensor_normal of each (seed, step, sensor) of arrays (N,) -> out (N,)."""
    for i in range(seeds.shape[0]):
        out[i] = sensor_normal(seeds[i], steps[i], sensors[i], n_sensors)


@_jit
def memberships(value, centres, out):
    """Triangular-partition memberships of ``value`` into ``out`` (K,); shoulders at the ends."""
    out[:] = 0.0
    n = centres.shape[0]
    if value <= centres[0]:
        out[0] = 1.0
        return
    if value >= centres[n - 1]:
        out[n - 1] = 1.0
        return
    j = 0
    while value > centres[j + 1]:
        j += 1
    u = (value - centres[j]) / (centres[j + 1] - centres[j])
    out[j] = 1.0 - u
    out[j + 1] = u


@_jit
def memberships_many(values, centres, out):
    """Memberships of values (N,) -> out (N, K)."""
    for i in range(values.shape[0]):
        memberships(values[i], centres, out[i])


@_jit
def _linear_piece(a, b, t):
    """The aggregate max(min(a, 1 - t), min(b, t)) of two neighbouring clipped MFs at t."""
    return max(min(a, 1.0 - t), min(b, t))


@_jit
def centroid(strengths, centres):
    """Exact centroid of max_k min(strengths[k], MF_k) over [centres[0], centres[-1]]; 0 if empty.

    Strengths lie in [0, 1]. Between centres j and j+1 the aggregate is
    max(min(a, 1-t), min(b, t)), linear between the sorted points
    0 < {1/2, a, b, 1-a, 1-b} < 1.
    """
    area = 0.0
    moment = 0.0
    for j in range(centres.shape[0] - 1):
        a, b = strengths[j], strengths[j + 1]
        if a <= 0.0 and b <= 0.0:
            continue
        # sorted without branches: of a and 1 - a one is <= 1/2 <= the other (so for b)
        a_low, a_high = min(a, 1.0 - a), max(a, 1.0 - a)
        b_low, b_high = min(b, 1.0 - b), max(b, 1.0 - b)
        ends = (min(a_low, b_low), max(a_low, b_low), 0.5, min(a_high, b_high), max(a_high, b_high), 1.0)
        i0 = 0.0
        i1 = 0.0
        t0 = 0.0
        f0 = _linear_piece(a, b, 0.0)
        for i in range(6):
            t1 = ends[i]
            f1 = _linear_piece(a, b, t1)
            dt = t1 - t0
            i0 += dt * (f0 + f1) * 0.5
            i1 += dt * (t0 * (2.0 * f0 + f1) + t1 * (f0 + 2.0 * f1)) / 6.0
            t0, f0 = t1, f1
        h, c = centres[j + 1] - centres[j], centres[j]
        area += h * i0
        moment += h * (c * i0 + h * i1)
    if area <= 0.0:
        return 0.0
    return moment / area


@_jit
def centroid_many(strengths, centres, out):
    """Centroids of rows of output-MF strengths (N, K) -> out (N,)."""
    for i in range(strengths.shape[0]):
        out[i] = centroid(strengths[i], centres)


@_jit
def rule_indices(rules, n_input_mfs):
    """Rules (R, 6) with 1-based MF ids -> (R, 6) 0-based indices: input field s into the
    flattened memberships (S * M,) as s * M + id - 1, the output field as id - 1."""
    n_sensors = rules.shape[1] - 1
    idx = np.empty(rules.shape, np.int64)
    for r in range(rules.shape[0]):
        for s in range(n_sensors):
            idx[r, s] = s * n_input_mfs + rules[r, s] - 1
        idx[r, n_sensors] = rules[r, n_sensors] - 1
    return idx


@_jit
def _strength(idx, r, mu):
    """Raw firing strength of rule r: the product, in sensor order, of its memberships in mu (S * M,).

    Stops at the first zero factor (every later product is 0 too: memberships are finite and >= 0).
    """
    n_sensors = idx.shape[1] - 1
    v = mu[idx[r, 0]]
    s = 1
    while s < n_sensors and v != 0.0:
        v *= mu[idx[r, s]]
        s += 1
    return v


@_jit
def _strengths(idx, mu, cutoff, act, agg, w):
    """Firing strengths of rules ``idx`` (R, 6) (``rule_indices``) given memberships mu (S * M,);
    returns how many take part.

    Writes each rule's taking-part strength (>= cutoff, else 0) to ``w`` (R,), adds
    it to ``act`` (R,) and writes each output MF's max taking-part strength to ``agg`` (K,).
    """
    agg[:] = 0.0
    n_sensors = idx.shape[1] - 1
    taking = 0
    for r in range(idx.shape[0]):
        v = _strength(idx, r, mu)
        if v >= cutoff:
            taking += 1
            w[r] = v
            act[r] += v
            k = idx[r, n_sensors]
            if v > agg[k]:
                agg[k] = v
        else:
            w[r] = 0.0
    return taking


@_jit
def situation(mu):
    """The situation code of memberships mu (S, M): sum over sensors s of (argmax_m mu[s]) * M**s.

    Per sensor the MF of highest membership (the lower id on a tie), as one base-M number.
    """
    code = 0
    scale = 1
    for s in range(mu.shape[0]):
        best = 0
        for m in range(1, mu.shape[1]):
            if mu[s, m] > mu[s, best]:
                best = m
        code += best * scale
        scale *= mu.shape[1]
    return code


@_jit
def _credit_step(progress, w, gain):
    """Progress credit of one step: each taking-part strength w (R,) times the step's gain in D (m)."""
    if gain > 0.0:
        for r in range(w.shape[0]):
            if w[r] > 0.0:
                progress[r] += w[r] * gain


@_jit
def _blame(recent, n, window, blame):
    """Blame (R,) += the taking-part strengths of the last min(n, window) of n steps, oldest first.

    recent: (window, R) ring buffer, step t in row t % window.
    """
    for t in range(max(0, n - window), n):
        row = recent[t % window]
        for r in range(row.shape[0]):
            blame[r] += row[r]


@_jit
def credit_many(strengths, distance, collided, cutoff, window, mu, progress, blame, situations):
    """The trial loop's credit fields from per-step records, with the trial loop's arithmetic.

    strengths: (T, R) raw firing strengths per step; distance: (T,) straight-line distance (m)
    from the start after each step; mu: (T, S, M) input memberships per step (M = 0: no
    situations). Outputs progress (R,), blame (R,), situations (T,) as ``trials`` does.
    """
    n_steps, n_rules = strengths.shape
    recent = np.zeros((max(window, 1), n_rules))
    w = np.empty(n_rules)
    reach = 0.0
    for n in range(n_steps):
        row = recent[n % window] if window > 0 else w
        taking = 0
        for r in range(n_rules):
            v = strengths[n, r]
            row[r] = v if v >= cutoff else 0.0
            if v >= cutoff:
                taking += 1
        situations[n] = situation(mu[n]) if taking == 0 and mu.shape[2] > 0 else -1
        new_reach = max(reach, distance[n])
        _credit_step(progress, row, new_reach - reach)
        reach = new_reach
    if collided and window > 0:
        _blame(recent, n_steps, window, blame)


@_jit
def strengths_many(rules, distances, input_centres, out):
    """Raw firing strengths: distances (N, S) -> out (N, R), before the cut-off."""
    n_sensors, n_mfs = distances.shape[1], input_centres.shape[0]
    idx = rule_indices(rules, n_mfs)
    mu = np.empty((n_sensors, n_mfs))
    flat = mu.reshape(n_sensors * n_mfs)
    for i in range(distances.shape[0]):
        for s in range(n_sensors):
            memberships(distances[i, s], input_centres, mu[s])
        for r in range(rules.shape[0]):
            out[i, r] = _strength(idx, r, flat)


@_jit
def steer_many(rules, distances, input_centres, output_centres, cutoff, out):
    """Steering angles: distances (N, S) -> out (N,) in rad, + = clockwise."""
    n_sensors, n_mfs = distances.shape[1], input_centres.shape[0]
    idx = rule_indices(rules, n_mfs)
    mu = np.empty((n_sensors, n_mfs))
    flat = mu.reshape(n_sensors * n_mfs)
    act = np.zeros(rules.shape[0])
    w = np.empty(rules.shape[0])
    agg = np.empty(output_centres.shape[0])
    for i in range(distances.shape[0]):
        for s in range(n_sensors):
            memberships(distances[i, s], input_centres, mu[s])
        _strengths(idx, flat, cutoff, act, agg, w)
        out[i] = centroid(agg, output_centres)


@_jit
def sense_many(x, y, heading, angles, max_range, width, height, boxes, out):
    """Noise-free ranges: poses (N,) -> out (N, len(angles)), clipped to max_range."""
    near = np.zeros(boxes.shape[0])
    for i in range(x.shape[0]):
        for s in range(angles.shape[0]):
            out[i, s] = ray_distance(
                x[i], y[i], heading[i] + angles[s], width, height, boxes, near, max_range
            )


@_jit
def move(x, y, heading, theta, speed, dt, max_turn_rate):
    """Exact constant-(v, ω) arc step; ω = ω_max θ/π, heading += -ω dt, wrapped to [-π, π]."""
    dpsi = -(max_turn_rate * dt / math.pi) * theta
    half = 0.5 * dpsi
    chord = speed * dt if half == 0.0 else speed * dt * math.sin(half) / half
    mid = heading + half
    x = x + chord * math.cos(mid)
    y = y + chord * math.sin(mid)
    heading = (heading + dpsi + math.pi) % (2.0 * math.pi) - math.pi
    return x, y, heading


@_jit
def trials(
    rule_sets,
    start,
    seeds,
    robot,
    angles,
    input_centres,
    output_centres,
    cutoff,
    until,
    width,
    height,
    boxes,
    pose,
    distance,
    collided,
    steps,
    activity,
    trajectory,
    credit,
    blame_window,
    recent,
    progress,
    blame,
    situations,
):
    """Run one trial per rule set (B, R, 6) from ``start`` (x, y, heading), up to step ``until``.

    robot: (speed, dt, max_turn_rate, radius, max_range, noise_bias, noise_sigma).
    seeds: (B,) uint64 trial seeds of the sensor noise, drawn only when noise_sigma > 0
    (``sensor_normal``; noise = noise_bias + noise_sigma * z). Outputs: distance (B,), collided (B,),
    steps (B,), activity (B, R), trajectory (B, T', 3) float32 (T' = 0: not recorded).
    Credit outputs (Mich1), written only if ``credit``: progress (B, R), per rule the sum over
    steps of its taking-part strength times the step's gain in D (m); blame (B, R), after a
    collision the sum of its taking-part strengths over the last ``blame_window`` steps;
    situations (B, max_steps), per step the ``situation`` code of a step on which no rule
    took part, else -1.

    The trial state is read and written back, so calls with increasing ``until``
    continue the trials exactly: pose (B, 3) (start at ``start``), distance,
    collided, steps, activity, progress, blame (start at 0), situations (start
    at -1), and recent (B, max(blame_window, 1), R), each robot's ring buffer of
    taking-part strengths. A robot that collided or reached ``until`` is left as it is.
    """
    speed, dt, max_turn_rate, radius, max_range = robot[0], robot[1], robot[2], robot[3], robot[4]
    bias, sigma = robot[5], robot[6]
    n_sensors, n_mfs = angles.shape[0], input_centres.shape[0]
    mu = np.empty((n_sensors, n_mfs))
    flat = mu.reshape(n_sensors * n_mfs)
    agg = np.empty(output_centres.shape[0])
    noisy = sigma > 0.0 or bias != 0.0
    record = trajectory.shape[1] > 0
    blamed = credit and blame_window > 0
    w = np.empty(rule_sets.shape[1])
    near = np.empty(boxes.shape[0])
    for b in range(rule_sets.shape[0]):
        if collided[b]:
            continue
        idx = rule_indices(rule_sets[b], n_mfs)
        box_gaps(pose[b, 0], pose[b, 1], -1.0, boxes, near)
        act = activity[b]
        x, y, psi = pose[b, 0], pose[b, 1], pose[b, 2]
        reach = distance[b]
        hit = False
        n = steps[b]
        while n < until:
            for s in range(n_sensors):
                d = ray_distance(x, y, psi + angles[s], width, height, boxes, near, max_range)
                if noisy:
                    e = bias + sigma * sensor_normal(seeds[b], n, s, n_sensors) if sigma > 0.0 else bias
                    d = min(max(d + e, 0.0), max_range)
                memberships(d, input_centres, mu[s])
            row = recent[b, n % blame_window] if blamed else w
            if _strengths(idx, flat, cutoff, act, agg, row) == 0 and credit:
                situations[b, n] = situation(mu)
            theta = centroid(agg, output_centres)
            x, y, psi = move(x, y, psi, theta, speed, dt, max_turn_rate)
            new_reach = max(reach, math.hypot(x - start[0], y - start[1]))
            if credit:
                _credit_step(progress[b], row, new_reach - reach)
            reach = new_reach
            if record:
                trajectory[b, n, 0] = x
                trajectory[b, n, 1] = y
                trajectory[b, n, 2] = psi
            n += 1
            if min(min(x, width - x), min(y, height - y)) <= radius or box_gaps(x, y, radius, boxes, near):
                hit = True
                break
        if hit and blamed:
            _blame(recent[b], n, blame_window, blame[b])
        pose[b, 0], pose[b, 1], pose[b, 2] = x, y, psi
        distance[b] = reach
        collided[b] = hit
        steps[b] = n
