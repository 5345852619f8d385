"""Analyses of the equations of motion: modes, reduced model, harmonic balance, shooting, stability, speed maps."""
