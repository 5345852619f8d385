"""Exact stability flags and bisected unstable ranges (gearbox.solve.floquet_scan).

References, each independent of the scan: DOP853 shooting of the monodromy over the whole
period (gearbox.solve.shooting), the whole-system collocation product without the split into
uncoupled classes (CollocationShooting), the analytic first Mathieu tongue and a DOP853
bisection of its edges, and the one-speed-at-a-time scanner of the mesh-periodic stiffness.
"""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from periodic_cases import gear_pair, oscillator

from gearbox.io.description_file import load
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import shooting as sh
from gearbox.solve.collocation_shooting import CollocationShooting
from gearbox.solve.floquet_blocks import decompose
from gearbox.solve.floquet_scan import scan
from gearbox.solve.mesh_cycle import mesh_cycle_multipliers
from gearbox.solve.speed_map import speed_map_of_system
from gearbox.solve.stability import FloquetScanner


@pytest.fixture(scope="module")
def config1():
    tx = load("config1")
    return {case: build(tx, ModelSettings(case=case)) for case in ("I", "III")}


def _elastic(mu, n_rigid):
    """Moduli by decreasing size without the rigid pair(s), which are exactly 1."""
    m = np.sort(np.abs(mu))[::-1]
    return np.delete(m, np.argsort(np.abs(m - 1.0))[:2 * n_rigid])


@pytest.mark.parametrize("offset", [0.0, 2e-3])
def test_exact_multipliers_equal_dop853_over_the_whole_period(offset):
    """Shaft-order stiffness (3 pinion revs = 36 mesh cycles): every multiplier over the
    whole period equals DOP853's, inside the principal tongue and outside; offset h != 0
    couples the line-of-action and rocking rows (one class), h = 0 splits them."""
    system, info = gear_pair(contact_variation=0.3, shaft_variation=0.05, damping=2e-6,
                             offset=offset)
    scanner = FloquetScanner(system)
    from gearbox.solve.periodic import rigid_elastic
    _, _, w2 = rigid_elastic(system)
    f_c = 2 * np.sqrt(w2[0]) / (2 * np.pi) / info["mesh"]          # 2 f_1 = f_mesh
    found_unstable = False
    for f in (0.7 * f_c, f_c, 1.5 * f_c):
        ours = _elastic(scanner.exact_multipliers(f), 1)
        ref = np.sort(np.abs(sh.floquet_multipliers(system, f, rtol=1e-11)))[::-1]
        # the largest (the flag's) to 1e-5; all to the collocation's own accuracy at its
        # default step (order 6, 1 rad of the highest harmonic per sub-step: ~1e-4 here)
        assert ours[0] == pytest.approx(ref[0], rel=1e-5), f
        assert np.allclose(ours[:ref.size], ref, rtol=3e-4), f
        found_unstable |= ref[0] > 1.0
    assert found_unstable


@pytest.mark.parametrize("case", ["III"])
@pytest.mark.parametrize("speed", [23.90, 24.54, 47.74, 49.38, 78.08])
def test_mesh_periodic_false_positives_are_stable_exactly(config1, case, speed):
    """Configuration 1 with shaft orders (918 mesh cycles): the mesh-periodic part says
    unstable at these tongue edges, the exact whole period says stable; the split into
    classes agrees with the whole-system product (no split)."""
    system = config1[case]
    scanner = FloquetScanner(system)
    assert scanner.max_multiplier(speed) > 1.0 + 1e-6           # the old approximation
    P = sh.minimal_period(system, speed, include_force=False)
    whole = np.abs(np.linalg.eigvals(CollocationShooting(system).monodromy(speed, P)))
    ours = _elastic(scanner.exact_multipliers(speed), 1)
    ours = ours[np.abs(ours - 1.0) > 1e-9]                      # modes no mesh touches
    assert whole.max() < 1.0
    assert ours.max() == pytest.approx(whole.max(), rel=1e-4)
    r = scan(system, [speed])
    assert r.stable[0] == 1.0 and r.evaluations >= 1


def test_inside_a_shaft_order_tongue_exact_is_unstable(config1):
    system = config1["III"]
    P = sh.minimal_period(system, 24.2, include_force=False)
    whole = np.abs(np.linalg.eigvals(CollocationShooting(system).monodromy(24.2, P))).max()
    r = scan(system, [24.2])
    assert whole > 1.0 and r.stable[0] == 0.0
    assert r.max_multiplier[0] == pytest.approx(whole, rel=1e-3)


# ---- Mathieu: x'' + 2 zeta w x' + w^2 (1 + eps cos W t) x = 0 ---------------------------------
EPS, ZETA, WN = 0.2, 0.005, 100.0


def test_mathieu_tongue_between_grid_points_with_bisected_edges():
    """The first tongue W = 2 w +- sqrt((eps w / 2)^2 - (2 zeta w)^2) (first order) lies
    between the grid speeds; the scan finds it and its edges agree with a DOP853 bisection."""
    system = oscillator(stiffness=WN ** 2, modulation=EPS, damping=2 * ZETA / WN)[0]
    grid = np.array([20.0, 25.0, 30.0, 35.0, 40.0])              # W = 2 pi f
    res = 1e-5
    r = scan(system, grid, resolution=res)
    assert np.all(r.stable == 1.0)
    (lo, hi), = r.ranges

    def unstable(f):
        return np.abs(sh.floquet_multipliers(system, f, rtol=1e-11)).max() > 1.0 + 1e-6

    def edge(a, b):                                               # a stable, b unstable
        while abs(b - a) > 1e-8 * a:
            m = 0.5 * (a + b)
            a, b = (a, m) if unstable(m) else (m, b)
        return 0.5 * (a + b)
    centre = 2 * WN / (2 * np.pi)
    ref_lo, ref_hi = edge(30.0, centre), edge(35.0, centre)
    # each end on the stable side of the exact edge, within the resolution
    assert ref_lo - res * ref_lo - 1e-6 <= lo <= ref_lo + 1e-6
    assert ref_hi - 1e-6 <= hi <= ref_hi + res * ref_hi + 1e-6
    half = np.sqrt((EPS * WN / 2) ** 2 - (2 * ZETA * WN) ** 2) / (2 * np.pi)
    # first-order theory: edges within O(eps^2) of the tongue's width
    assert lo == pytest.approx(centre - half, abs=0.05 * 2 * half)
    assert hi == pytest.approx(centre + half, abs=0.05 * 2 * half)


def test_narrow_tongue_between_map_speeds_is_found(config1):
    """Configuration 1, case I: the combination tongue f_mesh = f_n7 + f_n9 near 209.7 Hz
    (0.3 Hz wide) between grid speeds 1.8 Hz apart."""
    system = config1["I"]
    grid = np.geomspace(200.0, 220.0, 12)
    r = scan(system, grid)
    assert np.all(r.stable == 1.0)
    (lo, hi), = r.ranges
    assert 209.4 < lo < 209.6 and 209.7 < hi < 209.9
    old = FloquetScanner(system)                                  # per speed, whole system
    assert old.max_multiplier(0.5 * (lo + hi)) > 1.0 + 1e-6
    for f in (lo, hi):
        assert old.max_multiplier(f) <= 1.0 + 1e-6
    for f in (lo * (1 + 2e-4), hi * (1 - 2e-4)):
        assert old.max_multiplier(f) > 1.0 + 1e-6


def test_batched_mesh_cycle_equals_the_scanner(config1):
    """All speeds at once against one speed at a time, on each uncoupled class."""
    speeds = np.geomspace(1.0, 1800.0, 25)
    blocks = decompose(config1["I"]).blocks
    assert len(blocks) == 2                       # h = 0: line of action and rocking apart
    for b in blocks:
        got = mesh_cycle_multipliers(b.system, speeds, 918)
        ref = [CollocationShooting(b.system).max_multiplier(f, 1.0 / (27 * f)) for f in speeds]
        assert np.allclose(got, ref, rtol=1e-12)


def test_speed_map_reports_intervals_json_and_csv(config1, tmp_path):
    speeds = np.linspace(46.0, 51.0, 11)
    r = speed_map_of_system(config1["I"], speeds, [0, 918, 1836], ["pinion.y"],
                            stability={})
    (lo, hi), = r.unstable_intervals
    bad = r.unstable_speeds_hz
    assert lo < bad.min() and hi > bad.max() and r.stability["resolution"] == 1e-4
    assert r.as_dict()["unstable_intervals"] == [[lo, hi]]
    csv = tmp_path / "m.csv"
    done = subprocess.run([sys.executable, "-m", "gearbox.cli.main", "speedmap", "config1",
                           "--case", "I", "--from", "46", "--to", "51", "--points", "6",
                           "--csv", str(csv), "--json", str(tmp_path / "m.json")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "unstable speed ranges" in done.stdout
    rows = (tmp_path / "m_unstable_ranges.csv").read_text().splitlines()
    assert rows[0].startswith("model,unstable from [Hz]") and len(rows) == 2
    a, b = map(float, rows[1].split(",")[1:3])
    assert a == pytest.approx(lo, rel=2e-4) and b == pytest.approx(hi, rel=2e-4)
    data = json.loads((tmp_path / "m.json").read_text())["maps"]["LTV"]
    assert data["unstable_intervals"] == [[a, b]]


@pytest.fixture(scope="module")
def spinning_pair():
    """The Timoshenko pair of examples/spur_pair_shafts.toml with its gyroscopic term: the mean
    generator of each class depends on the speed."""
    from pathlib import Path
    tx = load(Path(__file__).parents[1] / "examples" / "spur_pair_shafts.toml")
    system = build(tx, ModelSettings(gyroscopic=True))
    assert system.has_gyroscopic
    return system


def test_batched_mesh_cycle_with_speed_dependent_mean_system_equals_the_scanner(spinning_pair):
    """The batched pass (node maps from one eigen-analysis of each speed's mean generator)
    against the one-speed collocation product (matrix exponentials of that speed's system)."""
    speeds = np.geomspace(5.0, 200.0, 7)
    blocks = decompose(spinning_pair).blocks
    assert max(b.system.n_dof for b in blocks) >= 12        # the spin couples the planes
    for b in blocks:
        got = mesh_cycle_multipliers(b.system, speeds, 918)
        ref = [CollocationShooting(b.system).max_multiplier(f, 1.0 / (27 * f)) for f in speeds]
        assert np.allclose(got, ref, rtol=1e-11)


def _reference_node_maps(A, Bin, Cz, h, nodes, L):
    """The node maps one speed and node at a time by scipy.linalg.expm of the augmented
    generator (the integrals of e^{(t - tau) A} B tau^k / k! as its top-right blocks)."""
    from math import factorial

    from scipy.linalg import expm
    n2, r = Bin.shape
    s = nodes.size
    N = n2 + s * r
    out = []
    for b in range(h.size):
        Ab = np.zeros((N, N))
        Ab[:n2, :n2] = A[b] if A.ndim == 3 else A
        Ab[:n2, n2:n2 + r] = Bin
        for k in range(s - 1):
            Ab[n2 + k * r:n2 + (k + 1) * r, n2 + (k + 1) * r:n2 + (k + 2) * r] = np.eye(r)
        Ec, Wc = [], []
        for c in nodes[1:]:
            X = expm(c * h[b] * Ab)
            Ik = [X[:n2, n2 + k * r:n2 + (k + 1) * r] for k in range(s)]
            Ec.append(X[:n2, :n2])
            Wc.append(np.stack([sum(L[j, k] * factorial(k) / h[b] ** k * Ik[k]
                                         for k in range(s)) for j in range(s)]))
        out.append((Ec[-1], Wc[-1], np.stack([Cz @ e for e in Ec]),
                    np.stack([Cz @ w for w in Wc])))
    return [np.stack(x) for x in zip(*out)]


def test_node_maps_of_both_routes_equal_scipy_expm(spinning_pair, config1, monkeypatch):
    """The node maps by the eigen-analysis of the mean generator and by the batched Taylor
    exponentials of the augmented generator (node times reached by the semigroup property)
    both equal scipy.linalg.expm of the augmented generator at every node, for
    speed-independent and per-speed (gyroscopic) mean generators; and speeds whose
    eigenvectors are too ill-conditioned take the exponential: with the condition limit at 0
    every speed does, with the same multipliers."""
    from gearbox.solve import mesh_cycle as mcy
    from gearbox.transient.integrators import ModalModel, lagrange_monomials, lobatto_nodes
    nodes = lobatto_nodes(6)
    L = lagrange_monomials(nodes)
    f = np.geomspace(5.0, 1800.0, 9)
    for system in (config1["I"], spinning_pair):
        for b in decompose(system).blocks:
            model = ModalModel(b.system, np.zeros(0, dtype=np.int64))
            A = (np.array([model.at_speed(x).A for x in f]) if b.system.has_gyroscopic
                 else model.A)
            Cz, Bin = model.Cz, model.B
            live = np.any(Cz != 0, axis=1) | np.any(Bin != 0, axis=0)
            Cz, Bin = Cz[live] @ model.T_out, Bin[:, live]        # in the modal state
            h = 1e-4 * 30.0 / f
            ref = _reference_node_maps(A, Bin, Cz, h, nodes, L)
            eig = mcy._cycle_maps(mcy._eigen_parts(A, Bin), Cz, h, nodes, L)
            taylor = mcy._cycle_maps_expm(np.broadcast_to(A, (f.size,) + model.A.shape), Bin,
                                          Cz, h, nodes, L)
            for got in (eig, taylor):
                for a, c in zip(got, ref):
                    assert a.shape == c.shape
                    assert np.abs(a - c).max() < 1e-12 * np.abs(c).max()
        blocks = [b for b in decompose(system).blocks if not b.system.has_gyroscopic]
        for b in blocks:
            mu = mesh_cycle_multipliers(b.system, f, 918)
            monkeypatch.setattr(mcy, "EIG_CONDITION_LIMIT", 0.0)
            again = mesh_cycle_multipliers(b.system, f, 918)
            monkeypatch.undo()
            assert np.allclose(again, mu, rtol=1e-12)
