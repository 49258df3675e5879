"""GA engines in ask/tell form: Pitt1, Mich1 and the operators they share (pure numpy, no I/O)."""
