"""Pictures of a study: a result against each input, its histogram, and a sensitivity ranking.

Sensitivity is ranked by the absolute Spearman rank correlation between each input and the
result over the samples that succeeded (robust to monotone non-linearity, no model fitted);
for a grid it is the same statistic over the grid points. Figures are built with
``matplotlib.figure.Figure`` (no pyplot, no backend choice) and saved as PNG.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def _ranks(x: np.ndarray) -> np.ndarray:
    from scipy.stats import rankdata
    return rankdata(x)


def sensitivity(df, inputs, result: str) -> list:
    """[(input, Spearman rho)] sorted by |rho|, over samples with status ok and finite values."""
    out = []
    for name in inputs:
        x, y = df[name].to_numpy(float), df[result].to_numpy(float)
        ok = np.isfinite(x) & np.isfinite(y) & (df["status"].to_numpy() == "ok")
        if ok.sum() < 3 or np.ptp(x[ok]) == 0 or np.ptp(y[ok]) == 0:
            rho = float("nan")
        else:
            rho = float(np.corrcoef(_ranks(x[ok]), _ranks(y[ok]))[0, 1])
        out.append((name, rho))
    return sorted(out, key=lambda t: -abs(t[1]) if np.isfinite(t[1]) else 0.0)


def _log_scale(y: np.ndarray) -> bool:
    """Log axes when the results span more than two decades (values below 1e-9 of the
    largest, numerical zeros such as the axial response of a spur pair, do not count)."""
    if y.size < 2 or not np.all(y >= 0) or y.max() <= 0:
        return False
    v = y[y > 1e-9 * y.max()]
    return v.size > 1 and v.max() > 100 * v.min()


def _floor(y: np.ndarray) -> float:
    """Lower limit of a log axis: numerical zeros are drawn at the bottom edge."""
    v = y[y > 1e-9 * y.max()]
    return float(v.min()) / 2


def _short(name: str) -> str:
    return name if len(name) <= 40 else "…" + name[-39:]


def plot_result(df, inputs, result: str, path: Path, title: str = "") -> Path:
    """One PNG: the result against each input (failed samples marked on the axis), its
    histogram and the sensitivity ranking."""
    from matplotlib.figure import Figure
    n = len(inputs)
    fig = Figure(figsize=(4.2 * (n + 2), 3.8), layout="constrained")
    axes = fig.subplots(1, n + 2, squeeze=False)[0]
    status = df["status"].to_numpy()
    y = df[result].to_numpy(float)
    good = (status == "ok") & np.isfinite(y)
    log = _log_scale(y[good])
    shown = np.maximum(y, _floor(y[good])) if log else y
    for ax, name in zip(axes, inputs):
        x = df[name].to_numpy(float)
        ax.scatter(x[good], shown[good], s=10, alpha=0.7, label="ok")
        bad = ~good
        if bad.any():
            lo = np.nanmin(shown[good]) if good.any() else 0.0
            ax.scatter(x[bad], np.full(bad.sum(), lo), marker="x", color="C3", s=18,
                       label=f"failed/unstable ({bad.sum()})")
            ax.legend(fontsize=7)
        if log:
            ax.set_yscale("log")
        ax.set_xlabel(_short(name), fontsize=8)
        ax.set_ylabel(result, fontsize=8)
        ax.grid(alpha=0.3)
    ax = axes[n]
    if good.any():
        bins = min(30, max(5, int(np.sqrt(good.sum()))))
        yy = y[good]
        if _log_scale(yy):
            # results spanning decades (a resonance hit in a few samples): log-spaced bins,
            # numerical zeros counted in the first bin
            lo = _floor(yy)
            bins = np.geomspace(lo, yy.max(), bins + 1)
            yy = np.maximum(yy, lo)
            ax.set_xscale("log")
        ax.hist(yy, bins=bins, color="C0", alpha=0.8)
    ax.set_xlabel(result, fontsize=8)
    ax.set_ylabel("samples")
    ax.set_title(f"{good.sum()} of {len(y)} samples", fontsize=9)
    ax = axes[n + 1]
    ranking = sensitivity(df, inputs, result)
    names = [_short(k) for k, _ in ranking][::-1]
    raw = [v for _, v in ranking][::-1]
    rho = [0.0 if not np.isfinite(v) else v for v in raw]
    ax.barh(range(len(names)), np.abs(rho), color=["C2" if v >= 0 else "C1" for v in rho])
    for k, (v, r) in enumerate(zip(rho, raw)):
        # NaN: the input or the result does not vary over the successful samples
        ax.text(min(abs(v), 0.85) + 0.02, k, f"{v:+.2f}" if np.isfinite(r) else "constant",
                va="center", fontsize=7)
    ax.set_yticks(range(len(names)), names, fontsize=7)
    ax.set_xlim(0, 1)
    ax.set_xlabel("|Spearman rank correlation| (green +, orange −)", fontsize=8)
    ax.set_title("sensitivity", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    return path


def plot_study(df, out_dir: Path, results=None, progress=None) -> list:
    """A PNG per kept numeric result (or per name in ``results``); returns the paths.
    ``progress(done, total)`` is called after each figure."""
    from .store import FIXED
    fixed = {n for n, _ in FIXED}
    inputs = [c for c in df.attrs.get("inputs", [])] or _inputs_of(df)
    names = results or [c for c in df.columns if c not in fixed and c not in inputs
                        and df[c].dtype.kind == "f"]
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    if progress is not None:
        progress(0, len(names))
    for name in names:
        safe = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in name)
        paths.append(plot_result(df, inputs, name, out_dir / f"{safe}.png",
                                 title=f"{df.attrs.get('name', '')}: {name}".strip(": ")))
        if progress is not None:
            progress(len(paths), len(names))
    return paths


def _inputs_of(df) -> list:
    """Input columns of a results frame: the parameters named in the study text."""
    import tomllib
    try:
        study = tomllib.loads(df.attrs.get("study", ""))
    except tomllib.TOMLDecodeError:
        return []
    return [p["path"] for p in study.get("parameters", []) if p.get("path") in df.columns]
