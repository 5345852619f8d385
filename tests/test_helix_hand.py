"""The helix hand from first principles (docs/description.md, "Hand, flank and thrust").

- A right-hand involute helicoid built numerically (transverse involute of the base circle,
  rotated with the axial position by the lead of a right-hand helix): the contact line
  u(s) = r e + s q lies on it and its surface normal is the model's contact normal p, on both
  flanks.
- The axial thrust of a right-hand driving pinion follows the textbook hand rule (curl the right
  hand's fingers with the driver's rotation: the thumb points along the driver's thrust).
- Mirroring the train along the shaft axis and swapping hands leaves the frequencies unchanged;
  swapping hands alone does not (the pinion of examples/helical_pair.toml is off-centre).
"""
import copy
import math
from pathlib import Path

import numpy as np
import pytest

from gearbox.io.description_file import load
from gearbox.model.assembly import assemble_mesh, assemble_stiffness, dof_names
from gearbox.model.kinematics import mesh_geometry
from gearbox.model.validation import transmission_from_dict
from gearbox.solve.modes import modal_analysis
from tests.conftest import pair_dict

EXAMPLE = Path(__file__).parents[1] / "examples" / "helical_pair.toml"


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def helicoid(r, r_b, beta, pitch_point, normal):
    """S(gamma, z) of the flank through ``pitch_point`` whose transverse normal there is
    ``normal`` (unit, in the x-y plane), for a helix angle beta at pitch radius r (beta > 0:
    right hand, the profile turns counterclockwise about +z as z grows).

    The transverse involute: a point whose normal is tangent to the base circle at angle gamma
    is X(gamma) = r_b c(gamma) + lam(gamma) w(gamma), w = z x c, with lam' = -r_b (the defining
    property of an involute: X' is perpendicular to its normal w)."""
    T = pitch_point - np.dot(pitch_point, normal) * normal      # base-circle tangency
    gamma0, lam0 = math.atan2(T[1], T[0]), float(np.dot(pitch_point, normal))
    assert abs(np.linalg.norm(T) - r_b) < 1e-12

    def S(gamma, z):
        c = np.array([math.cos(gamma), math.sin(gamma), 0.0])
        w = np.array([-math.sin(gamma), math.cos(gamma), 0.0])
        X = r_b * c + (lam0 - r_b * (gamma - gamma0)) * w
        return _rot_z(z * math.tan(beta) / r) @ X + np.array([0.0, 0.0, z])

    return S, gamma0


def surface_normal(S, gamma, z, h=1e-6):
    dg = (S(gamma + h, z) - S(gamma - h, z)) / (2 * h)
    dz = (S(gamma, z + h) - S(gamma, z - h)) / (2 * h)
    n = np.cross(dg, dz)
    return n / np.linalg.norm(n)


def on_surface(S, gamma0, X):
    """(gamma, z) with S(gamma, z) = X by Newton steps from (gamma0, X_z), and the residual."""
    g, z = gamma0, X[2]
    for _ in range(30):
        F = S(g, z) - X
        h = 1e-7
        J = np.column_stack([(S(g + h, z) - S(g - h, z)) / (2 * h),
                             (S(g, z + h) - S(g, z - h)) / (2 * h)])
        step = np.linalg.lstsq(J, -F, rcond=None)[0]
        g, z = g + step[0], z + step[1]
    return g, z, float(np.linalg.norm(S(g, z) - X))


@pytest.mark.parametrize("flank", [1, -1])
@pytest.mark.parametrize("helix, pressure", [(18.0, 20.0), (30.0, 14.5), (-18.0, 20.0)])
def test_contact_normal_is_the_helicoid_normal(helix, pressure, flank):
    d = pair_dict(helix=helix, pressure=pressure)
    d["meshes"][0]["flank"] = flank
    tx = transmission_from_dict(d)
    g = mesh_geometry(tx, tx.meshes[0])
    pinion = tx.gear("pinion")
    r, r_b, beta = pinion.pitch_radius, pinion.base_radius, pinion.helix_angle
    P = r * g.e
    # the tooth flank through the pitch point: its transverse normal is the line of action l
    lt = g.l / np.linalg.norm(g.l)
    S, gamma0 = helicoid(r, r_b, beta, P, lt)
    assert np.allclose(S(gamma0, 0.0), P, atol=1e-15)
    # the trace at the pitch point is sin(beta) t + cos(beta) z for a right-hand gear (beta > 0)
    trace = S(gamma0, 1e-6) - S(gamma0, -1e-6)
    trace_dir = trace / np.linalg.norm(trace)
    lead_dir = np.cross([0, 0, 1.0], P / r)
    assert trace_dir[2] > 0 and math.copysign(1, np.dot(trace_dir, lead_dir)) == math.copysign(1, beta)
    for s in (-0.008, -0.003, 0.0, 0.004, 0.009):
        X = P + s * g.q                          # the model's contact line ...
        gam, z, miss = on_surface(S, gamma0, X)
        assert miss < 1e-12                      # ... lies on the helicoid
        n = surface_normal(S, gam, z)            # and the helicoid's normal there is p
        assert abs(abs(np.dot(n, g.p)) - 1.0) < 1e-9, (s, n, g.p)
    # the reversed (left-hand) normal of the earlier code is not normal to this surface
    wrong = math.cos(g.base_helix_angle) * g.l + math.sin(g.base_helix_angle) * np.array([0, 0, 1.0])
    assert abs(abs(np.dot(surface_normal(S, gamma0, 0.0), wrong)) - 1.0) > 1e-3


def _static_torque_response(tx, torque):
    """Static displacement under a driving torque on the pinion about +z and the balancing
    load torque on the wheel (orthogonal to the rigid rotation)."""
    names = dof_names(tx)
    K = assemble_stiffness(tx)
    Q = np.zeros(len(names))
    zp, zw = tx.gear("pinion").teeth, tx.gear("wheel").teeth
    Q[names.index("pinion.theta_z")] = torque
    Q[names.index("wheel.theta_z")] = torque * zw / zp
    q = np.linalg.lstsq(K, Q, rcond=None)[0]
    return names, q


@pytest.mark.parametrize("helix", [20.0, -20.0])
@pytest.mark.parametrize("torque", [100.0, -100.0])
def test_axial_thrust_follows_the_hand_rule(helix, torque):
    """Driver of hand H turning with the fingers of hand H: thrust along the thumb.

    A right-hand pinion driving counterclockwise about +z (torque +z) is pushed towards +z; a
    left-hand one towards -z; reversing the torque reverses the thrust; the driven wheel gets
    the opposite thrust. The flank is the loaded one (docs/description.md): +1 when the driving
    gear's torque is counterclockwise."""
    d = pair_dict(helix=helix, pressure=20.0)
    d["meshes"][0]["flank"] = 1 if torque > 0 else -1
    tx = transmission_from_dict(d)
    names, q = _static_torque_response(tx, torque)
    # the mesh force on the pinion, -(K_m q): its z component is the thrust
    F = -(assemble_mesh(tx) @ q)
    thrust = F[names.index("pinion.z")]
    hand_rule = math.copysign(1.0, helix) * math.copysign(1.0, torque)
    assert math.copysign(1.0, thrust) == hand_rule
    assert math.copysign(1.0, F[names.index("wheel.z")]) == -hand_rule
    # the pinion is loaded, not pulled: the mesh torque on it opposes the drive
    assert F[names.index("pinion.theta_z")] * torque < 0
    # magnitude: F_a = F_t tan(beta) with F_t = T / r (pitch radius, transverse)
    pinion = tx.gear("pinion")
    assert abs(abs(thrust) - abs(torque) / pinion.pitch_radius * abs(math.tan(pinion.helix_angle))) \
        < 1e-6 * abs(thrust)
    # and the pinion moves along its thrust (its axial support is a spring)
    assert math.copysign(1.0, q[names.index("pinion.z")]) == hand_rule


def _mirrored(d):
    d = copy.deepcopy(d)
    for s in d["shafts"]:
        for seat in s["gears"]:
            seat["position"] = s["length"] - seat["position"]
        for b in s["bearings"]:
            b["position"] = s["length"] - b["position"]
    return d


def _hands_swapped(d):
    d = copy.deepcopy(d)
    for g in d["gears"]:
        g["helix_angle_deg"] = -g.get("helix_angle_deg", 0.0)
    return d


def test_mirror_and_swap_hands_leaves_frequencies_unchanged():
    import tomllib
    d = tomllib.loads(EXAMPLE.read_text())
    d["meshes"][0].pop("excitation", None)
    f0 = modal_analysis(transmission_from_dict(d)).frequencies_hz
    f_both = modal_analysis(transmission_from_dict(_hands_swapped(_mirrored(d)))).frequencies_hz
    f_hand = modal_analysis(transmission_from_dict(_hands_swapped(d))).frequencies_hz
    f_mirror = modal_analysis(transmission_from_dict(_mirrored(d))).frequencies_hz
    assert np.allclose(f_both, f0, rtol=1e-10, atol=1e-9)
    # the pinion sits off-centre: hand alone, or mirror alone, moves modes by more than 0.5 %
    assert np.max(np.abs(f_hand[1:] / f0[1:] - 1)) > 5e-3
    assert np.allclose(f_hand, f_mirror, rtol=1e-10, atol=1e-9)


def test_helical_example_is_the_right_hand_pinion():
    """The example loads with the corrected hand: its first elastic mode is 1029.28 Hz (1040.0 Hz
    with the reversed hand; 1030.46 Hz when modes used the description's contact_length 0.05 m
    instead of the geometric model's mean, 0.04846 m, that every command now uses)."""
    f = modal_analysis(load(EXAMPLE)).frequencies_hz
    assert f[1] == pytest.approx(1029.28, abs=0.01)


@pytest.mark.parametrize("flank, leading", [(1, True), (-1, False)])
def test_flank_plus_one_is_the_leading_face_of_a_counterclockwise_driver(flank, leading):
    """The involute through the pitch point with normal l(flank): for flank +1 its polar angle
    decreases as the radius grows (the face of a tooth whose body lies clockwise of the pitch
    point, i.e. the face leading in a counterclockwise rotation, the one a counterclockwise
    driver pushes with); for flank -1 it is the trailing face."""
    d = pair_dict(helix=0.0, pressure=20.0)
    d["meshes"][0]["flank"] = flank
    tx = transmission_from_dict(d)
    g = mesh_geometry(tx, tx.meshes[0])
    pinion = tx.gear("pinion")
    P = pinion.pitch_radius * g.e
    S, gamma0 = helicoid(pinion.pitch_radius, pinion.base_radius, 0.0, P, g.l)
    # the point of the involute 1 % further out
    outward = [S(gamma0 + s * 1e-3, 0.0) for s in (-1, 1)]
    X = max(outward, key=lambda x: np.linalg.norm(x))
    turn = math.atan2(np.cross(P, X)[2], np.dot(P, X))
    assert (turn < 0) == leading


def test_loaded_flanks_alternate_through_an_idler_and_flipping_one_moves_modes():
    import tomllib

    from gearbox.model.kinematics import loaded_flanks
    path = Path(__file__).parents[1] / "examples" / "idler_train.toml"
    tx = load(path)
    assert loaded_flanks(tx, 50.0) == {"input-idler": 1, "idler-output": -1}
    assert loaded_flanks(tx, -50.0) == {"input-idler": -1, "idler-output": 1}
    assert all(m.flank == loaded_flanks(tx, 1.0)[m.name] for m in tx.meshes)
    d = tomllib.loads(path.read_text())
    d["meshes"][1]["flank"] = 1
    f0 = modal_analysis(tx).frequencies_hz
    f1 = modal_analysis(transmission_from_dict(d)).frequencies_hz
    assert np.max(np.abs(f1[1:] / f0[1:] - 1)) > 1e-3
    # gears on one shaft pass the sense on: configuration 3's countershaft
    tx3 = load("config3")
    flanks = loaded_flanks(tx3, 1.0)
    first, second = (flanks[m.name] for m in tx3.meshes)
    assert first == 1 and second == -1


def test_profile_shifted_pair_at_a_non_standard_centre_distance():
    """A centre distance 2 % above standard: the line of action stays tangent to both base
    circles, the operating pitch radii add up to the centre distance and the layout uses it;
    within 1e-6 relative it is the standard centre distance; below the base circles' sum it is
    an error."""
    from gearbox.core.errors import SpecError
    from gearbox.model.kinematics import layout
    d = pair_dict(pressure=20.0)
    tx0 = transmission_from_dict(d)
    gi, gj = tx0.gear("pinion"), tx0.gear("wheel")
    standard = gi.pitch_radius + gj.pitch_radius
    d["meshes"][0]["centre_distance"] = 1.02 * standard
    tx = transmission_from_dict(d)
    g = mesh_geometry(tx, tx.meshes[0])
    assert g.r_i + g.r_j == pytest.approx(1.02 * standard, rel=1e-12)
    # distance of each centre from the line of action through the pitch point = its base radius
    P = g.r_i * g.e
    centre_j = (g.r_i + g.r_j) * g.e
    for c, rb in ((np.zeros(3), gi.base_radius), (centre_j, gj.base_radius)):
        arm = np.linalg.norm(np.cross(c - P, g.l / np.linalg.norm(g.l)))
        assert arm == pytest.approx(rb, rel=1e-12)
    assert math.cos(g.pressure_angle) == pytest.approx(
        (gi.base_radius + gj.base_radius) / (1.02 * standard), rel=1e-12)
    pos = layout(tx)
    assert np.linalg.norm(pos["wheel"] - pos["pinion"]) == pytest.approx(1.02 * standard)
    d["meshes"][0]["centre_distance"] = standard * (1 + 5e-7)      # within the tolerance
    near = transmission_from_dict(d)
    assert mesh_geometry(near, near.meshes[0]).r_i == gi.pitch_radius
    d["meshes"][0]["centre_distance"] = 0.99 * (gi.base_radius + gj.base_radius)
    with pytest.raises(SpecError, match="must exceed the sum of the base radii"):
        transmission_from_dict(d)


def test_check_states_the_loaded_flanks(capsys):
    from gearbox.cli.main import main
    path = Path(__file__).parents[1] / "examples" / "idler_train.toml"
    assert main(["check", str(path), "--torque", "50"]) == 0
    out = capsys.readouterr().out
    assert "input-idler: flank +1\n" in out and "idler-output: flank -1\n" in out
    assert main(["check", str(path), "--torque", "-50"]) == 0
    out = capsys.readouterr().out
    assert "input-idler: flank -1  <- the description has flank = +1" in out
