"""The whole description is checked at load time, excitation tables included; tables resolve
against the description's folder on every path; one field reader for the whole description."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gearbox.core.errors import SpecError
from gearbox.core.fields import FieldReader, is_finite_number
from gearbox.excitation.types import MeshExcitation
from gearbox.io.description_file import embedded_text, load, parse_text
from gearbox.model.settings import ModelSettings, build

TEXT = embedded_text("config1")


def _cli(*args, cwd):
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    return subprocess.run([sys.executable, "-m", "gearbox.cli", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=300)


def test_check_reports_every_excitation_problem_at_load(tmp_path):
    text = TEXT + '\n[meshes.excitation]\nmodel = "geometrik"\n'
    with pytest.raises(SpecError) as err:
        parse_text(text)
    assert [(p.path, p.value) for p in err.value.problems] == [
        ("meshes[0].excitation.model", "geometrik")]
    text = TEXT + '\n[meshes.excitation]\nmodel = "geometric"\ntip_relief = -1e-6\n' \
        'max_mesh_order = 0\n'
    f = tmp_path / "bad.toml"
    f.write_text(text.replace("teeth = 27", "teeth = 3"))
    r = _cli("check", str(f), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    # one run reports the gear's problem and both excitation problems, with path, rule, value
    assert "gears[0].teeth: must be an integer >= 5, got 3" in r.stderr
    assert "meshes[0].excitation.tip_relief: must be >= 0 [m], got -1e-06" in r.stderr
    assert "meshes[0].excitation.max_mesh_order: must be an integer >= 1, got 0" in r.stderr


def test_mesh_holds_typed_excitation_and_build_reads_no_file(tmp_path):
    angle = np.arange(64) * (360.0 / 27) / 64
    ste = 1e-6 * np.cos(np.radians(angle) * 27)
    csv = tmp_path / "ste.csv"
    csv.write_text("angle [deg], ste [m]\n" + "\n".join(f"{a!r}, {e!r}" for a, e in zip(angle.tolist(), ste.tolist())))
    desc = tmp_path / "d.toml"
    desc.write_text(TEXT + '\n[meshes.excitation]\nmodel = "table"\nfile = "ste.csv"\n')
    tx = load(desc)
    assert isinstance(tx.meshes[0].excitation, MeshExcitation)
    assert tx.meshes[0].excitation.model == "table"
    csv.unlink()                              # build must not need it any more
    system = build(tx, ModelSettings())
    assert system.meshes[0].ste.coefficients.any()
    with pytest.raises(TypeError):
        from dataclasses import replace
        replace(tx.meshes[0], excitation={"model": "constant"})


def test_tables_resolve_against_the_description_folder_from_anywhere(tmp_path):
    folder = tmp_path / "project"
    folder.mkdir()
    angle = np.arange(64) * (360.0 / 27) / 64
    ste = 1e-6 * np.cos(np.radians(angle) * 27)
    (folder / "ste.csv").write_text("angle [deg], ste [m]\n" + "\n".join(
        f"{a!r}, {e!r}" for a, e in zip(angle.tolist(), ste.tolist())))
    (folder / "d.toml").write_text(TEXT + '\n[meshes.excitation]\nmodel = "table"\n'
                                   'file = "ste.csv"\n')
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    desc = str(folder / "d.toml")
    for args in (("check", desc), ("modes", desc),
                 ("response", desc, "--speed", "30", "--log", "r.mcap"),
                 ("speedmap", desc, "--from", "20", "--to", "40", "--points", "3",
                  "--no-stability", "--log", "s.mcap"),
                 ("simulate", desc, "--speed", "30", "--duration", "0.002", "--step", "1e-3",
                  "--log", "t.mcap")):
        r = _cli(*args, cwd=elsewhere)
        assert r.returncode == 0, (args, r.stderr)
    for log in ("r.mcap", "s.mcap", "t.mcap"):
        from gearbox.io.run_read import load_run
        run = load_run(elsewhere / log)
        assert "ste.csv" in run.attachments, log
    r = _cli("replay", "t.mcap", cwd=elsewhere)
    assert r.returncode == 0, r.stderr


def test_one_reader_one_finiteness_rule():
    for good in (0, 1, -2.5, np.float64(3.0), np.int64(7), 10 ** 300):
        assert is_finite_number(good)
    for bad in (True, float("nan"), float("inf"), -float("inf"), "1", None, [1], 10 ** 400):
        assert not is_finite_number(bad)
    r = FieldReader()
    d = {"a": float("nan"), "b": "x", "c": -1.0, "d": 2.0, "e": 1.5, "f": 10 ** 400}
    assert r.number(d, "a", "p") is None
    assert r.number(d, "b", "p") is None
    assert r.number(d, "c", "p", non_negative=True, unit="m") is None
    assert r.number(d, "d", "p", below=2.0) is None
    assert r.integer(d, "e", "p") is None
    assert r.number(d, "f", "p") is None
    assert r.number(d, "missing", "p") is None
    assert [str(p) for p in r.problems] == [
        "p.a: must be finite, got nan", "p.b: must be a number, got 'x'",
        "p.c: must be >= 0 [m], got -1.0", "p.d: must be < 2.0, got 2.0",
        "p.e: must be an integer, got 1.5", f"p.f: must be finite, got {10 ** 400!r}",
        "p.missing: is required, got None"]
    # the description and the excitation read with the same reader: same words for one rule
    bad = TEXT.replace("face_width = 0.01984", "face_width = nan", 1) + \
        '\n[meshes.excitation]\nmodel = "geometric"\nmesh_phase = nan\n'
    with pytest.raises(SpecError) as err:
        parse_text(bad)
    rules = {p.path: p.rule for p in err.value.problems}
    assert rules["meshes[0].excitation.mesh_phase"].startswith("must be finite")
    assert any(r.startswith("must be finite") for k, r in rules.items() if "face_width" in k)
