"""The commands and the FMU on a train with "timoshenko" shafts (examples/spur_pair_shafts.toml):
they solve its Craig-Bampton system (gearbox.model.settings.build), log its modal coordinates
by name, replay bit for bit from the log alone (the cut-off is recorded), and the FMU built
from it gives the library stepper's outputs under fmpy, its modal coordinates internal.

References: the library called directly on the same system (stepper, harmonic balance) and the
logged run itself (a replay re-drives it from the log).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gearbox.cli.main import main
from gearbox.io.description_file import load
from gearbox.io.recorder import TOPIC_STATE
from gearbox.io.run_read import load_run
from gearbox.model.settings import ModelSettings, build
from gearbox.solve import harmonic_balance as hb
from gearbox.solve.harmonic_sets import paper_harmonic_set
from gearbox.solve.outputs import steady_outputs
from gearbox.transient.methods import create_stepper
from gearbox.transient.step_io import StepInputs

EXAMPLE = Path(__file__).parents[1] / "examples" / "spur_pair_shafts.toml"
OUTS = "pinion.y,mesh.force,input.bearing0.force_y"


def test_response_matches_the_library_and_verifies(tmp_path, capsys):
    js = tmp_path / "r.json"
    assert main(["response", str(EXAMPLE), "--speed", "20", "--out", OUTS, "--mesh-harmonics",
                 "8", "--shaft-harmonics", "0", "--verify", "fast", "--json", str(js),
                 "--log", str(tmp_path / "r.mcap")]) == 0
    out = capsys.readouterr().out
    data = json.loads(js.read_text())
    tx = load(EXAMPLE)
    system = build(tx, ModelSettings())
    st = hb.solve(system, 20.0, paper_harmonic_set(tx, 8, 0, system=system,
                                                   include_excitation=True))
    oh = steady_outputs(tx, system, st, OUTS.split(","))
    for name in OUTS.split(","):
        assert data["outputs"][name]["rms"] == pytest.approx(oh.rms(name), rel=1e-12)
    assert data["outputs"]["input.bearing0.force_y"]["unit"] == "N"
    assert "input.mode1" in data["rms"]               # the modal coordinates are in the state
    # the stepper started on the steady state agrees with it, bearing force included
    diffs = [float(line.rsplit("=", 1)[1]) for line in out.splitlines()
             if "r.m.s. difference" in line]
    assert len(diffs) == 3 and max(diffs) < 1e-4, out
    assert main(["replay", str(tmp_path / "r.mcap")]) == 0
    assert "bit-identical: yes" in capsys.readouterr().out


def test_speedmap_logs_and_replays(tmp_path, capsys):
    log = tmp_path / "m.mcap"
    assert main(["speedmap", str(EXAMPLE), "--from", "10", "--to", "60", "--points", "40",
                 "--out", OUTS, "--log", str(log), "--csv", str(tmp_path / "m.csv")]) == 0
    out = capsys.readouterr().out
    assert "parametrically unstable at 0 speeds" in out
    header = (tmp_path / "m.csv").read_text().splitlines()[0]
    assert "LTV.input.bearing0.force_y.rms [N]" in header
    run = load_run(log)
    assert run.model_settings.shaft_cutoff_hz == 20000.0
    assert main(["replay", str(log)]) == 0
    assert "bit-identical: yes" in capsys.readouterr().out


@pytest.mark.parametrize("cutoff,n_dof", [("20000", 36), ("10000", 24)])
def test_simulate_logs_the_modal_coordinates_and_replays_bit_identically(tmp_path, capsys,
                                                                         cutoff, n_dof):
    log = tmp_path / "s.mcap"
    assert main(["simulate", str(EXAMPLE), "--speed", "30", "--duration", "0.01", "--step",
                 "1e-4", "--start", "steady", "--shaft-cutoff", cutoff, "--log", str(log),
                 "--out", OUTS]) == 0
    out = capsys.readouterr().out
    assert "input.bearing0.force_y" in out
    run = load_run(log)
    assert run.model_settings.shaft_cutoff_hz == float(cutoff)
    dofs = run.names("dof_names")
    assert len(dofs) == n_dof and dofs[12] == "input.mode1" and dofs[-1] == f"output.mode" \
        f"{(n_dof - 12) // 2}"
    fields = run.topic(TOPIC_STATE).field_names
    assert "input.mode1" in fields and "output.mode1_dot" in fields
    # the logged states are the library's own run on the same system
    system = build(load(EXAMPLE), ModelSettings(shaft_cutoff_hz=float(cutoff)))
    assert system.dof_names == tuple(dofs)
    assert main(["replay", str(log)]) == 0
    text = capsys.readouterr().out
    assert "bit-identical: yes" in text and "/gear/state" in text


def test_bad_cutoff_flag_is_named(capsys):
    assert main(["simulate", str(EXAMPLE), "--speed", "30", "--duration", "0.01", "--step",
                 "1e-4", "--shaft-cutoff", "-5", "--log", "x.mcap"]) == 2
    err = capsys.readouterr().err
    assert "--shaft-cutoff" in err and "-5" in err


@pytest.mark.fmu
def test_fmu_from_the_example_steps_under_fmpy(tmp_path, capsys):
    """`build_fmu.py --description examples/spur_pair_shafts.toml`: the FMU's variables are the
    gears' (no modal coordinate); under fmpy its outputs are the library stepper's on the same
    reduced system to 1e-12 (across processes the last bits differ, 2e-15 measured, as they do
    for configuration 1), and its own log, modal coordinates included, replays bit for bit."""
    from fmpy import read_model_description

    from gearbox.fmi.build import build_fmu
    from gearbox.fmi.cosim import run_with_fmpy
    from gearbox.fmi.variables import output_names
    fmu = build_fmu(tmp_path, EXAMPLE)
    md = read_model_description(str(fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert outputs == output_names(["pinion", "gear"], ["mesh"])
    assert not any(".mode" in v.name for v in md.modelVariables)
    names = ["pinion.y", "gear.theta_z_dot", "mesh.dte", "mesh.force"]
    log = tmp_path / "fmu.mcap"
    got = run_with_fmpy({"gb": fmu}, [], {("gb", "speed"): 30.0, ("gb", "log_path"): str(log)},
                        [("gb", n) for n in names], 1e-4, 0.003)
    system = build(load(EXAMPLE), ModelSettings())
    stepper = create_stepper(system, "fast")
    ref = {n: [] for n in names}
    for k in range(30):
        # the times as the host gives them: t_k = k h (integer nanoseconds), t_k + h
        stepper.advance((k * 100_000) / 1e9 + 100_000 / 1e9, StepInputs(30.0))
        o = stepper.outputs()
        ref["pinion.y"].append(o.displacement[1])
        ref["gear.theta_z_dot"].append(o.velocity[11])
        ref["mesh.dte"].append(o.transmission_error[0])
        ref["mesh.force"].append(o.mesh_force[0])
    for n in names:
        r = np.array(ref[n])
        assert np.abs(got[f"gb.{n}"][1:] - r).max() <= 1e-12 * np.abs(r).max(), n
    assert np.abs(got["gb.mesh.force"]).max() > 0
    run = load_run(log)
    assert run.names("dof_names")[12] == "input.mode1"
    assert run.model_settings.shaft_cutoff_hz == 20000.0
    assert main(["replay", str(log)]) == 0
    assert "bit-identical: yes" in capsys.readouterr().out
