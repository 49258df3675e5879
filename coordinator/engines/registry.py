"""Every engine, by the name ``[run] algorithm`` and ``--algorithm`` give it.

The CLI's choices and help, the config sections, the default generation limits,
an experiment's trial budget, the report's settings of an arm and the tests all
read this one dict; adding an engine is its module and one line here (the
contract it must honour is :class:`coordinator.engines.engine.Engine`'s).
"""

from __future__ import annotations

from coordinator.engines.engine import Engine
from coordinator.engines.mich1 import Mich1
from coordinator.engines.pitt1 import Pitt1
from coordinator.engines.random_search import RandomSearch

ENGINES: dict[str, type[Engine]] = {e.name: e for e in (Pitt1, Mich1, RandomSearch)}
"""name -> engine class; the first is the default."""

DEFAULT_ENGINE = next(iter(ENGINES))
