"""Run logs: every logged value reads back exactly, for every kind of run.

References are independent of the log: the values the test collects from the stepper (or
the solver) itself while the run is logged, the description text and its SHA-256 by
hashlib, and log times recomputed as integers from the point counter.
"""
import dataclasses
import hashlib
import json
import math
import time

import numpy as np
import pytest

from gearbox.core.errors import LogError, SolverError, SpecError
from gearbox.io.description_file import embedded_text, parse_text
from gearbox.io.recorder import (TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_SOLVER_STATS,
                                 TOPIC_SPEED_MAP_POINTS, TOPIC_STATE, TOPIC_STEADY_STATE_HARMONICS,
                                 Recorder)
from gearbox.io.run_read import load_run
from gearbox.io.runlog import STATE_ATTACHMENT, TransientLog, log_speed_map, log_steady_state
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.speed_map import speed_map_of_system
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

TEXT = embedded_text("config1")
SETTINGS = ModelSettings(case="I", damping=2e-5)
DT = 1e-4


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@pytest.fixture(scope="module")
def system():
    return build(parse_text(TEXT), SETTINGS)


def varied_inputs(k, n_gears, n_mesh):
    """Inputs that exercise every field: ramps, torques, STE, both STE modes."""
    ramp = k % 3 == 0
    return StepInputs(30.0 + 0.01 * k, np.array([0.1 * math.sin(k), -0.2]),
                      np.full(n_mesh, 1e-7 * math.cos(k)), "replace" if k % 5 == 0 else "add",
                      30.0 + 0.01 * (k + 1) if ramp else None)


def run_logged(path, system, method, n, dt=DT, step_times=None, **kw):
    """Log a run; return what the stepper reported at each point (the reference)."""
    stepper = create_stepper(system, method)
    initial = stepper.serialize()
    expected = {"inputs": [], "outputs": [stepper.outputs()],
                "stats": [(0, 0, 0)]}
    with TransientLog(path, stepper=stepper, description_text=TEXT, model_settings=SETTINGS,
                      communication_step_s=dt, description_label="embedded:config1",
                      **kw) as log:
        for k in range(1, n + 1):
            inputs = varied_inputs(k, stepper.n_gears, stepper.n_mesh)
            stepper.advance(k * dt if step_times is None else step_times[k], inputs)
            log.record(inputs, stepper)
            expected["inputs"].append(inputs)
            expected["outputs"].append(stepper.outputs())
            expected["stats"].append((stepper.steps, stepper.rhs_evaluations,
                                      stepper.rejected_steps))
    return stepper, initial, expected


def test_transient_round_trip_is_exact(tmp_path, system):
    path = tmp_path / "run.mcap"
    n = 40
    stepper, initial, expected = run_logged(path, system, "fast", n)
    run = load_run(path)
    assert run.kind == "transient" and run.status == "ok"
    assert run.description == TEXT
    assert run.description_sha256 == hashlib.sha256(TEXT.encode()).hexdigest()
    assert run.model_settings == SETTINGS
    assert run.solver["method"] == "fast" and run.solver["communication_step_s"] == DT
    assert run.solver["options"] == stepper.options
    assert run.attachments[STATE_ATTACHMENT][1] == initial
    assert run.names("dof_names") == list(system.dof_names)
    assert run.run_end["points"] == str(n + 1)
    times = np.arange(n + 1, dtype=np.int64) * 100_000        # k * dt_ns, integers
    for topic in (TOPIC_INPUTS, TOPIC_OUTPUTS, TOPIC_STATE, TOPIC_SOLVER_STATS):
        assert np.array_equal(run.topic(topic).times_ns, times), topic

    outs = expected["outputs"]
    cols = run.columns(TOPIC_OUTPUTS)
    assert np.array_equal(bits(cols["t"]), bits([o.t for o in outs]))
    assert np.array_equal(bits(cols["theta"]), bits([o.theta for o in outs]))
    assert np.array_equal(bits(cols["speed_hz"]), bits([o.speed_hz for o in outs]))
    for i, d in enumerate(system.dof_names):
        assert np.array_equal(bits(cols[d]), bits([o.displacement[i] for o in outs]))
    assert np.array_equal(bits(cols["mesh.dte"]), bits([o.transmission_error[0] for o in outs]))
    assert np.array_equal(bits(cols["mesh.force"]), bits([o.mesh_force[0] for o in outs]))
    state = run.columns(TOPIC_STATE)
    for i, d in enumerate(system.dof_names):
        assert np.array_equal(bits(state[d]), bits([o.displacement[i] for o in outs]))
        assert np.array_equal(bits(state[f"{d}_dot"]), bits([o.velocity[i] for o in outs]))

    inp = run.columns(TOPIC_INPUTS)
    ins = expected["inputs"]
    assert np.array_equal(bits(inp["t"][1:]), bits(np.arange(1, n + 1) * DT))
    assert np.array_equal(bits(inp["speed_hz"][1:]), bits([i.speed_hz for i in ins]))
    end = [np.nan if i.speed_hz_end is None else i.speed_hz_end for i in ins]
    assert np.array_equal(bits(inp["speed_hz_end"][1:]), bits(end))
    assert np.array_equal(bits(inp["pinion.torque"][1:]), bits([i.torque[0] for i in ins]))
    assert np.array_equal(bits(inp["gear.torque"][1:]), bits([i.torque[1] for i in ins]))
    assert np.array_equal(bits(inp["mesh.ste"][1:]), bits([i.ste[0] for i in ins]))
    assert np.array_equal(inp["ste_mode"][1:], [i.ste_mode == "replace" for i in ins])
    stats = run.columns(TOPIC_SOLVER_STATS)
    got = np.column_stack([stats["steps"], stats["rhs_evaluations"], stats["rejected_steps"]])
    assert np.array_equal(got, np.array(expected["stats"], dtype=float))
    assert np.all(np.diff(stats["wall_time_s"]) >= 0) and np.all(stats["interval_wall_time_s"] >= 0)
    assert [e.level for e in run.events] == ["info"]


def test_variable_steps_log_times_from_the_recorded_end_time(tmp_path, system):
    # FMU-style: host-chosen steps, log time round(t * 1e9) of the exact end time
    step_times = np.concatenate([[0.0], np.cumsum([1e-4, 2.5e-4, 0.7e-4, 1e-4, 3.3e-5])])
    path = tmp_path / "fmu.mcap"
    fmu_file = tmp_path / "model.fmu"
    fmu_file.write_bytes(b"not really an FMU, only hashed")
    run_logged(path, system, "fast", 5, dt=None, step_times=step_times, kind="fmu",
               metadata={"fmu.mode": "transient", "fmu.max_step": 1e-4}, fmu_path=fmu_file,
               solver_extra={"mode": "transient"})
    run = load_run(path)
    assert run.kind == "fmu" and run.solver["communication_step_s"] is None
    assert run.run_metadata["fmu_sha256"] == hashlib.sha256(fmu_file.read_bytes()).hexdigest()
    assert run.run_metadata["fmu.mode"] == "transient" and run.solver["mode"] == "transient"
    t = run.columns(TOPIC_INPUTS)["t"]
    assert np.array_equal(bits(t), bits(step_times))
    assert run.topic(TOPIC_OUTPUTS).times_ns.tolist() == [int(round(x * 1e9)) for x in step_times]


def test_fixed_step_log_refuses_points_off_the_grid(tmp_path, system):
    stepper = create_stepper(system, "fast")
    with pytest.raises(SpecError, match="communication_step_s"):
        TransientLog(tmp_path / "x.mcap", stepper=stepper, description_text=TEXT,
                     model_settings=SETTINGS, communication_step_s=1e-10 / 3)
    with TransientLog(tmp_path / "a.mcap", stepper=stepper, description_text=TEXT,
                      model_settings=SETTINGS, communication_step_s=DT) as log:
        stepper.advance(1.5 * DT, StepInputs(30.0))
        with pytest.raises(LogError, match="not t0 \\+ k dt"):
            log.record(None, stepper)


def test_solver_failure_is_the_run_end_status(tmp_path, system):
    stepper = create_stepper(system, "fast", max_mesh_deflection=1e-9)
    with pytest.raises(SolverError):
        with TransientLog(tmp_path / "d.mcap", stepper=stepper, description_text=TEXT,
                          model_settings=SETTINGS, communication_step_s=DT) as log:
            for k in range(1, 100):
                stepper.advance(k * DT, StepInputs(30.0))
                log.record(None, stepper)
    run = load_run(tmp_path / "d.mcap")
    assert run.status == "solver_error" and "diverged" in run.run_end["error"]
    assert run.events[-1].level == "error"
    assert len(run.topic(TOPIC_OUTPUTS)) == log.points >= 1


def test_steady_state_round_trip_is_exact(tmp_path, system):
    H = hb.HarmonicSet.paper(3, 2, 27 * 34, [34, 27])
    st = hb.solve(system, 31.0, H)
    assert st.rms("pinion.y") > 0 and st.residual_norm < 0.1  # a response, not zeros
    path = tmp_path / "ss.mcap"
    before = time.time_ns()
    log_steady_state(path, st, description_text=TEXT, model_settings=SETTINGS,
                     description_label="embedded:config1")
    after = time.time_ns()
    run = load_run(path)
    assert run.kind == "steady_state" and run.solver["harmonics"] == st.harmonics.tolist()
    assert run.solver["speed_hz"] == 31.0
    data = run.topic(TOPIC_STEADY_STATE_HARMONICS)
    # not a time series: log time = the run's wall clock + k ns (Foxglove's timeline), the
    # order is a field
    t0 = int(data.times_ns[0])
    assert before <= t0 <= after
    assert np.array_equal(data.times_ns, t0 + np.arange(len(st.harmonics)))
    assert np.array_equal(data.column("order"), st.harmonics)
    assert run.run_end["points"] == str(len(st.harmonics))
    back = run.steady_state()
    assert np.array_equal(back.harmonics, st.harmonics)
    assert np.array_equal(bits(back.Q.real), bits(st.Q.real))
    assert np.array_equal(bits(back.Q.imag), bits(st.Q.imag))
    assert (back.residual_norm, back.error_estimate, back.period_revs, back.dof_names) == \
        (st.residual_norm, st.error_estimate, st.period_revs, st.dof_names)
    assert np.array_equal(bits(data.column("frequency_hz")), bits(st.frequencies_hz))


def test_speed_map_round_trip_is_exact(tmp_path, system):
    speeds = np.array([25.0, 40.0, 55.0])
    H = hb.HarmonicSet.paper(2, 1, 27 * 34, [34, 27])
    H2 = hb.HarmonicSet.paper(3, 1, 27 * 34, [34, 27])
    res = speed_map_of_system(system, speeds, lambda s: H if s < 50 else H2,
                            ["pinion.theta_z", "pinion.y"])
    assert res.harmonic_sets == (tuple(H.orders), tuple(H2.orders))
    direct = hb.response_rms(system, speeds[:2], H, "pinion.y")
    assert np.array_equal(res.rms[:2, 1], direct) and np.all(res.rms > 0)
    res = dataclasses.replace(res, stable=np.array([1.0, 0.0, np.nan]),
                              max_multiplier=np.array([0.99, 1.2, np.nan]))
    path = tmp_path / "map.mcap"
    before = time.time_ns()
    log_speed_map(path, res, description_text=TEXT, model_settings=SETTINGS)
    after = time.time_ns()
    run = load_run(path)
    cols = run.columns(TOPIC_SPEED_MAP_POINTS)
    times = run.topic(TOPIC_SPEED_MAP_POINTS).times_ns
    assert before <= times[0] <= after and np.array_equal(times, times[0] + np.arange(3))
    assert np.array_equal(cols["point"], [0, 1, 2])
    assert np.array_equal(bits(cols["speed_hz"]), bits(speeds))
    assert np.array_equal(bits(cols["pinion.theta_z.rms"]), bits(res.rms[:, 0]))
    assert np.array_equal(bits(cols["pinion.y.rms"]), bits(res.rms[:, 1]))
    assert np.array_equal(bits(cols["stable"]), bits(res.stable))
    assert np.array_equal(bits(cols["max_multiplier"]), bits(res.max_multiplier))
    assert np.array_equal(cols["harmonic_set"], [0, 0, 1])
    assert run.solver["harmonic_sets"] == [H.orders.tolist(), H2.orders.tolist()]
    assert run.solver["dofs"] == ["pinion.theta_z", "pinion.y"]
    with pytest.raises(SpecError, match="result.rms"):
        log_speed_map(tmp_path / "bad.mcap", dataclasses.replace(res, rms=res.rms[:2]),
                      description_text=TEXT, model_settings=SETTINGS)


def test_excitation_tables_travel_with_the_log(tmp_path):
    angle = np.arange(65) * (360.0 / 27) / 64
    ste = 1e-6 * np.cos(np.radians(angle) * 27 + 0.3)
    (tmp_path / "ste.csv").write_text("angle [deg], ste [m]\n" + "\n".join(
        f"{a!r}, {e!r}" for a, e in zip(angle.tolist(), ste.tolist())) + "\n")
    text = TEXT + '\n[meshes.excitation]\nmodel = "table"\nfile = "ste.csv"\n' \
                  'max_mesh_order = 3\n'
    system = build(parse_text(text, base_dir=str(tmp_path)), ModelSettings())
    st = hb.solve(system, 30.0, hb.HarmonicSet.paper(3, 0, 27 * 34, [34, 27]))
    assert st.rms("pinion.y") > 0
    log_steady_state(tmp_path / "t.mcap", st, description_text=text,
                     model_settings=ModelSettings(), base_dir=str(tmp_path))
    run = load_run(tmp_path / "t.mcap")
    assert run.attachments["ste.csv"][1] == (tmp_path / "ste.csv").read_bytes()


def test_logs_that_cannot_be_interpreted_raise_log_errors(tmp_path):
    settings = {"model_settings": json.dumps(ModelSettings().as_dict()),
                "solver_settings": "{}"}
    with Recorder(tmp_path / "k.mcap", kind="banana", metadata=settings,
                  description_toml=TEXT):
        pass
    with pytest.raises(LogError, match="kind 'banana'"):
        load_run(tmp_path / "k.mcap")
    with Recorder(tmp_path / "m.mcap", kind="transient", description_toml=TEXT):
        pass
    with pytest.raises(LogError, match="no 'model_settings'"):
        load_run(tmp_path / "m.mcap")
    with Recorder(tmp_path / "d.mcap", kind="transient", metadata=settings):
        pass
    with pytest.raises(LogError, match="no attached description"):
        load_run(tmp_path / "d.mcap")
    bad = {**settings, "model_settings": json.dumps({"model": "XYZ"})}
    with Recorder(tmp_path / "s.mcap", kind="transient", metadata=bad, description_toml=TEXT):
        pass
    with pytest.raises(LogError, match="invalid model_settings"):
        load_run(tmp_path / "s.mcap")


def restore_run(path, system, n, restore_at=None, tamper=None, tamper_step=1):
    """A fast run of n varied steps logged with the default recorder; at step ``restore_at``
    the state of step restore_at // 2 is restored (time goes back) and the run continues.
    ``tamper(log)`` is called before point ``tamper_step`` is recorded. Returns (log,
    expected outputs per point)."""
    stepper = create_stepper(system, "fast")
    expected = [stepper.outputs()]
    saved = {}
    with TransientLog(path, stepper=stepper, description_text=TEXT, model_settings=SETTINGS,
                      flush_interval_s=0.05) as log:
        t, k = 0.0, 0
        for step in range(1, n + 1):
            if step == restore_at:
                stepper.set_state(saved[restore_at // 2])
                t, k = stepper.t, restore_at // 2
            k += 1
            inputs = varied_inputs(k, stepper.n_gears, stepper.n_mesh)
            t = k * DT
            stepper.advance(t, inputs)
            if step == tamper_step and tamper is not None:
                tamper(log)
            log.record(inputs, stepper)
            expected.append(stepper.outputs())
            saved[k] = stepper.get_state()
    return log, expected


def logged_mesh_columns(path, system):
    n = system.n_dof
    values = load_run(path).topic(TOPIC_OUTPUTS).values
    return values[:, 3:3 + n], values[:, 3 + n::2], values[:, 4 + n::2]


def test_outputs_derived_per_block_are_the_steppers_bit_for_bit(tmp_path, system):
    # 700 points: several blocks (each checked at its end), inputs and STE modes that change
    # inside a block, a restored state (time goes back) and flushes by wall time
    path = tmp_path / "derived.mcap"
    log, expected = restore_run(path, system, 700, restore_at=420)
    assert log.derived_points >= 690          # the derivation really ran (all but point 0
    q, dte, force = logged_mesh_columns(path, system)   # and points after a restore)
    assert len(dte) == 701
    assert np.array_equal(bits(q), bits([o.displacement for o in expected]))
    assert np.array_equal(bits(dte), bits([o.transmission_error for o in expected]))
    assert np.array_equal(bits(force), bits([o.mesh_force for o in expected]))
    assert np.abs(dte).max() > 1e-7
    messages = [e.message for e in load_run(path).events]
    assert any("time went back" in m for m in messages)
    assert not any("differ from Stepper.outputs" in m for m in messages)


def off_in_last_bits(points):
    """Make a deriver's mesh force differ from the stepper's in the last bits."""
    exact = points.mesh_outputs

    def tampered(x, values, held):
        dte, force = exact(x, values, held)
        return dte, force * (1 + 2.0 ** -40)
    points.mesh_outputs = tampered


def test_a_derivation_that_differs_from_the_stepper_is_not_used(tmp_path, system):
    # a deriver whose damping row is off in the last bit: the check on the first derived
    # point finds it, and every point is logged from Stepper.outputs()
    def tamper_first(log):
        off_in_last_bits(log._points)
    path = tmp_path / "first.mcap"
    log, expected = restore_run(path, system, 300, tamper=tamper_first)
    assert log.derived_points == 0
    q, dte, force = logged_mesh_columns(path, system)
    assert np.array_equal(bits(force), bits([o.mesh_force for o in expected]))

    # found only at the end of a block (after a successful first check): a warning in the
    # log, and every point after that block is exact again
    def tamper_later(log):
        off_in_last_bits(log._points)
    path = tmp_path / "later.mcap"
    log, expected = restore_run(path, system, 600, tamper=tamper_later, tamper_step=2)
    run = load_run(path)
    assert any("differ from Stepper.outputs" in e.message and e.level == "warning"
               for e in run.events)
    q, dte, force = logged_mesh_columns(path, system)
    reference = np.array([o.mesh_force for o in expected])
    assert not np.array_equal(bits(force), bits(reference))   # the tampered block
    assert 0 < log.derived_points < 600
    first_exact = log.derived_points + 1
    assert np.array_equal(bits(force[first_exact:]), bits(reference[first_exact:]))


def test_outputs_passed_by_the_caller_are_logged_as_given(tmp_path, system):
    stepper = create_stepper(system, "fast")
    given = []
    with TransientLog(tmp_path / "given.mcap", stepper=stepper, description_text=TEXT,
                      model_settings=SETTINGS, communication_step_s=DT) as log:
        for k in range(1, 30):
            inputs = varied_inputs(k, stepper.n_gears, stepper.n_mesh)
            stepper.advance(k * DT, inputs)
            out = stepper.outputs()
            # writable arrays of the caller's own, changed after the call: copied at record
            out = dataclasses.replace(out, mesh_force=np.array(out.mesh_force) * 2.0)
            log.record(inputs, stepper, outputs=out)
            given.append(np.array(out.mesh_force))
            out.mesh_force[:] = -1.0
    assert log.derived_points == 0
    force = load_run(tmp_path / "given.mcap").topic(TOPIC_OUTPUTS).values[1:, 4 + system.n_dof::2]
    assert np.array_equal(bits(force), bits(given))


def test_derived_outputs_of_a_two_mesh_train_are_the_steppers_bit_for_bit(tmp_path):
    text = embedded_text("config3")
    system = build(parse_text(text), ModelSettings())
    stepper = create_stepper(system, "fast")
    ng, nm = stepper.n_gears, stepper.n_mesh
    assert nm == 2
    expected = [stepper.outputs()]
    path = tmp_path / "two.mcap"
    with TransientLog(path, stepper=stepper, description_text=text,
                      model_settings=ModelSettings(), communication_step_s=DT) as log:
        for k in range(1, 301):
            inputs = StepInputs(40.0 + 0.02 * k, np.linspace(-1.0, 1.0, ng) * math.sin(k),
                                np.array([1e-7 * math.cos(k), -2e-7 * math.sin(3 * k)]),
                                "replace" if k % 7 == 0 else "add")
            stepper.advance(k * DT, inputs)
            log.record(inputs, stepper)
            expected.append(stepper.outputs())
    assert log.derived_points == 300
    n = system.n_dof
    values = load_run(path).topic(TOPIC_OUTPUTS).values
    assert np.array_equal(bits(values[:, 3 + n::2]),
                          bits([o.transmission_error for o in expected]))
    assert np.array_equal(bits(values[:, 4 + n::2]), bits([o.mesh_force for o in expected]))
    assert np.abs(values[:, 4 + n::2]).max(axis=0).min() > 1.0    # both meshes carry force
