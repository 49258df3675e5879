import matplotlib.image
import numpy as np
import pytest

from shared.rules import random_rule_set
from tests.helpers import animat, write_rule_set


def test_version():
    assert animat("--version").stdout.startswith("animat ")


@pytest.mark.slow  # multi-process (the quick loop has none)
def test_trial_random_prints_one_summary_line():
    out = animat("trial", "--maze", "warehouse", "--random", "--seed", "3").stdout
    lines = out.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warehouse/open: D=")
    assert out == animat("trial", "--maze", "warehouse", "--random", "--seed", "3").stdout


def test_trial_of_a_rule_set_file_with_a_named_start(tmp_path):
    path = tmp_path / "rules.json"
    write_rule_set(path, random_rule_set(np.random.default_rng(0), 50))
    out = animat("trial", str(path), "--maze", "warehouse", "--start", "closed").stdout
    assert out.startswith("warehouse/closed: D=")


@pytest.mark.slow  # multi-process (the quick loop has none)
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
        (["trial", "--random", "--seed", "-1"], "--seed must be zero or more, got -1"),
        (["trial", "--random", "--rules", "-3"], "--rules must be positive, got -3"),
        (
            ["workers", "--connect", "127.0.0.1:7447"],
            "--connect '127.0.0.1:7447': an endpoint is PROTOCOL/ADDRESS",
        ),
        (["router", "--listen", "localhost"], "--listen 'localhost': an endpoint is PROTOCOL/ADDRESS"),
    ],
)
def test_bad_input_gives_one_line_error(args, message):
    proc = animat(*args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize(
    "content, message",
    [
        ('{"rules": [[1, 2, 3, 1, 2, 4], [1, 2, 3, 1, 2]]}', "rule 1: expected 6 MF ids"),
        ("[[1, 2, 3, 1, true, 4]]", "rule 0, field right90: MF id must be an integer, got true"),
        ("[[1, 2, 3, 1, 2, 2.5]]", "rule 0, field out: MF id must be an integer, got 2.5"),
        ("[[1, 2, 3, 1, 2, 18]]", "rule 0, field out: MF id 18 out of range 1..17"),
        ('{"rules": []}', "'rules' must be a non-empty list of rules"),
        (b"\x83\xa7version\x01", "not a rule set JSON file (binary content)"),
    ],
)
def test_bad_rule_set_file_names_the_file_and_rule(tmp_path, content, message):
    path = tmp_path / "rules.json"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    for command in ("trial", "replay"):
        proc = animat(command, path, "--maze", "corridor", "-o", tmp_path / "x.png", check=False)
        assert proc.returncode == 2 and proc.stderr.startswith(f"animat: error: {path}: {message}")
        assert len(proc.stderr.strip().splitlines()) == 1


def test_every_command_help_page_has_its_summary_and_defaults():
    from coordinator.cli import DEFAULT_MAZE, build_parser
    from coordinator.runs.config import RunSettings

    parser = build_parser()
    commands = {name: p for a in parser._actions if a.dest == "command" for name, p in a.choices.items()}
    assert {"evolve", "trial", "worker", "router", "monitor", "workers", "export"} <= set(commands)
    for name, page in commands.items():
        assert page.description, f"animat {name} --help has no description"
    assert RunSettings().maze == DEFAULT_MAZE  # trial, replay and evolve: one default maze
    assert f"else {DEFAULT_MAZE})" in " ".join(commands["trial"].format_help().split())
    pages = {name: " ".join(page.format_help().split()) for name, page in commands.items()}
    assert "see docs" not in pages["evolve"] and "client when only --connect is given" in pages["evolve"]
    assert "(repeatable; default tcp/127.0.0.1:7447)" in pages["router"] and "--mode" not in pages["router"]
    assert "fll: fuzzylite's FLL" in pages["export"]
    assert "(default 16); a worker runs its trials one at a time on one core" in pages["worker"]


def test_ctrl_c_while_the_command_line_is_parsed_exits_130(monkeypatch):
    import coordinator
    import coordinator.cli

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(coordinator.cli, "build_parser", interrupted)
    assert coordinator.main() == 130 and coordinator.cli.main([]) == 130
