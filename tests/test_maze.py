import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.maze import Maze, MazeError
from tests import reference


def free_poses(maze: Maze, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < n:
        x, y = rng.uniform(0, maze.size[0]), rng.uniform(0, maze.size[1])
        if maze.clearance(x, y) > 0.01:
            poses.append((x, y, rng.uniform(-math.pi, math.pi)))
    return np.array(poses)


@pytest.mark.parametrize("name", ["corridor", "warehouse"])
def test_ray_casting_matches_segment_intersection(name):
    maze = Maze.builtin(name)
    poses = free_poses(maze, 300, seed=len(name))
    got = maze.sense(poses[:, 0], poses[:, 1], poses[:, 2], max_range=math.inf)
    assert got.shape == (300, 5)
    angles = (0.0, math.pi / 4, math.pi / 2, -math.pi / 4, -math.pi / 2)
    for (x, y, psi), row in zip(poses, got):
        expected = [reference.ray_distance(maze, x, y, psi + a) for a in angles]
        np.testing.assert_allclose(row, expected, rtol=1e-9, atol=1e-9)


def test_sense_clips_to_max_range_and_sensor_order():
    maze = Maze(size=(20.0, 20.0), starts={"c": (10.0, 10.0, 0.0)}, obstacles=[(10.0, 11.0, 12.0, 12.0)])
    d = maze.sense(10.0, 10.0, 0.0)
    # front: wall 10 m ahead, clipped to 5; 45 left: the box's corner; 90 left: the box 1 m above
    np.testing.assert_allclose(d, [5.0, math.sqrt(2), 1.0, 5.0, 5.0])
    assert maze.sense(10.0, 10.0, math.pi / 2)[0] == pytest.approx(1.0)


def test_collision_at_exact_contact_distance():
    maze = Maze(size=(4.0, 4.0), obstacles=[(2.0, 1.0, 3.0, 3.0)], starts={"s": (1.0, 1.0, 0.0)})
    assert maze.clearance(1.875, 2.0) == 0.125
    assert maze.collides(1.875, 2.0, 0.125)  # touching counts as collision
    assert not maze.collides(1.875, 2.0, 0.125 - 1e-9)
    assert maze.collides(0.125, 0.5, 0.125)  # against a wall
    assert not maze.collides(0.125 + 1e-9, 0.5, 0.125)
    corner = 3.0 + 0.1 / math.sqrt(2)
    assert maze.clearance(corner, corner) == pytest.approx(0.1)


def test_builtin_mazes_follow_the_paper():
    corridor = Maze.builtin("corridor")
    assert corridor.size == (4.0, 4.0)
    warehouse = Maze.builtin("warehouse")
    assert warehouse.size == (10.0, 10.0)
    assert list(warehouse.starts) == ["open", "closed"]
    ox, oy, _ = warehouse.start_pose("open")
    cx, cy, _ = warehouse.start_pose("closed")
    assert ox < 5 and oy > 5 and cx > 5 and cy > 5  # top left and top right
    # the closed-in start sees obstacles close by in every direction; the open one does not
    assert warehouse.sense(*warehouse.start_pose("closed")).max() < 2.5
    assert warehouse.sense(*warehouse.start_pose("open")).max() == 5.0


def test_maze_file_round_trip(tmp_path):
    maze = Maze.builtin("warehouse")
    path = tmp_path / "w.json"
    path.write_text(json.dumps(maze.to_dict()))
    assert Maze.load(path) == maze
    assert Maze.resolve(str(path)) == maze


def write(tmp_path, doc) -> str:
    path = tmp_path / "m.json"
    path.write_text(json.dumps(doc) if not isinstance(doc, str) else doc)
    return str(path)


GOOD = {"size": [4, 4], "obstacles": [[1, 1, 2, 2]], "starts": {"s": [0.5, 0.5, 0]}}


@pytest.mark.parametrize(
    "change, message",
    [
        ({"obstacles": [[3, 3, 5, 4]]}, r"obstacle 0 \[3.0, 3.0, 5.0, 4.0\] lies outside the 4 x 4 m walls"),
        ({"obstacles": [[1, 1, 1, 2]]}, "obstacle 0 .* has zero or negative size"),
        ({"obstacles": [[1, 1, 2, 2], [1.5, 1.5, 3, 3]]}, "obstacles 0 and 1 overlap"),
        ({"starts": {"s": [1.5, 1.5, 0]}}, "start 's' .* lies inside obstacle 0"),
        ({"starts": {"s": [5, 1, 0]}}, "start 's' .* lies outside the walls"),
        ({"starts": {}}, "needs at least one named start"),
        ({"starts": {"s": [1, "x", 0]}}, "start 's' must be 3 numbers"),
        ({"size": [4, -1]}, "size must be positive"),
        ({"colour": "red"}, "unknown field 'colour'"),
        ({"obstacles": 5}, "'obstacles' must be a list"),
    ],
)
def test_bad_maze_files_give_one_line_errors(tmp_path, change, message):
    with pytest.raises(MazeError, match=message) as err:
        Maze.load(write(tmp_path, {**GOOD, **change}))
    assert "\n" not in str(err.value)
    assert "m.json" in str(err.value)


def test_missing_field_and_bad_json(tmp_path):
    with pytest.raises(MazeError, match="missing field 'starts'"):
        Maze.load(write(tmp_path, {"size": [4, 4]}))
    with pytest.raises(MazeError, match="not valid JSON"):
        Maze.load(write(tmp_path, "{nope"))
    with pytest.raises(MazeError, match="no such maze file"):
        Maze.load(tmp_path / "absent.json")
    with pytest.raises(MazeError, match="unknown start 'nowhere'"):
        Maze.builtin("warehouse").start_pose("nowhere")


def test_touching_obstacles_are_allowed():
    maze = Maze(size=(4, 4), obstacles=[(1, 1, 2, 2), (2, 1, 3, 2)], starts={"s": (0.5, 0.5, 0)})
    assert len(maze.obstacles) == 2


def _overlap(a, b) -> bool:
    return min(a[2], b[2]) > max(a[0], b[0]) and min(a[3], b[3]) > max(a[1], b[1])


_box = st.tuples(st.integers(0, 7), st.integers(0, 7), st.integers(1, 4), st.integers(1, 4)).map(
    lambda t: (t[0], t[1], t[0] + t[2], t[1] + t[3])
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_box, max_size=12))
def test_overlap_check_finds_an_overlapping_pair_exactly_when_one_exists(boxes):
    """The O(K log K) sweep against all pairs: small integer boxes touch and share edges often."""
    pairs = [(j, i) for i in range(len(boxes)) for j in range(i) if _overlap(boxes[i], boxes[j])]
    doc = {"size": [12, 12], "obstacles": [list(b) for b in boxes], "starts": {"s": [11.9, 11.9, 0]}}
    if not pairs:
        assert len(Maze.from_dict(doc).obstacles) == len(boxes)
        return
    with pytest.raises(MazeError, match=r"obstacles \d+ and \d+ overlap") as err:
        Maze.from_dict(doc)
    j, i = (int(w) for w in str(err.value).split()[2:5:2])
    assert (j, i) in pairs


def test_a_large_grid_of_touching_obstacles_is_valid_and_one_overlap_is_found():
    side = 200  # 40 000 obstacles
    cells = [[x, y, x + 1.0, y + 1.0] for x in range(side) for y in range(side)]
    doc = {"size": [side + 1.0, side + 1.0], "obstacles": cells, "starts": {"s": [side + 0.5, 0.5, 0]}}
    assert len(Maze.from_dict(doc).obstacles) == side * side
    doc["obstacles"] = [*cells, [150.5, 70.5, 150.7, 70.7]]
    with pytest.raises(MazeError, match=f"obstacles {150 * side + 70} and {side * side} overlap"):
        Maze.from_dict(doc)


@pytest.mark.parametrize(
    "change, message",
    [
        ({"obstacles": [[1, 1, 2, float("nan")]]}, r"obstacle 0\[3\] must be a number in"),
        ({"obstacles": [[1, 1, 2, float("inf")]]}, r"obstacle 0\[3\] must be a number in"),
        ({"obstacles": [[1, 1, 2, "2"]]}, r"obstacle 0 must be 4 numbers, got \[1, 1, 2, '2'\]"),
        ({"obstacles": [[1, 1, 2]]}, "obstacle 0 must be 4 numbers"),
        ({"size": [4, 2e300]}, r"size\[1\] must be a number in"),
        ({"starts": {"s": [0.5, 0.5, float("nan")]}}, r"start 's'\[2\] must be a number in"),
        ({"name": ["x"]}, "'name' must be a string"),
        ({"starts": {f"s{i}": [0.5, 0.5, 0] for i in range(101)}}, "has 101 starts, more than 100"),
    ],
)
def test_maze_numbers_must_be_finite_and_in_range(change, message):
    with pytest.raises(MazeError, match=message) as err:
        Maze.from_dict({**GOOD, **change})
    assert "\n" not in str(err.value)


def test_a_deeply_nested_maze_field_gives_a_short_one_line_error():
    deep: list = [1.0]
    for _ in range(5000):
        deep = [deep]
    for change in ({"size": deep}, {"obstacles": [deep]}, {"starts": {"s": deep}}, {"goal": deep}):
        with pytest.raises(MazeError, match="must be") as err:
            Maze.from_dict({**GOOD, **change})
        assert len(str(err.value)) < 200
