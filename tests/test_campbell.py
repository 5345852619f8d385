"""Gyroscopic, speed-dependent modes and the Campbell diagram against closed forms.

- a rigid disc at the tip of a massless Euler cantilever: the forward/backward whirl
  frequencies solve det([[k11 - m w^2, k12], [k12, k22 - J_d w^2 +- J_p Omega w]]) = 0;
- a spinning simply supported Rayleigh beam: E I a^4 - (rho A + rho I a^2) w^2 +- rho I_p Omega
  a^2 w = 0 for a = k pi / L (the shaft elements' own gyroscopic matrix);
- the Jeffcott rotor's rocking mode on a description (disc at mid-span): k_r from the unit-moment
  deflection of a Timoshenko beam on its bearings;
- the modal truncation of the basis against the full basis.
"""
import math
from pathlib import Path

import numpy as np
import pytest

from gearbox.cli.main import main
from gearbox.io.description_file import load
from gearbox.model.shaft_fe import Section, shaft_matrices
from gearbox.solve.campbell import RPM, GyroscopicModes, campbell, gyroscopic_modes, whirl_label

EXAMPLE = Path(__file__).parents[1] / "examples" / "spur_pair_shafts.toml"


def test_disc_on_cantilever_forward_backward_split():
    E, d, L = 2.07e11, 0.02, 0.3
    EI = E * math.pi * d ** 4 / 64
    m, Jd, Jp = 5.0, 0.02, 0.04
    kb = EI * np.array([[12 / L ** 3, -6 / L ** 2], [-6 / L ** 2, 4 / L]])   # tip (w, dw/dz)
    # DOFs x, y, theta_x, theta_y; theta_y = dx/dz, theta_x = -dy/dz
    K = np.zeros((4, 4))
    K[np.ix_([0, 3], [0, 3])] = kb
    s = np.array([1.0, -1.0])
    K[np.ix_([1, 2], [1, 2])] = kb * np.outer(s, s)
    M = np.diag([m, m, Jd, Jd])
    G = np.zeros((4, 4))
    G[2, 3], G[3, 2] = Jp, -Jp
    pairs = (np.array([0, 3]), np.array([1, 2]), np.array([1.0, -1.0]), np.array([1.0, 1.0]))
    gm = GyroscopicModes.of(M, K, G, pairs)
    for speed in (300.0, 2000.0, -800.0):
        f, w = gm.at(speed)
        for sign, label in ((1, "forward"), (-1, "backward")):
            p = np.poly1d([-m, 0, kb[0, 0]]) * np.poly1d([-Jd, sign * Jp * abs(speed), kb[1, 1]])
            r = (p - kb[0, 1] ** 2).r
            exact = np.sort(r[(abs(r.imag) < 1e-6) & (r.real > 0)].real) / (2 * math.pi)
            ours = np.sort(f[[whirl_label(x) == label for x in w]])
            assert np.allclose(ours, exact, rtol=1e-10), (speed, label)


def test_spinning_simply_supported_beam():
    E, G, rho, d, L, n = 2.07e11, 7.96e10, 7850.0, 0.08, 0.6, 40
    A, I = math.pi * d * d / 4, math.pi * d ** 4 / 64
    K, M, G1 = shaft_matrices(np.linspace(0, L, n + 1), Section(E, G, rho, A, I, math.inf),
                              torsion=False)
    keep = [i for i in range(K.shape[0]) if i % 6 in (0, 1, 3, 4) and i not in (0, 1, 6 * n, 6 * n + 1)]
    K, M, G1 = (X[np.ix_(keep, keep)] for X in (K, M, G1))
    lab = np.array([i % 6 for i in keep])
    ix = np.r_[np.flatnonzero(lab == 0), np.flatnonzero(lab == 4)]
    iy = np.r_[np.flatnonzero(lab == 1), np.flatnonzero(lab == 3)]
    h = ix.size // 2
    gm = GyroscopicModes.of(M, K, G1, (ix, iy, np.r_[np.ones(h), -np.ones(h)], np.ones(2 * h)))
    speed = 10000.0
    f, w = gm.at(speed, 6)
    for k in (1, 2, 3):
        a = k * math.pi / L
        for sign, label in ((1, "forward"), (-1, "backward")):
            exact = max(np.roots([-(rho * A + rho * I * a * a), sign * 2 * rho * I * speed * a * a,
                                  E * I * a ** 4])) / (2 * math.pi)
            ours = f[[whirl_label(x) == label for x in w]][k - 1]
            assert ours == pytest.approx(exact, rel=2e-5 * k ** 2), (k, label)


def test_jeffcott_rocking_whirl():
    from test_rotor import jeffcott

    from gearbox.model.rotor import shaft_section
    tx = jeffcott(density=7.85)
    sec = shaft_section(tx.shafts[0])
    L, kb = 0.5, 1e14
    kr = 1 / (L / (12 * sec.E * sec.I) + 1 / (L * sec.kappa * sec.G * sec.A) + 2 / (kb * L * L))
    Jd, Jp = 0.05, 0.1
    gm = gyroscopic_modes(tx, 6)
    for speed in (0.0, 1000.0, 5000.0):
        f, w = gm.at(speed, 6)
        fw = (Jp * speed + math.sqrt((Jp * speed) ** 2 + 4 * Jd * kr)) / (2 * Jd) / (2 * math.pi)
        bw = (-Jp * speed + math.sqrt((Jp * speed) ** 2 + 4 * Jd * kr)) / (2 * Jd) / (2 * math.pi)
        assert np.min(np.abs(f / fw - 1)) < 2e-4
        assert np.min(np.abs(f / bw - 1)) < 2e-4
        if speed:
            assert whirl_label(w[np.argmin(np.abs(f - fw))]) == "forward"
            assert whirl_label(w[np.argmin(np.abs(f - bw))]) == "backward"


def test_truncated_basis_against_full_basis():
    """The default basis (max(3 n, 30) modes) against all modes, at 3000 rad/s input."""
    tx = load(EXAMPLE)
    f_full, _ = gyroscopic_modes(tx, 12, basis=10 ** 6).at(3000.0, 12)
    f_cut, _ = gyroscopic_modes(tx, 12).at(3000.0, 12)
    assert np.all(f_cut >= f_full * (1 - 1e-9))            # a Ritz basis: upper bounds
    assert np.abs(f_cut / f_full - 1).max() < 1e-4


def test_massless_pair_rocking_split_against_ross():
    """Issue 14: ROSS shows the 3657.6 Hz gear rocking mode at 3333.5 / 4013.3 Hz at 3000 rad/s
    (massless shafts). Our disc inertias are the 20 mm blanks', ROSS's were explicit: 0.3 %."""
    import tomllib

    from gearbox.model.validation import transmission_from_dict
    d = tomllib.loads(EXAMPLE.read_text())
    for s in d["shafts"]:
        s["model"] = "fe"
    f, w = gyroscopic_modes(transmission_from_dict(d), 12).at(3000.0, 12)
    assert min(abs(f - 3333.5)) / 3333.5 < 3e-3 and min(abs(f - 4013.3)) / 4013.3 < 3e-3


def test_campbell_crossings_lie_on_their_lines():
    tx = load(EXAMPLE)
    c = campbell(tx, 0.0, 20000.0, 101, n_modes=8)
    assert c.frequencies_hz.shape == (101, 8)
    assert c.crossings
    names = {ln["name"] for ln in c.lines}
    assert {"mesh mesh order 1", "input shaft order 1", "output shaft order 1"} <= names
    for x in c.crossings:
        assert x["frequency_hz"] == pytest.approx(x["order"] * x["speed_rpm"] / 60.0)
        k = x["mode"] - 1
        assert np.interp(x["speed_rpm"], c.speeds_rpm, c.frequencies_hz[:, k]) == pytest.approx(
            x["frequency_hz"], rel=1e-3)
    # mesh order 1 of the 27-tooth pinion: the first crossing of mode 1 at f1 * 60 / 27 rpm
    f1 = c.frequencies_hz[0, 0]
    first = [x for x in c.crossings if x["line"] == "mesh mesh order 1" and x["mode"] == 1]
    assert first[0]["speed_rpm"] == pytest.approx(f1 * 60 / 27, rel=1e-3)


def test_cli_campbell_writes_json_csv_png(tmp_path, capsys):
    out = tmp_path / "c"
    rc = main(["campbell", str(EXAMPLE), "--from", "0", "--to", "12000", "--points", "40",
               "--json", str(out.with_suffix(".json")), "--csv", str(out.with_suffix(".csv")),
               "--plot", str(out.with_suffix(".png"))])
    assert rc == 0
    import json
    data = json.loads(out.with_suffix(".json").read_text())
    assert len(data["speeds_rpm"]) == 40 and data["crossings"]
    assert out.with_suffix(".csv").read_text().startswith("speed_rpm,f1_hz")
    assert out.with_suffix(".png").stat().st_size > 10000
    text = capsys.readouterr().out
    assert "crossing" in text


def test_cli_campbell_bad_range_exit_2(capsys):
    assert main(["campbell", str(EXAMPLE), "--from", "100", "--to", "50"]) == 2
    assert "--to" in capsys.readouterr().err


def test_mode_shapes_export_and_gear_energy(tmp_path, capsys):
    from gearbox.solve.mode_shapes import mode_shapes, shapes_csv_text
    tx = load(EXAMPLE)
    shapes = mode_shapes(tx, [2, 3])
    s = shapes[0]
    assert s.index == 2 and s.frequency_hz == pytest.approx(483.6, abs=0.1)
    d = s.shafts["input"]
    assert len(d["position"]) == 21 and d["position"][10] == pytest.approx(0.1)
    # simply supported on stiff bearings: tiny deflection at the bearings, largest translation 1
    top = max(max(abs(v) for v in sh[k]) for sh in s.shafts.values() for k in ("x", "y", "z"))
    assert top == pytest.approx(1.0)
    assert 0 < sum(s.gear_energy.values()) < 1          # the shafts carry the rest
    assert shapes_csv_text(shapes).count("\n") == 1 + 2 * 2 * 21
    rc = main(["mode-shapes", str(EXAMPLE), "--modes", "2-3", "--json", str(tmp_path / "s.json"),
               "--plot", str(tmp_path / "s.png")])
    assert rc == 0 and (tmp_path / "s.png").stat().st_size > 10000
    assert main(["mode-shapes", str(EXAMPLE), "--modes", "1"]) == 2
    assert "rigid" in capsys.readouterr().err


def test_rigid_modes_of_the_example():
    res = modal_analysis_of_example()
    assert res.rigid_modes == 1 and res.modes[0].kinetic_shares["torsion"] > 0.99


def modal_analysis_of_example():
    from gearbox.solve.modes import modal_analysis
    return modal_analysis(load(EXAMPLE))


def test_cli_on_shaft_nodes(capsys):
    """`check` counts the shaft nodes' DOFs and those of the Craig-Bampton system the
    time-varying commands solve (tests/test_reduced_solvers.py); the massless 6-DOF-per-gear
    assembly (the paper's 3-DOF pair model) refuses the FE shafts with an error naming the
    field, never a silently massless answer."""
    from gearbox.core.errors import SpecError
    from gearbox.solve.reduced import pair_model
    assert main(["check", str(EXAMPLE)]) == 0
    out = capsys.readouterr().out
    assert "252 DOF" in out and "36 after the Craig-Bampton reduction" in out
    with pytest.raises(SpecError) as err:
        pair_model(load(EXAMPLE))
    assert err.value.problems[0].path == "shafts.input.model"
    assert "timoshenko" in str(err.value)
