"""Foundations every stage uses: the error types and the Fourier-series type."""
