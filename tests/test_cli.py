import matplotlib.image
import numpy as np
import pytest

from shared.rules import random_rule_set, save_rule_set
from tests.helpers import animat


def test_version():
    assert animat("--version").stdout.startswith("animat ")


def test_trial_random_prints_one_summary_line():
    out = animat("trial", "--maze", "warehouse", "--random", "--seed", "3").stdout
    lines = out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warehouse/open: D=")
    assert out == animat("trial", "--maze", "warehouse", "--random", "--seed", "3").stdout


def test_trial_of_a_rule_set_file_with_a_named_start(tmp_path):
    path = tmp_path / "rules.json"
    save_rule_set(path, random_rule_set(np.random.default_rng(0), 50))
    out = animat("trial", str(path), "--maze", "warehouse", "--start", "closed").stdout
    assert out.startswith("warehouse/closed: D=")


@pytest.mark.parametrize("maze", ["corridor", "warehouse"])
def test_maze_show_draws_a_non_blank_image(tmp_path, maze):
    out = tmp_path / "maze.png"
    animat("maze", "show", maze, "-o", str(out))
    image = matplotlib.image.imread(out)
    assert image.shape[0] >= 300 and image.shape[1] >= 300
    assert image[..., :3].std() > 0.05  # not a blank canvas


@pytest.mark.parametrize(
    "args, message",
    [
        (["trial", "--maze", "nowhere", "--random"], "nowhere: neither a built-in maze"),
        (["trial", "--maze", "warehouse", "--start", "attic", "--random"], "unknown start 'attic'"),
        (["trial", "missing.json"], "missing.json: no such rule set file"),
    ],
)
def test_bad_input_gives_one_line_error(args, message):
    proc = animat(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
