"""The coordinator: GA engines, evaluation dispatch, runs and the ``animat`` command line."""

import os
import signal


def exit_on_interrupt(signum: int, _frame: object) -> None:
    """SIGINT while the command loads: exit 130 at once, with nothing to clean up.

    Not KeyboardInterrupt: raised inside a C extension's import, it turns into an ImportError
    (a traceback) or a library's fallback swallows it (the Ctrl-C is lost). The command then
    takes SIGINT over: Python's default, or its own handler (evolve, worker).
    """
    os._exit(128 + signum)


def main() -> int:
    """The ``animat`` console script; Ctrl-C while the command line loads exits 130 quietly."""
    signal.signal(signal.SIGINT, exit_on_interrupt)
    from coordinator.cli import main as cli_main

    return cli_main()
