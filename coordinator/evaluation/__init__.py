"""Evaluation: the trial contract, in-process and zenoh evaluators, and the local workers evolve launches."""
