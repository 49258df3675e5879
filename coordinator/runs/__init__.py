"""Runs: their configuration, the generation loop, run directories and progress display."""
