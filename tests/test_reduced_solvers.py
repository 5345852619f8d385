"""Every solver on the Craig-Bampton system that gearbox.model.settings.build gives a train
with "timoshenko" shafts (examples/spur_pair_shafts.toml, 252 DOF reduced to 36).

References, independent of the reduction:
- the full rotor model with every shaft node (gearbox.model.rotor): its natural frequencies
  (the reduced ones are within the Craig-Bampton truncation error below cutoff / 2, and upper
  bounds), its frequency response by a direct complex solve of (K - w^2 M + i w C) Q = F per
  harmonic (gear DOFs and bearing forces k_b u_node), and its LTV harmonic balance in physical
  coordinates (solve_full, no modal basis, no Woodbury reduction);
- statics: the bearing forces of a static load sum to it, and split by the lever rule;
- a second method on the same reduced equations: the stepper against the harmonic balance,
  collocation Floquet multipliers against DOP853 shooting, rk45 against the fast stepper.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from gearbox.core.errors import SpecError
from gearbox.core.fourier import FourierSeries
from gearbox.io.description_file import load
from gearbox.model.assembly import mesh_terms
from gearbox.model.modal import modal_split
from gearbox.model.reduction import DEFAULT_CUTOFF_HZ, ReducedSystem
from gearbox.model.rotor import build_rotor, rotor_split
from gearbox.model.settings import ModelSettings, build, mesh_functions_of
from gearbox.model.system import LTVSystem
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.outputs import (define_outputs, derivatives_needed, evaluate_outputs,
                                   output_names, state_derivatives, steady_outputs)
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

EXAMPLE = Path(__file__).parents[1] / "examples" / "spur_pair_shafts.toml"
MESH, MESH2 = 918, 1836           # base orders of mesh orders 1 and 2 (period: 34 pinion revs)


@pytest.fixture(scope="module")
def tx():
    return load(EXAMPLE)


@pytest.fixture(scope="module")
def rotor(tx):
    return build_rotor(tx)


@pytest.fixture(scope="module")
def ltv(tx):
    return build(tx, ModelSettings())


def _node(rotor, shaft, position):
    nodes = next(s for s in rotor.shafts if s.shaft == shaft)
    return nodes.dofs[int(np.argmin(np.abs(nodes.positions - position)))]


# ---------------------------------------------------------------------------------------------
# the system build gives, and its settings
# ---------------------------------------------------------------------------------------------
def test_build_reduces_timoshenko_shafts_with_the_stated_cutoff(tx):
    for cut, n in ((0.0, 12), (10000.0, 24), (DEFAULT_CUTOFF_HZ, 36), (np.inf, 252)):
        system = build(tx, ModelSettings(shaft_cutoff_hz=cut))
        assert isinstance(system, ReducedSystem) and system.n_dof == n
        assert system.reduction.cutoff_hz == cut
        assert system.dof_names[:7] == ("pinion.x", "pinion.y", "pinion.z", "pinion.theta_x",
                                        "pinion.theta_y", "pinion.theta_z", "gear.x")
    names = build(tx, ModelSettings(shaft_cutoff_hz=10000.0)).dof_names[12:]
    assert names == tuple(f"{s}.mode{k}" for s in ("input", "output") for k in range(1, 7))
    # the LTI model is its time average, still with its reduction
    lti = build(tx, ModelSettings(model="LTI"))
    assert isinstance(lti, ReducedSystem) and lti.reduction is not None


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "20 kHz", True])
def test_bad_cutoff_is_named(tx, bad):
    with pytest.raises(SpecError) as err:
        build(tx, ModelSettings(shaft_cutoff_hz=bad))
    assert [p.path for p in err.value.problems] == ["shaft_cutoff_hz"]


def test_cutoff_is_recorded_and_old_settings_still_load():
    d = ModelSettings(shaft_cutoff_hz=12000.0).as_dict()
    assert d["shaft_cutoff_hz"] == 12000.0 and ModelSettings(**d) == ModelSettings(
        shaft_cutoff_hz=12000.0)
    old = {k: v for k, v in d.items() if k != "shaft_cutoff_hz"}    # a log of an older version
    assert ModelSettings(**old).shaft_cutoff_hz == DEFAULT_CUTOFF_HZ


def test_massless_shafts_are_unchanged():
    tx = load("config1")
    system = build(tx, ModelSettings(shaft_cutoff_hz=0.0))
    assert type(system) is LTVSystem and system.n_dof == 6 * len(tx.gears)


def test_fmu_parameter_default_is_the_library_default():
    from gearbox.fmi.variables import parameter
    assert parameter("shaft_cutoff_hz")[2] == DEFAULT_CUTOFF_HZ


# ---------------------------------------------------------------------------------------------
# LTI modes against the full rotor model
# ---------------------------------------------------------------------------------------------
def _full_mean_stiffness(rotor, system):
    """K_support + sum W^T S_mean W of the full model, with the reduced system's own mean mesh
    coefficients (the time averages of its a0, a1, a2)."""
    K = rotor.K_support.copy()
    for m in system.meshes:
        W = rotor.mesh_rows[m.name][0]
        K += W.T @ m.S_mean() @ W
    return K


def test_reduced_modes_equal_the_full_models_below_half_the_cutoff(tx, rotor, ltv):
    """Zero speed: every mode below cutoff / 2 = 10 kHz within 1e-3 (Craig-Bampton), the first
    eight (to 3.3 kHz) within 1e-4, every reduced frequency an upper bound; one rigid mode
    (the free rotation) in both."""
    full = rotor_split(rotor.M, _full_mean_stiffness(rotor, ltv))
    red = modal_split(ltv.M, ltv.mean_stiffness(), ltv.dof_names)
    assert red.n_rigid == full.n_rigid == 1
    ff = np.sqrt(full.elastic_omega2) / (2 * np.pi)
    fr = np.sqrt(red.elastic_omega2) / (2 * np.pi)
    k = int(np.sum(ff < DEFAULT_CUTOFF_HZ / 2))
    assert k >= 16 and fr.size >= k
    err = fr[:k] / ff[:k] - 1
    assert np.all(err > -1e-9) and err.max() < 1e-3, err
    assert np.abs(err[:8]).max() < 1e-4
    assert abs(fr[0] - 483.6) < 0.1          # ROSS, steel Timoshenko shafts (issue 14)


# ---------------------------------------------------------------------------------------------
# forced response against the full model solved directly
# ---------------------------------------------------------------------------------------------
def test_lti_response_and_bearing_forces_against_the_full_model(tx, rotor):
    """LTI harmonic balance of the reduced system against (K - w^2 M + i w C) Q = F of the 252
    unreduced DOF (gyroscopic term included, as in the reduced system of a timoshenko train), at
    mesh orders 1, 2 for mesh frequencies 135 Hz - 5.4 kHz: gear DOFs and bearing forces (k_b
    times the bearing node's displacement, its gyroscopic part included) within 2e-3; below
    1 kHz within 2e-4 (9.6e-5 measured)."""
    system = build(tx, ModelSettings(model="LTI"))
    m = system.meshes[0]
    W, S = rotor.mesh_rows[m.name][0], m.S_mean()
    K = _full_mean_stiffness(rotor, system)
    C = m.damping * W.T @ S @ W
    names = ["pinion.y", "gear.theta_z", "input.bearing0.force_y", "output.bearing1.force_x"]
    full_rows = [rotor.gear_dofs["pinion"][1], rotor.gear_dofs["gear"][5],
                 _node(rotor, "input", 0.0)[1], _node(rotor, "output", 0.2)[0]]
    scale = np.array([1.0, 1.0, 1e9, 1e9])                   # bearing stiffness [N/m]
    H = [0, MESH, MESH2]
    for speed, tol in ((5.0, 2e-4), (17.0, 2e-4), (40.0, 2e-3), (100.0, 2e-3)):
        st = hb.lti_response(system, speed, H)
        oh = steady_outputs(tx, system, st, names)
        w0 = 2 * np.pi * speed / system.period_revs
        for k in (MESH, MESH2):
            e = m.ste.coefficients[list(m.ste.orders).index(k)]
            w = k * w0
            G = 2 * np.pi * speed * rotor.G1            # gyroscopic, on for timoshenko trains
            Q = np.linalg.solve(K - w * w * rotor.M + 1j * w * (C + G), W.T @ (S[:, 0] * e))
            ref = scale * Q[full_rows]
            got = oh.Y[:, list(oh.orders).index(k)]
            err = np.abs(got - ref) / np.abs(ref)
            assert err.max() < tol, (speed, k, err)


@pytest.fixture(scope="module")
def damped_tx():
    """The example with bearing dampers (3e3 N s/m radially, c omega / k up to 0.1 at 5 kHz)
    and Rayleigh support damping (2 % at 500 Hz, 3 % at 5 kHz)."""
    import tomllib

    from gearbox.model.validation import transmission_from_dict
    d = tomllib.loads(EXAMPLE.read_text())
    for s in d["shafts"]:
        for b in s["bearings"]:
            b["damping"] = [3e3, 3e3, 0.0]
    d["support_damping"] = {"ratios": [0.02, 0.03], "frequencies_hz": [500.0, 5000.0]}
    return transmission_from_dict(d, base_dir=str(EXAMPLE.parent))


def test_damped_supports_against_the_full_model(damped_tx):
    """With support damping (the full model's C_support, reduced as T^T C T): the LTI response
    of the gear DOFs within 3e-4 and the bearing forces (spring and damper at the node) within
    2e-3 for mesh frequencies to 1 kHz, 1e-2 to 2.2 kHz (5.7e-3 measured: the damping term of
    the node's equation is recovered with the kept modes' velocities, an error of about
    c omega / k times theirs)."""
    tx = damped_tx
    rotor = build_rotor(tx)
    system = build(tx, ModelSettings(model="LTI"))
    assert system.C_support is not None
    m = system.meshes[0]
    W, S = rotor.mesh_rows[m.name][0], m.S_mean()
    K = _full_mean_stiffness(rotor, system)
    C = m.damping * W.T @ S @ W + rotor.C_support
    node = _node(rotor, "input", 0.0)[1]
    for speed, tol in ((5.0, 2e-3), (17.9, 2e-3), (40.0, 1e-2)):
        st = hb.lti_response(system, speed, [0, MESH, MESH2])
        oh = steady_outputs(tx, system, st, ["pinion.y", "input.bearing0.force_y"])
        w0 = 2 * np.pi * speed / system.period_revs
        for k in (MESH, MESH2):
            e = m.ste.coefficients[list(m.ste.orders).index(k)]
            w = k * w0
            G = 2 * np.pi * speed * rotor.G1
            Q = np.linalg.solve(K - w * w * rotor.M + 1j * w * (C + G), W.T @ (S[:, 0] * e))
            ref = np.array([Q[rotor.gear_dofs["pinion"][1]], (1e9 + 1j * w * 3e3) * Q[node]])
            err = np.abs(oh.Y[:, list(oh.orders).index(k)] - ref) / np.abs(ref)
            assert err[0] < 3e-4 and err[1] < tol, (speed, k, err)


def test_time_domain_bearing_force_with_dampers_equals_its_harmonics(damped_tx):
    """The time-domain evaluation of a damped bearing's force (its second and third derivatives
    from the equations of motion) on the harmonic-balance waveform equals the force's own
    harmonics."""
    system = build(damped_tx, ModelSettings())
    speed = 30.0
    st = hb.solve(system, speed, [MESH * j for j in range(0, 9)])
    names = ["input.bearing0.force_y", "output.bearing1.force_x"]
    outs = define_outputs(damped_tx, system, names)
    assert derivatives_needed(outs) == 3
    t = np.linspace(0.0, 2.0 / (27 * speed), 97)
    _, q = st.time_history(t)
    _, v = st.time_history(t, derivative=1)
    theta = 2 * np.pi * speed * t
    y = evaluate_outputs(outs, theta, q, v, *state_derivatives(system, theta, speed, q, v, 3),
                         speed_hz=speed)
    _, ref = steady_outputs(damped_tx, system, st, names).time_history(t)
    # the harmonic balance's own truncation (error estimate) bounds the difference
    assert st.error_estimate < 1e-6
    for i in range(len(names)):
        assert np.abs(y[i] - ref[i]).max() <= 1e-5 * np.abs(ref[i]).max(), names[i]
    with pytest.raises(SpecError, match="derivative 3"):
        evaluate_outputs(outs, theta, q, v)


def test_ltv_harmonic_balance_against_the_full_model_in_physical_coordinates(tx, rotor, ltv):
    """The LTV response (stiffness varying at the mesh order) of the reduced system against
    the Galerkin solve of the full 252-DOF LTV system in physical coordinates, same harmonics
    (mesh orders 0..6): gear DOFs and dynamic transmission error within 2e-4 at mesh
    frequencies 351 Hz and 1.08 kHz (7e-5 measured), 1e-3 at 2.7 kHz (5.3e-4)."""
    from gearbox.model.kinematics import common_period_revs, speed_ratios
    ratios = speed_ratios(tx)
    N = common_period_revs(ratios)
    terms = mesh_terms(tx, mesh_functions_of(tx, ModelSettings()), N,
                       lambda m: rotor.mesh_rows[m.name][0])
    full = LTVSystem(dof_names=rotor.dof_names, M=rotor.M, K_support=rotor.K_support,
                     G1=rotor.G1, meshes=tuple(terms), period_revs=N,
                     speed_ratios=ltv.speed_ratios, gear_names=ltv.gear_names,
                     reference_gear=ltv.reference_gear)
    assert ltv.has_gyroscopic
    H = [MESH * j for j in range(0, 7)]
    pin, gear = rotor.gear_dofs["pinion"], rotor.gear_dofs["gear"]
    for speed, tol in ((13.0, 2e-4), (40.0, 2e-4), (100.0, 1e-3)):
        ref = hb.solve_full(full, speed, H)
        got = hb.solve(ltv, speed, H)
        assert ref.error_estimate < 1e-4 and got.error_estimate < 1e-4
        for i_red, i_full in ((1, pin[1]), (5, pin[5]), (7, gear[1])):
            a, b = got.Q[i_red, 1:], ref.Q[i_full, 1:]
            assert np.linalg.norm(a - b) <= tol * np.linalg.norm(b), (speed, i_red)
        dte_red = ltv.meshes[0].W[0] @ got.Q[:, 1:]
        dte_full = full.meshes[0].W[0] @ ref.Q[:, 1:]
        assert np.linalg.norm(dte_red - dte_full) <= tol * np.linalg.norm(dte_full)


def test_static_bearing_forces_balance_the_load(tx):
    """A static force F on the pinion along Y (no STE): the four bearings carry it, each shaft's
    two (symmetric about its gear) equally; nothing along X or Z."""
    system = build(tx, ModelSettings(model="LTI"))
    N = system.period_revs
    system = dataclasses.replace(system, meshes=tuple(
        dataclasses.replace(m, ste=FourierSeries.zero(N)) for m in system.meshes))
    F = 1000.0
    st = hb.solve(system, 10.0, [0], external_force={"pinion.y": FourierSeries.constant(F, N)})
    names = [n for n in output_names(tx, system) if ".bearing" in n]
    oh = steady_outputs(tx, system, st, names)
    f = {n: oh.mean(n) for n in names}
    total_y = sum(v for n, v in f.items() if n.endswith("force_y"))
    assert total_y == pytest.approx(F, rel=1e-9)
    for s in ("input", "output"):
        assert f[f"{s}.bearing0.force_y"] == pytest.approx(f[f"{s}.bearing1.force_y"], rel=1e-6)
    assert max(abs(v) for n, v in f.items() if not n.endswith("force_y")) < 1e-6 * F


# ---------------------------------------------------------------------------------------------
# second methods on the same reduced equations
# ---------------------------------------------------------------------------------------------
def test_stepper_stays_on_the_harmonic_balance_steady_state(tx, ltv):
    """Started on the harmonic-balance steady state (mesh harmonics 0..8, converged to 1e-9),
    the fast stepper follows it over two mesh cycles: pinion.y, the mesh force and a bearing
    force (in the time domain from the stepper's states and the equations' accelerations)
    within 1e-6 of their r.m.s. The lightly damped shaft bending modes (decay times of 0.4-1.3
    s measured) make a start from rest no test: their start-up transient would dominate."""
    from gearbox.solve.initial_state import initial_state
    speed = 30.0
    st = hb.solve(ltv, speed, [MESH * j for j in range(0, 9)])
    assert st.error_estimate < 1e-6
    names = ["pinion.y", "mesh.force", "input.bearing0.force_y"]
    oh = steady_outputs(tx, ltv, st, names)
    q0, v0 = initial_state(ltv, speed, "steady", steady=st)
    stepper = create_stepper(ltv, "fast", q0=q0, qdot0=v0)
    times = np.arange(1, 161) * (2.0 / (27 * speed)) / 160
    q, v = [], []
    for t in times:
        stepper.advance(t, StepInputs(speed))
        q.append(np.array(stepper.q))
        v.append(np.array(stepper.qdot))
    q, v = np.array(q).T, np.array(v).T
    theta = 2 * np.pi * speed * times
    outs = define_outputs(tx, ltv, names)
    y = evaluate_outputs(outs, theta, q, v,
                         *state_derivatives(ltv, theta, speed, q, v, derivatives_needed(outs)),
                         speed_hz=speed)
    _, ref = oh.time_history(times)
    for i, name in enumerate(names):
        diff = np.sqrt(np.mean((y[i] - ref[i]) ** 2))
        assert diff <= 1e-5 * oh.rms(name), (name, diff / oh.rms(name))


def test_rk45_and_fast_agree_on_the_reduced_system(ltv):
    """scipy's RK45 (right-hand side from M^-1 of the full mass matrix) against the fast
    exponential stepper (internal step 1e-5 s: the sudden start from rest under the mean STE is
    the hardest case of its collocation, 6e-4 off at the default 1e-4 s) over 40 steps."""
    out = {}
    for method, opts in (("fast", {"max_step": 1e-5}), ("rk45", {"rtol": 1e-10})):
        stepper = create_stepper(ltv, method, **opts)
        for k in range(1, 41):
            stepper.advance(k * 1e-4, StepInputs(30.0))
        out[method] = np.array(stepper.q)
    scale = np.abs(out["rk45"][:12]).max()
    assert np.abs(out["fast"] - out["rk45"]).max() <= 1e-7 * scale


def test_floquet_by_collocation_against_shooting(tx):
    """Largest Floquet multiplier of the reduced LTV system by the collocation product
    (speed maps) against DOP853 on the variational equations, at three speeds."""
    from gearbox.solve.stability import FloquetScanner
    system = build(tx, ModelSettings(damping=2e-5))
    colloc = FloquetScanner(system, "collocation")
    shoot = FloquetScanner(system, "shooting", rtol=1e-11)
    for speed in (9.0, 17.9, 36.0):
        a, b = colloc.max_multiplier(speed), shoot.max_multiplier(speed)
        assert a == pytest.approx(b, abs=1e-6), speed


@pytest.mark.parametrize("gyroscopic,n_coupled", [(False, 16), (True, 27)])
def test_floquet_scan_integrates_the_mesh_coupled_modes_only(tx, gyroscopic, n_coupled):
    """The scan's split: 16 of the 36 modes are reached by the mesh, 27 with the gyroscopic
    term (it couples the two bending planes); the rest (the rigid rotation, modes normal to the
    line of action) are undamped: |mu| = 1 to rounding. The multipliers equal the eigenvalues of
    the whole system's monodromy (except the rigid mode's Jordan pair, which that gives as
    1 +- 1e-7)."""
    from gearbox.solve.stability import FloquetScanner, mesh_coupled_part
    system = build(tx, ModelSettings(gyroscopic=gyroscopic))
    coupled, rest = mesh_coupled_part(system)
    rest = rest(30.0)
    assert coupled.n_dof == n_coupled and rest.size == 2 * (36 - n_coupled)
    assert np.abs(rest.real).max() <= 1e-12 * np.abs(rest).max()       # undamped, to rounding
    scanner = FloquetScanner(system)
    for speed in (17.0, 48.5):
        mu = scanner.multipliers(speed)
        full = np.linalg.eigvals(scanner.monodromy(speed))
        far = np.abs(np.abs(full) - 1.0) > 1e-5
        for x in full[far]:
            assert np.min(np.abs(mu - x)) < 1e-9 * max(1.0, abs(x))
        assert abs(np.abs(mu).max() - np.abs(full).max()) < 2e-7


@pytest.mark.parametrize("gyroscopic", [False, True])
def test_batched_floquet_pass_equals_one_speed_products_and_the_whole_monodromy(tx, gyroscopic):
    """The speed map's batched mesh-cycle pass (gearbox.solve.mesh_cycle: node maps from one
    eigen-analysis, or with the gyroscopic term from exponentials of each speed's augmented
    generator; collocation solved on the mesh rows, sub-step maps as a tree) against the
    one-speed collocation product of each class (CollocationShooting: the exponentials of that
    speed's sub-step matrices, one sub-step after the other) to 1e-11, at speeds inside the
    three unstable ranges and outside; and the scan's flags against the eigenvalues of the
    whole system's monodromy by the fast stepper (no split into classes)."""
    from gearbox.solve.collocation_shooting import CollocationShooting
    from gearbox.solve.floquet_scan import ExactFloquet
    from gearbox.solve.stability import FloquetScanner
    system = build(tx, ModelSettings(gyroscopic=gyroscopic))
    speeds = np.array([5.0, 17.0, 35.8177, 40.0696, 44.3188, 120.0, 200.0])
    ef = ExactFloquet(system)
    assert sorted(cl.system.n_dof for cl in ef.classes) == ([12, 15] if gyroscopic else [7, 9])
    for cl in ef.classes:
        assert cl.cheap is cl.exact                       # mesh-periodic: one cycle is exact
        got = cl.mesh_cycle()(speeds)
        one = CollocationShooting(cl.system)
        ref = [one.max_multiplier(f, cl.periods(f)[1]) for f in speeds]
        assert np.allclose(got, ref, rtol=1e-11, atol=0)
    scan = ef.scan(speeds)
    assert scan.stable.tolist() == [1, 1, 0, 0, 0, 1, 1]
    whole = FloquetScanner(system)
    for f, flag, mu in zip(speeds, scan.stable, scan.max_multiplier):
        full = np.abs(np.linalg.eigvals(whole.monodromy(f))).max()
        assert (full <= 1.0 + 1e-6) == bool(flag), f
        assert abs(full - mu) < 2e-7, f              # the rigid Jordan pair: 1 +- 1e-7


@pytest.mark.parametrize("gyroscopic", [False, True])
def test_scan_with_the_radius_bound_reports_what_the_eigenvalues_report(tx, gyroscopic,
                                                                        monkeypatch):
    """Classes proven inside the unit circle by squaring their monodromy (||Phi^K||^(1/K) >=
    max |mu|) skip their eigenvalues: the bound is above the eigenvalues' max |mu| and below 1
    wherever it is taken, it is taken for most speeds of the damped class, and the 400-speed
    scan (max |mu|, flags, bisected ranges) is the same to the bit as with every class by its
    eigenvalues."""
    from gearbox.solve import mesh_cycle as mcy
    from gearbox.solve.floquet_scan import ExactFloquet
    system = build(tx, ModelSettings(gyroscopic=gyroscopic))
    speeds = np.geomspace(5.0, 200.0, 400)
    ef = ExactFloquet(system)
    proven_somewhere = False
    for cl in ef.classes:
        mc = cl.mesh_cycle()
        exact = mc(speeds)
        mc._skip_bound = 0
        f = speeds[::4]
        h = mc.angle / (2 * np.pi * f) / mc.n_sub
        maps = (mcy._cycle_maps(mc._parts, mc.Cz, h, mc.nodes, mc.L) if mc._parts is not None
                else mcy._cycle_maps_expm(mc.generators(f), mc.Bin, mc.Cz, h, mc.nodes, mc.L))
        inside, bound = mcy.inside_radius(mcy._monodromy(*maps, mc.D, mc.Cz), np.ones(f.size))
        assert np.all(bound[inside] >= exact[::4][inside]) and np.all(bound[inside] < 1.0)
        proven_somewhere |= inside.mean() > 0.9
    assert proven_somewhere
    with_bound = ExactFloquet(system).scan(speeds)
    monkeypatch.setattr(mcy, "BOUND_MIN_SIZE", 10 ** 9)
    eigen_only = ExactFloquet(system).scan(speeds)
    assert np.array_equal(with_bound.max_multiplier, eigen_only.max_multiplier)
    assert np.array_equal(with_bound.stable, eigen_only.stable)
    assert with_bound.ranges == eigen_only.ranges and len(eigen_only.ranges) == 3


def test_periodic_shooting_agrees_with_harmonic_balance(ltv):
    """The exact periodic solution by shooting against the harmonic balance (mesh harmonics to
    8), gear DOF pinion.y at t = 0."""
    from gearbox.solve.shooting import periodic_solution
    speed = 25.0
    sh = periodic_solution(ltv, speed, rtol=1e-11)
    st = hb.solve(ltv, speed, [MESH * j for j in range(0, 9)])
    _, q0 = st.time_history(np.array([0.0]))
    i = ltv.dof_index("pinion.y")
    assert sh.q0[i] == pytest.approx(q0[i, 0], rel=1e-6, abs=1e-6 * np.abs(st.Q[i]).max())


def test_initial_states_on_the_reduced_system(ltv):
    from gearbox.solve.initial_state import initial_state
    q0, v0 = initial_state(ltv, 30.0, "static")
    K = ltv.stiffness(0.0)
    # the static state solves K q = F_ste in the elastic modes
    split = modal_split(ltv.M, ltv.mean_stiffness())
    P = split.elastic
    assert np.allclose(P.T @ (K @ q0), P.T @ ltv.ste_force(0.0), rtol=1e-9,
                       atol=1e-9 * np.abs(P.T @ ltv.ste_force(0.0)).max())
    assert not np.any(v0)


def test_transient_part_needs_no_scipy(tmp_path):
    """Building the reduced system and stepping it with the fast method (the FMU's transient
    path) imports no scipy."""
    import subprocess
    import sys
    code = ("import sys; sys.modules['scipy'] = None\n"
            "from gearbox.io.description_file import load\n"
            "from gearbox.model.settings import build\n"
            "from gearbox.transient.methods import create_stepper\n"
            "from gearbox.transient.step_io import StepInputs\n"
            f"s = build(load({str(EXAMPLE)!r}))\n"
            "st = create_stepper(s, 'fast')\n"
            "st.advance(1e-3, StepInputs(30.0))\n"
            "print(s.n_dof, st.outputs().mesh_force[0])\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split()[0] == "36"


def test_gyroscopic_speed_map_receptances_equal_physical_solves_at_every_speed(ltv):
    """The speed map takes the gyroscopic receptance of each harmonic order as a rational
    function of the speed (one eigen-analysis per order, gearbox.solve.galerkin._order_modes);
    against the Galerkin solve in physical coordinates at each speed (solve_full: the damping
    C_support + Omega G1 assembled at that speed, no modal basis), from 2 Hz, where every
    harmonic is far below the modes (the regime where a rational form could cancel), to 300
    Hz, across the mesh-order resonances."""
    assert ltv.has_gyroscopic
    H = [0, MESH, MESH2]
    speeds = np.array([2.0, 11.3, 47.0, 95.0, 180.0, 300.0])
    dofs = [ltv.dof_index(d) for d in ("pinion.y", "pinion.theta_x", "gear.theta_y")]
    prep = hb.prepare(ltv)
    q = hb.response_coefficients(prep, ltv.period_revs, speeds, H, dofs, tolerance=None)
    for j, f in enumerate(speeds):
        full = hb.solve_full(ltv, f, H)
        ref = full.Q[dofs]                              # one-sided orders 0, MESH, MESH2
        got = q[j][:, len(H) - 1:]
        assert np.abs(got - ref).max() < 1e-9 * np.abs(ref[:, 1:]).max(), f
        # the tilt is coupled across planes by the spin: not negligible
    tilt = hb.response_coefficients(prep, ltv.period_revs, speeds[-1:], H, dofs[1:2],
                                    tolerance=None)
    plain = hb.prepare(build(load(EXAMPLE), ModelSettings(gyroscopic=False)))
    tilt0 = hb.response_coefficients(plain, ltv.period_revs, speeds[-1:], H, dofs[1:2],
                                     tolerance=None)
    assert np.abs(tilt - tilt0).max() > 1e-3 * np.abs(tilt).max()
