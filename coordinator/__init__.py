"""The coordinator: GA engines, evaluation dispatch, runs and the ``animat`` command line."""


def main() -> int:
    """The ``animat`` console script; Ctrl-C while the command line loads exits 130 quietly."""
    try:
        from coordinator.cli import main as cli_main
    except KeyboardInterrupt:
        return 130
    return cli_main()
