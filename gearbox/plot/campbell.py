"""Drawing of rotor results (matplotlib): the Campbell diagram and mode shapes along shafts.

Like :mod:`gearbox.plot.results`: draws into given axes or a new figure, returns it, saves only
when given a path, uses no pyplot and chooses no backend, and imports no other stage of gearbox
(results are read through their public attributes).
"""
from __future__ import annotations

import numpy as np

from .results import new_figure, save

__all__ = ["draw_campbell", "plot_campbell", "draw_mode_shapes", "plot_mode_shapes"]

WHIRL_STYLE = {"forward": ("C0", "^"), "backward": ("C3", "v"), "planar": ("0.35", ".")}
THRESHOLD = 0.2


def _label(w):
    return "forward" if w > THRESHOLD else "backward" if w < -THRESHOLD else "planar"


def draw_campbell(result, ax=None):
    """Whirl frequencies against input speed, coloured by whirl (forward, backward, planar),
    with the excitation lines (mesh orders dashed, shaft orders dotted) and their crossings.

    ``result``: a :class:`~gearbox.solve.campbell.CampbellResult`. Returns the axes.
    """
    if ax is None:
        ax = new_figure(figsize=(9, 6)).subplots()
    s = result.speeds_rpm
    F = result.frequencies_hz
    fmax = 1.05 * float(F.max())
    labels = np.vectorize(_label)(result.whirl)
    for k in range(F.shape[1]):
        ax.plot(s, F[:, k], color="0.8", lw=0.8, zorder=1)
    stride = max(1, s.size // 60)
    for name, (colour, marker) in WHIRL_STYLE.items():
        mask = labels[::stride] == name
        ss = np.broadcast_to(s[::stride, None], mask.shape)
        if mask.any():
            ax.scatter(ss[mask], F[::stride][mask], s=10, c=colour, marker=marker, zorder=2,
                       label=f"{name} whirl")
    for j, line in enumerate(result.lines):
        f = line["order"] * s / 60.0
        style = "--" if line["kind"] == "mesh" else ":"
        ax.plot(s, f, style, color="k" if line["kind"] == "mesh" else "0.4", lw=0.9, zorder=1)
        # label where the line leaves the plot (top edge or right edge)
        if f[-1] > 0.97 * fmax:
            # leaves through the top: a vertical label just right of the exit point
            ax.annotate(line["name"], (0.97 * fmax * 60.0 / line["order"], 0.97 * fmax),
                        xytext=(3, 0), textcoords="offset points", fontsize=7, ha="left",
                        va="top", rotation=90)
        else:
            ax.annotate(line["name"], (s[-1], f[-1]), fontsize=7, ha="right",
                        va="bottom" if j % 2 else "top",
                        bbox={"fc": "w", "ec": "none", "alpha": 0.7, "pad": 0.5})
    if result.crossings:
        cx = [c["speed_rpm"] for c in result.crossings]
        cy = [c["frequency_hz"] for c in result.crossings]
        ax.scatter(cx, cy, s=30, facecolors="none", edgecolors="C1", zorder=3,
                   label=f"{len(cx)} crossings")
    ax.set_xlim(s[0], s[-1])
    ax.set_ylim(0, fmax)
    ax.set_xlabel("input speed [rpm]")
    ax.set_ylabel("natural frequency [Hz]")
    ax.set_title(f"Campbell diagram {result.name} ({F.shape[1]} modes, basis {result.basis})")
    ax.legend(fontsize=8, loc="lower right", bbox_to_anchor=(1.0, 0.12), framealpha=0.9)
    ax.grid(True, alpha=0.3)
    return ax


def plot_campbell(result, path):
    """Campbell diagram into a file (PNG, PDF, SVG). Returns the path."""
    ax = draw_campbell(result)
    return save(ax.figure, path)


def draw_mode_shapes(shapes, fig=None):
    """Mode shapes along each shaft, one row per mode: bending deflection x, y (left), the
    rotations theta_x, theta_y (middle) and axial z, torsion theta_z (right) against axial
    position, gears marked. Shapes are scaled to a largest translation of 1 m, so rotations are
    in rad on the same scale.

    ``shapes``: a sequence of :class:`~gearbox.solve.mode_shapes.ShaftModeShape`.
    Returns the figure.
    """
    n = len(shapes)
    if fig is None:
        fig = new_figure(figsize=(13, 2.5 * n + 0.6))
    axes = fig.subplots(n, 3, squeeze=False)
    panels = ((("x", "-"), ("y", "--")), (("theta_x", "-"), ("theta_y", "--")),
              (("z", "-"), ("theta_z", "--")))
    for row, shape in zip(axes, shapes):
        for k, (name, sh) in enumerate(shape.shafts.items()):
            z = np.asarray(sh["position"]) * 1e3
            c = f"C{k}"
            for ax, pair in zip(row, panels):
                for lab, style in pair:
                    v = np.asarray(sh[lab], dtype=float)
                    if np.isfinite(v).any():
                        ax.plot(z, v, style, color=c, marker=".", ms=3, label=f"{name} {lab}")
            for g, zg in sh["gears"].items():
                for ax in row:
                    ax.axvline(zg * 1e3, color=c, alpha=0.25, lw=3)
                row[0].annotate(g, (zg * 1e3, 0.92 - 0.1 * k), xycoords=("data", "axes fraction"),
                                fontsize=7, color=c, ha="center")
        share = ", ".join(f"{g} {v:.0%}" for g, v in shape.gear_energy.items())
        row[0].set_title(f"mode {shape.index}: {shape.frequency_hz:.1f} Hz, "
                         f"{shape.kind.replace('_', ' ')}; kinetic energy in gears: {share}",
                         fontsize=8, loc="left")
        row[0].set_ylabel("deflection [m]")
        row[1].set_ylabel("rotation [rad]")
        row[2].set_ylabel("axial [m], torsion [rad]")
        for ax in row:
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=6, ncol=2, loc="lower right")
    for ax in axes[-1]:
        ax.set_xlabel("position along shaft [mm]")
    return fig


def plot_mode_shapes(shapes, path):
    """Mode shapes into a file. Returns the path."""
    return save(draw_mode_shapes(shapes), path)
