"""The samples of a study: a full grid, or random / Latin-hypercube draws with a seed.

Random and Latin-hypercube sampling both draw points u in the unit cube (numpy's PCG64 with
the study's seed, or :class:`scipy.stats.qmc.LatinHypercube` with the same seed) and map each
coordinate through the inverse CDF of its parameter's distribution (uniform, normal, normal
truncated to [low, high]). The table is drawn once, by the process that runs the study; workers
receive the numbers, so a sample is the same on every machine and on resume.
"""
from __future__ import annotations

import itertools

import numpy as np

from .spec import Study


def unit_points(study: Study) -> np.ndarray:
    """(n, d) points in [0, 1)^d for random or LHS sampling."""
    d = len(study.parameters)
    if study.method == "lhs":
        from scipy.stats import qmc
        return qmc.LatinHypercube(d=d, seed=np.random.default_rng(study.seed)).random(
            study.samples)
    return np.random.default_rng(study.seed).random((study.samples, d))


def inverse_cdf(p, u: np.ndarray) -> np.ndarray:
    """Values of one parameter at unit-cube coordinates ``u``."""
    if p.distribution == "uniform":
        return p.low + (p.high - p.low) * u
    from scipy import stats
    if p.distribution == "normal":
        return stats.norm.ppf(u, loc=p.mean, scale=p.std)
    a, b = (p.low - p.mean) / p.std, (p.high - p.mean) / p.std
    return stats.truncnorm.ppf(u, a, b, loc=p.mean, scale=p.std)


def sample_table(study: Study) -> np.ndarray:
    """(n_samples, n_parameters) float64 values, sample k in row k."""
    if study.method == "grid":
        rows = list(itertools.product(*(p.values for p in study.parameters)))
        return np.array(rows, dtype=float).reshape(len(rows), len(study.parameters))
    u = unit_points(study)
    return np.column_stack([inverse_cdf(p, u[:, j]) for j, p in enumerate(study.parameters)])
