"""Engines in ask/tell form: Pitt1, Mich1, random search and the operators they share (pure numpy,
no I/O); :mod:`coordinator.engines.registry` names them all."""
