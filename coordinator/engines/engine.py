"""What every engine shares: a seeded generator, a generation count, the rules being evolved
(``genes``, int64 MF ids), and their state as plain data for checkpoints; and the contract an
engine honours (:class:`Engine`) to be registered in :mod:`coordinator.engines.registry`."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np


def rng_state(rng: np.random.Generator) -> str:
    """The Generator's full state as a JSON string (its integers exceed msgpack's 64 bits)."""
    return json.dumps(rng.bit_generator.state)


def rng_from_state(state: str) -> np.random.Generator:
    bit_generator = np.random.PCG64()
    bit_generator.state = json.loads(state)
    return np.random.Generator(bit_generator)


def read_only_view(genes: np.ndarray) -> np.ndarray:
    """``genes`` as a read-only view: candidates handed out cannot change an engine's state."""
    view = genes.view()
    view.flags.writeable = False
    return view


class Engine:
    """Base of the ask/tell engines. The contract, for an engine to be registered:

    - class attributes: ``name`` (``[run] algorithm``, and its config section ``[name]``),
      ``config_class``, ``generations`` (the default generation limit), ``settings`` (the names of
      the config parameters a report shows an arm by) and ``summary`` (one line for ``--help``);
    - ``config_class``: a frozen dataclass whose keys are the section's, that checks them in
      ``__post_init__`` (a ValueError naming ``name.key``), with ``n_input_mfs``/``n_output_mfs``,
      and the properties ``needs_credit`` (trials must report per-rule credit) and
      ``trials_per_generation`` (candidates ``ask`` gives);
    - ``initial_genes()``, ``ask()`` (int64 (candidates, rules, 6), read-only) and ``tell(results)``
      (the candidates' TrialResults, in order; advances ``generation``); no I/O, all randomness
      from ``self.rng``;
    - ``state()``/``from_state()`` round-trip through msgpack (extend them for extra state).
    """

    name = ""
    config_class: type
    generations: int
    settings: tuple[str, ...]
    summary: str

    def __init__(self, config=None, seed: int = 0) -> None:
        self.config = config or self.config_class()
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.generation = 0
        self.genes = self.initial_genes()

    def initial_genes(self) -> np.ndarray:
        raise NotImplementedError

    def state(self) -> dict:
        """Everything needed to resume, as plain msgpack-able data."""
        return {
            "algorithm": self.name,
            "config": asdict(self.config),
            "seed": self.seed,
            "generation": self.generation,
            "rng": rng_state(self.rng),
            "genes": self.genes.tolist(),
        }

    @classmethod
    def from_state(cls, state: dict):
        engine = cls(cls.config_class(**state["config"]), seed=state["seed"])
        engine.generation = state["generation"]
        engine.rng = rng_from_state(state["rng"])
        engine.genes = np.array(state["genes"], dtype=np.int64)
        return engine
