"""The compiled kernel of the stepper method "fast" (gearbox/transient/ckernel.py).

Independent checks: the numpy path is the reference (the same collocation equations, built
from the matrices with numpy's own kernels), so the two must agree to rounding over long runs on
systems of every kind of excitation; the grid path must give the states of one advance per
point bit for bit; a log written with the kernel replays bit for bit and names it; without a
compiler the stepper falls back to numpy with a notice (auto) or a named error (c).
"""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gearbox.core.errors import SolverError, SpecError
from gearbox.io.description_file import embedded_text, load, parse_text
from gearbox.io.replay import replay
from gearbox.io.run_read import load_run
from gearbox.io.runlog import simulate
from gearbox.model import settings as gm
from gearbox.model.modal import modal_split
from gearbox.transient import ckernel
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from stepper_cases import gear_pair  # noqa: E402

pytestmark = pytest.mark.skipif(ckernel.load() is None,
                                reason=f"no compiled kernel: {ckernel.failure()}")


def config1(case):
    return gm.build(load(ROOT / "examples" / "config1.toml"), gm.ModelSettings(case=case))


def helical(max_mesh_order=None):
    text = (ROOT / "examples" / "helical_pair.toml").read_text()
    if max_mesh_order is not None:
        text = text.replace("max_mesh_order = 8", f"max_mesh_order = {max_mesh_order}")
        assert f"max_mesh_order = {max_mesh_order}" in text
    return gm.build(parse_text(text, "helical", str(ROOT / "examples")), gm.ModelSettings())


def trajectory(system, kernel, times, inputs):
    st = create_stepper(system, "fast", kernel=kernel)
    assert st.options["kernel"] == kernel
    xs = []
    for t, inp in zip(times, inputs):
        st.advance(t, inp)
        xs.append(st.point.x)
    return np.array(xs), st


CASES = {
    "config1-I": lambda: config1("I"),
    "config1-IV": lambda: config1("IV"),
    "helical": helical,
    "geometric-10": lambda: helical(10),
    "hand-built pair": gear_pair,
}


def group_error(system, x, ref) -> float:
    """Largest difference over a run, relative to the largest value of its group: translations
    and rotations, displacements and velocities apart (units and sizes differ by orders), of
    the deformation: the free rotation taken out as in test_stepper.elastic (its angle sums
    the rounding of every step, for any two roundings)."""
    split = modal_split(system.M, system.mean_stiffness())
    rigid = split.shapes[:, split.omega2 == 0]
    n = system.n_dof

    def parts(y):
        q, v = y[:, :n], y[:, n:]
        return [q - (q @ system.M @ rigid) @ rigid.T, v - (v @ system.M @ rigid) @ rigid.T]

    rot = np.array([name.split(".")[-1].startswith("theta") for name in system.dof_names])
    worst = 0.0
    for i, (d, r) in enumerate(zip(parts(x), parts(ref))):
        # a group a million times below the largest value of its half (a spur pair's tilts,
        # a free rotation the STE does not drive: zero up to rounding) is measured against that
        floor = 1e-6 * np.abs(ref[:, :n] if i == 0 else ref[:, n:]).max()
        for mask in (rot, ~rot):
            a, b = d[:, mask], r[:, mask]
            if b.size and floor > 0:
                worst = max(worst, float(np.abs(a - b).max() / max(np.abs(b).max(), floor)))
    return worst


@pytest.mark.parametrize("name", sorted(CASES))
def test_kernel_agrees_with_numpy_over_one_second(name):
    """1 s at a 1e-4 s step from rest with an STE input: the deformation within 5e-12 of numpy's
    (group_error; measured 8e-14 .. 7e-13). A held torque with a non-zero mean is left out:
    the free rotation it accelerates (100 rad after 1 s) makes the elastic coordinates
    differences of large numbers, for any two roundings."""
    system = CASES[name]()
    times = np.arange(1, 10001) * 1e-4
    inp = StepInputs(30.0, ste=np.full(len(system.meshes), 2e-7))
    ref, st_np = trajectory(system, "numpy", times, [inp] * times.size)
    st = create_stepper(system, "fast", kernel="c")
    grid = st.advance_grid(times, inp)
    assert group_error(system, grid.x, ref) <= 5e-12
    assert st.steps == st_np.steps and st.rhs_evaluations == st_np.rhs_evaluations
    # the mesh functions the outputs use and the outputs: the same to rounding
    assert np.allclose(st.point.mesh_values, st_np.point.mesh_values, rtol=1e-12, atol=0)
    o, o_np = st.outputs(), st_np.outputs()
    assert np.allclose(o.mesh_force, o_np.mesh_force, rtol=1e-10, atol=0)


def test_case_IV_evaluates_the_contact_functions_pointwise():
    """Case IV: a2 has ~2300 orders as a series, Gamma, h and e about 60: the kernel forms a0, a1,
    a2 at the node (kind 1) and its values equal the dense table's to rounding."""
    system = config1("IV")
    st = create_stepper(system, "fast", kernel="c")
    st.advance(1e-4, StepInputs(30.0))
    km = st._last_maps[2].kernel
    assert km.struct.kind == 1 and km.struct.n_ord < 100 < st.table.nu.size
    theta = np.linspace(0.0, st.table.period_rad, 997)
    ref = st.table.values(theta)
    got = km.values(theta)
    assert np.all(np.abs(got - ref) <= 1e-11 * np.abs(ref).max(axis=0)), \
        (np.abs(got - ref) / np.abs(ref).max(axis=0)).max()


def test_replaced_coefficients_are_not_taken_from_stale_sources():
    """A mesh whose a0..a2 were replaced after assembly (dataclasses.replace keeps the sources)
    is evaluated from its table: the kernel then still agrees with numpy."""
    from dataclasses import replace

    from gearbox.core.fourier import FourierSeries
    system = config1("I")
    m = system.meshes[0]
    meshes = (replace(m, a2=m.a2 + FourierSeries.from_cosines([(2, 0.1 * m.a2.mean, 0.0)],
                                                              m.a2.period_revs)),)
    changed = replace(system, meshes=meshes)
    st = create_stepper(changed, "fast", kernel="c")
    assert ckernel.harmonic_source(st.table, changed.meshes)["kind"] == 0
    times = np.arange(1, 501) * 1e-4
    ref, _ = trajectory(changed, "numpy", times, [StepInputs(30.0)] * times.size)
    x = st.advance_grid(times, StepInputs(30.0)).x
    assert group_error(changed, x, ref) <= 1e-12


def test_speed_ramp_agrees_with_numpy():
    """Run-up 10 -> 60 Hz over 0.5 s, each 1e-4 s step a linear ramp (one to three sub-steps):
    the kernel forms each node's angle of the ramp as the numpy path does."""
    system = helical(10)
    times = np.arange(1, 5001) * 1e-4
    speed = lambda t: 10.0 + 100.0 * t                                      # noqa: E731
    inputs = [StepInputs(speed(t - 1e-4), speed_hz_end=speed(t)) for t in times]
    ref, st_np = trajectory(system, "numpy", times, inputs)
    got, st = trajectory(system, "c", times, inputs)
    assert st.steps == st_np.steps > times.size
    assert group_error(system, got, ref) <= 1e-12


@pytest.mark.parametrize("mode", ["add", "replace"])
def test_grid_equals_one_advance_per_point_bit_for_bit(mode):
    """advance_grid over 0.3 s = the same stepper advanced point by point, to the bit, also
    across a grid cut in two and at two sub-steps per interval (case IV)."""
    for system in (config1("I"), config1("IV")):
        inp = StepInputs(30.0, torque=np.array([0.1, -0.05]), ste=np.array([1e-7]),
                         ste_mode=mode)
        times = np.arange(1, 3001) * 1e-4
        one = create_stepper(system, "fast", kernel="c")
        for t in times:
            one.advance(t, inp)
        grid = create_stepper(system, "fast", kernel="c")
        g1 = grid.advance_grid(times[:1234], inp)
        g2 = grid.advance_grid(times[1234:], inp)
        assert grid.point.x.tobytes() == one.point.x.tobytes()
        assert grid.point.theta == one.point.theta
        assert grid.point.mesh_values == one.point.mesh_values
        assert (grid.steps, grid.rhs_evaluations, grid.last_step) == \
            (one.steps, one.rhs_evaluations, one.last_step)
        assert grid.outputs().mesh_force.tobytes() == one.outputs().mesh_force.tobytes()
        assert g1.x.shape == (1234, 2 * system.n_dof) and g2.t[-1] == times[-1]
        assert g2.steps[-1] == one.steps


def test_grid_failure_keeps_the_points_before_it():
    """A divergence inside a grid: the same SolverError as point by point, the stepper at the
    last good point, the points before it in err.grid."""
    system = config1("I")
    inp = StepInputs(30.0, torque=np.array([0.01, 0.0]))
    times = np.arange(1, 2001) * 1e-4
    # the guard set under the first swing of the mesh deflection (step 13)
    one = create_stepper(system, "fast", kernel="c", max_mesh_deflection=1.5e-6)
    with pytest.raises(SolverError) as ref:
        for t in times:
            one.advance(t, inp)
    one.reset()
    st = create_stepper(system, "fast", kernel="c", max_mesh_deflection=1.5e-6)
    with pytest.raises(SolverError) as err:
        st.advance_grid(times, inp)
    assert str(err.value) == str(ref.value)
    k = len(err.value.grid.t)
    assert k == 12 and st.t == times[k - 1] and st.status == "failed"
    assert st.point.x.tobytes() == err.value.grid.x[-1].tobytes()


def test_log_written_with_the_kernel_names_it_and_replays_bit_for_bit(tmp_path):
    text = embedded_text("config1")
    for kernel in ("c", "numpy"):
        path = tmp_path / f"{kernel}.mcap"
        simulate(path, text, speed_hz=30.0, duration_s=0.2, step_s=1e-4,
                 options={"kernel": kernel})
        assert load_run(path).solver["options"]["kernel"] == kernel
        report = replay(path)
        assert report.bit_identical and report.points == 2001, report


def test_simulate_logs_the_grid_as_point_by_point_records(tmp_path):
    """gearbox simulate with the kernel logs blocks of advance_grid points: every message of
    /gear/inputs, /gear/outputs, /gear/state and the counters of /solver/stats equal, time and
    value, those of advance() + record() per point (the wall times differ)."""
    from gearbox.io.recorder import TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_SOLVER_STATS, TOPIC_STATE
    from gearbox.io.runlog import TransientLog
    text = embedded_text("config1")
    simulate(tmp_path / "grid.mcap", text, speed_hz=30.0, duration_s=0.06, step_s=1e-4,
             options={"kernel": "c"}, model_settings=gm.ModelSettings(case="IV"))
    settings = gm.ModelSettings(case="IV")
    st = create_stepper(gm.build(parse_text(text), settings), "fast", kernel="c")
    inputs = StepInputs(30.0)
    with TransientLog(tmp_path / "points.mcap", stepper=st, description_text=text,
                      model_settings=settings, communication_step_s=1e-4) as log:
        for k in range(1, 601):
            st.advance(k * 1e-4, inputs)
            log.record(inputs, st)
    grid, points = load_run(tmp_path / "grid.mcap"), load_run(tmp_path / "points.mcap")
    for topic in (TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_STATE, TOPIC_SOLVER_STATS):
        a, b = grid.topic(topic), points.topic(topic)
        assert a.field_names == b.field_names and a.times_ns.tobytes() == b.times_ns.tobytes()
        cols = slice(0, 4) if topic == TOPIC_SOLVER_STATS else slice(None)
        assert a.values[:, cols].tobytes() == b.values[:, cols].tobytes(), topic
    assert len(grid.topic(TOPIC_STATE).values) == 601


def test_auto_resolves_to_the_kernel_it_uses():
    system = gear_pair()
    assert create_stepper(system, "fast").options["kernel"] == "c"
    assert create_stepper(system, "fast", kernel="numpy").options["kernel"] == "numpy"
    with pytest.raises(SpecError) as err:
        create_stepper(system, "fast", kernel="fortran")
    assert "options.kernel" in str(err.value) and "fortran" in str(err.value)


FALLBACK = """
import sys
sys.path.insert(0, {tests!r})
from stepper_cases import gear_pair
from gearbox.core.errors import SpecError
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs
st = create_stepper(gear_pair(), "fast")
st.advance(1e-4, StepInputs(30.0))
create_stepper(gear_pair(), "fast")          # the notice once per process
print("kernel", st.options["kernel"])
try:
    create_stepper(gear_pair(), "fast", kernel="c")
except SpecError as err:
    print("error", err)
"""


@pytest.mark.parametrize("compiler", ["no-such-cc", "false"])
def test_missing_compiler_falls_back_to_numpy_with_one_notice(tmp_path, compiler):
    """CC names no program, or one that fails (``false``): numpy, one line on stderr naming
    the compiler; kernel = "c" is a SpecError naming the option and the compiler."""
    cc = str(tmp_path / compiler) if compiler == "no-such-cc" else compiler
    env = dict(os.environ, CC=cc, GEARBOX_KERNEL_CACHE=str(tmp_path / "cache"))
    env.pop("GEARBOX_KERNEL", None)
    r = subprocess.run([sys.executable, "-c", FALLBACK.format(tests=str(ROOT / "tests"))],
                       env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    notice = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(notice) == 1 and compiler in notice[0] and "numpy" in notice[0], r.stderr
    out = r.stdout.splitlines()
    assert out[0] == "kernel numpy"
    error = " ".join(out[1:])
    assert error.startswith("error") and "options.kernel" in error and compiler in error
    assert not list((tmp_path / "cache").glob("*.so"))


def test_cache_is_keyed_and_filled_atomically_by_concurrent_builds(tmp_path):
    """Two processes building into an empty cache at once: both load a whole library, one file
    is left (named by the source hash), no temporary file."""
    code = ("from gearbox.transient import ckernel; lib = ckernel.load(); "
            "print(lib is not None, ckernel.failure())")
    env = dict(os.environ, GEARBOX_KERNEL_CACHE=str(tmp_path / "cache"))
    procs = [subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(o[0].split()[0] == "True" for o in outs), outs
    files = sorted(p.name for p in (tmp_path / "cache").iterdir())
    name = ckernel.library_name(ckernel.SOURCE.read_bytes(), os.environ.get("CC") or "cc")
    assert files == [name], files
    # a second start loads the cached library: no new build
    before = (tmp_path / "cache" / name).stat().st_mtime_ns
    subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True,
                   timeout=120)
    assert (tmp_path / "cache" / name).stat().st_mtime_ns == before


def test_unwritable_cache_falls_back_to_the_temporary_folder(tmp_path, monkeypatch):
    """$XDG_CACHE_HOME not writable (a file in its place): the library goes to the temporary
    folder's gearbox-<uid>."""
    blocker = tmp_path / "xdg"
    blocker.write_text("not a folder")
    monkeypatch.delenv(ckernel.ENV_CACHE, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)
    lib = ckernel.load()
    assert lib is not None, ckernel.failure()
    assert list((tmp_path / "tmp").glob("gearbox-*/stepper_kernel-*.so"))


@pytest.mark.parametrize("mode", ["add", "replace"])
def test_one_mesh_outputs_equal_the_array_formula_bit_for_bit(mode):
    """outputs() of a one-mesh system takes mesh_outputs' formula on Python floats: the same
    bits as the array formula (outputs_of, what the logs derive), point after point."""
    system = config1("I")
    rng = np.random.default_rng(3)
    for kernel in ("numpy", "c"):
        st = create_stepper(system, "fast", kernel=kernel)
        for k in range(1, 301):
            inp = StepInputs(30.0, torque=rng.normal(0, 0.01, 2), ste=rng.normal(0, 1e-7, 1),
                             ste_mode=mode)
            st.advance(k * 1e-4, inp)
            o = st.outputs()
            p = st.point
            dte, force = st.outputs_of(np.array(p.x)[None, :], [p.mesh_values], [p.inputs])
            assert o.transmission_error.tobytes() == dte[0].tobytes()
            assert o.mesh_force.tobytes() == force[0].tobytes()
