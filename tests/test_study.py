"""Parameter studies (gearbox.study): validation, a real Dask LocalCluster against a serial
loop bit for bit, resume after SIGKILL of the client, failures recorded, results and logs."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from gearbox.cli.main import main  # noqa: E402
from gearbox.core.errors import SpecError  # noqa: E402
from gearbox.io.log_reader import read_log  # noqa: E402
from gearbox.study import api, store  # noqa: E402
from gearbox.study.runner import TOPIC_BATCHES  # noqa: E402
from gearbox.study.spec import parse_study  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BASE = ROOT / "examples" / "studies" / "config1_ste.toml"

# LHS over the STE amplitude (normal: some draws are negative, an invalid description) and the
# contact-length variation (large values are parametrically unstable at 49.9 Hz, Table 5-like)
SMALL = f"""
name = "small"
description = "{BASE}"
[sampling]
method = "lhs"
samples = 12
seed = 7
[[parameters]]
path = "meshes.mesh.excitation.ste.terms[0].amplitude"
distribution = "normal"
mean = 0.5e-6
std = 0.6e-6
[[parameters]]
path = "meshes.mesh.excitation.contact_length.terms[0].amplitude"
distribution = "uniform"
low = 0.0
high = 0.009
[compute]
mesh_harmonics = 2
shaft_harmonics = 1
[compute.speed_map]
from = 30.0
to = 900.0
points = 12
dofs = ["pinion.y", "gear.y"]
[compute.steady_states]
speeds = [49.9, 300.0]
dofs = ["pinion.y"]
[keep]
frequencies = 3
"""

COMPARED_OUT = ("compute_s", "cpu_s", "batch")


@pytest.fixture(scope="module")
def client():
    """One real LocalCluster for the module: two single-threaded worker processes, loopback."""
    from dask.distributed import Client

    from gearbox.study.runner import local_cluster
    cluster = local_cluster(2)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def small_study(tmp_path, text=SMALL):
    f = tmp_path / "study.toml"
    f.write_text(text)
    return api.read(f)


def assert_same(a, b):
    assert list(a.columns) == list(b.columns)
    for col in a.columns:
        if col in COMPARED_OUT:
            continue
        x, y = a[col].to_numpy(), b[col].to_numpy()
        if x.dtype.kind == "f":
            # bit for bit: equal bytes, NaN in the same places
            assert x.tobytes() == y.tobytes(), col
        else:
            assert list(x) == list(y), col


def test_cluster_is_local_processes_on_loopback(client):
    info = client.scheduler_info()
    assert info["address"].startswith("tcp://127.0.0.1:")
    workers = info["workers"]
    assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
    pids = client.run(os.getpid)
    assert len(set(pids.values())) == 2 and os.getpid() not in pids.values()
    env = client.run(lambda: os.environ.get("OPENBLAS_NUM_THREADS"))
    assert set(env.values()) == {"1"}
    import dask
    prof = client.run(lambda: dask.config.get("distributed.worker.profile.enabled"))
    assert set(prof.values()) == {False}


def test_cluster_equals_serial_bit_for_bit_and_failures_are_recorded(client, tmp_path):
    study = small_study(tmp_path)
    dask_df = api.run(study, tmp_path / "dask", client=client, batch_size=3)
    serial_df = api.run(study, tmp_path / "serial", serial=True, batch_size=5)
    assert len(dask_df) == 12 and list(dask_df["sample"]) == list(range(12))
    assert set(dask_df["batch"]) == {0, 1, 2, 3}
    assert_same(dask_df, serial_df)
    status = dict(zip(dask_df["sample"], dask_df["status"]))
    amp = dask_df["meshes.mesh.excitation.ste.terms[0].amplitude"].to_numpy()
    invalid = dask_df[dask_df["status"] == "invalid"]
    # exactly the negative draws are invalid, with the loader's path and rule
    assert set(invalid["sample"]) == set(np.flatnonzero(amp < 0)) and len(invalid) > 0
    assert all("ste.terms[0].amplitude" in r for r in invalid["reason"])
    assert invalid["peak_rms:pinion.y"].isna().all()
    unstable = dask_df[dask_df["status"] == "unstable"]
    assert len(unstable) > 0 and all("49.9 Hz" in r for r in unstable["reason"])
    assert unstable["rms@49.9Hz:pinion.y"].isna().all()
    assert unstable["rms@300Hz:pinion.y"].notna().all()
    ok = dask_df[dask_df["status"] == "ok"]
    assert len(ok) > 0 and (ok["peak_rms:pinion.y"] > 0).all()
    # large contact-length variation: unstable; none: stable everywhere
    cl = dask_df["meshes.mesh.excitation.contact_length.terms[0].amplitude"]
    valid = dask_df["status"] != "invalid"
    assert (dask_df.loc[valid & (cl < 0.002), "unstable_points"] == 0).all()
    assert set(status.values()) <= {"ok", "invalid", "unstable"}
    # a sample row is the serial computation of the same description, independent of the study
    from gearbox.model.settings import ModelSettings
    from gearbox.model.validation import transmission_from_dict
    from gearbox.solve.speed_map import speed_map
    from gearbox.study import paths
    row = ok.iloc[0]
    data = paths.with_values(study.base, {tuple(paths.parse(p)): row[p]
                                          for p in study.input_columns})
    r = speed_map(transmission_from_dict(data), ModelSettings(), np.linspace(30.0, 900.0, 12),
                  ["pinion.y"], mesh_harmonics=2, shaft_harmonics=1)
    peak = np.nanmax(np.where(r.stable != 0.0, r.rms[:, 0], np.nan))
    assert peak == row["peak_rms:pinion.y"]


def test_results_file_metadata_and_log(client, tmp_path, monkeypatch):
    study = small_study(tmp_path)
    out = tmp_path / "run"
    # an existing cluster named by the environment variable (as --scheduler would)
    monkeypatch.setenv("GEARBOX_DASK_SCHEDULER", client.scheduler.address)
    df = api.run(study, out, batch_size=4)
    assert client.scheduler.address.startswith("tcp://127.0.0.1:")
    assert len(client.nthreads()) == 2           # the cluster outlived the study's client
    import pyarrow.parquet as pq
    meta = pq.read_schema(out / "results.parquet").metadata
    assert meta[b"gearbox.study"].decode() == SMALL
    assert meta[b"gearbox.description"].decode() == BASE.read_text()
    versions = json.loads(meta[b"gearbox.versions"])
    assert {"gearbox", "numpy", "scipy", "dask", "distributed", "pyarrow"} <= set(versions)
    assert df.attrs["study"] == SMALL and df.attrs["inputs"] == list(study.input_columns)
    again = api.results(out)
    assert_same(df, again)
    log = read_log(out / "logs" / "run-001.mcap")
    assert log.status == "ok" and log.run["kind"] == "study" and log.run["workers"] == "2"
    assert log.description == BASE.read_text()
    assert log.attachments["study.toml"][1].decode() == SMALL
    batches = log.topics[TOPIC_BATCHES]
    assert len(batches) == 3
    assert sorted(batches.column("batch")) == [0, 1, 2]
    assert batches.column("done")[-1] == 12
    end = log.metadata["run_end"]
    assert int(end["samples_computed"]) == 12
    assert int(end["ok"]) + int(end["failed"]) == 12
    # a second run into the same folder without --resume is a user error
    with pytest.raises(SpecError, match="--resume"):
        api.run(study, out, client=client)
    # --resume of a complete study computes nothing
    api.run(study, out, resume=True, serial=True)
    log2 = read_log(out / "logs" / "run-002.mcap")
    assert log2.run["to_compute"] == "0"


RESUMED = SMALL.replace("samples = 12", "samples = 16").replace('name = "small"',
                                                                 'name = "resumed"')


@pytest.mark.slow
def test_resume_after_sigkill_computes_only_missing_samples(client, tmp_path):
    f = tmp_path / "study.toml"
    f.write_text(RESUMED)
    out = tmp_path / "out"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "gearbox.cli", "study", str(f), "--out",
                             str(out), "--workers", "2", "--batch-size", "1"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    parts = out / "parts"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if parts.is_dir() and len(list(parts.glob("*.parquet"))) >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        os.kill(proc.pid, signal.SIGKILL)            # the client (and its scheduler) dies
        proc.wait(timeout=30)
    finally:
        # its worker processes are in the session we started; end them by that group id
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.stdout.close()
        proc.stderr.close()
    done = store.done_samples(out)
    assert 3 <= len(done) < 16
    assert not (out / "results.parquet").exists()
    df = api.run(api.read(f), out, client=client, resume=True, batch_size=4)
    assert list(df["sample"]) == list(range(16))
    import pyarrow.parquet as pq
    second = set()
    for p in parts.glob("part-r002-*.parquet"):
        second.update(pq.read_table(p, columns=["sample"]).column(0).to_pylist())
    assert second == set(range(16)) - done          # only what was missing
    log = read_log(out / "logs" / "run-002.mcap")
    assert int(log.run["already_done"]) == len(done)
    # the resumed study equals the whole study computed serially
    serial = api.run(api.read(f), tmp_path / "serial", serial=True)
    assert_same(df, serial)


BAD = f"""
description = "{ROOT / 'examples' / 'helical_pair.toml'}"
colour = "red"
[sampling]
method = "lhs"
seed = -1
[[parameters]]
path = "gears.pinion.helix_angel_deg"
distribution = "uniform"
low = 0.0
[[parameters]]
path = "gears.wheel.face_width"
distribution = "normal"
mean = 0.03
std = -1
[[parameters]]
path = "meshes.mesh.stiffness_per_length"
distribution = "uniform"
low = -1e9
high = 2e10
[compute.speed_map]
from = 100
to = 50
dofs = ["pinion.q"]
[keep]
frequencies = "six"
"""


def test_bad_study_file_gives_every_problem_and_exit_2(tmp_path, capsys):
    f = tmp_path / "bad.toml"
    f.write_text(BAD)
    assert main(["study", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    expected = ["colour: unknown key", "sampling.samples: is required",
                "sampling.seed: must be an integer >= 0, got -1",
                "parameters[0].path: does not resolve: gears.pinion.helix_angel_deg",
                "parameters[0].high: is required by distribution 'uniform'",
                "parameters[1].std: must be a finite number > 0, got -1",
                "parameters[2] = -1e+09: meshes[0].stiffness_per_length: must lie in [0.001, 1e+20]",
                "compute.speed_map.to: must be greater than from",
                "compute.speed_map.dofs: unknown DOF", "keep.frequencies"]
    for e in expected:
        assert e in err, e
    assert "10 problem(s)" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("text, fragment", [
    ("[sampling]\nmethod = 'grid'\n[[parameters]]\npath = 'gears.pinion.teeth'\n"
     "values = [27, 0]\n[keep]\nfrequencies = 2\n",
     "parameters[0] = 0: gears[0].teeth"),
    ("[[parameters]]\npath = 'gears[5].teeth'\nvalues = [1]\n[keep]\nfrequencies = 2\n",
     "gears[5] is out of range"),
    ("[[parameters]]\npath = 'gears.pinion.name'\nvalues = [1]\n[keep]\nfrequencies = 2\n",
     "must name a number"),
    ("[[parameters]]\npath = 'gears.pinion.teeth'\nvalues = [27]\n", "nothing to compute"),
])
def test_study_rules(text, fragment):
    with pytest.raises(SpecError) as err:
        parse_study('description = "config1"\n' + text)
    assert fragment in str(err.value)


def test_grid_with_linked_path_and_cli_plot(tmp_path, capsys):
    text = ('description = "config1"\nname = "grid"\n[[parameters]]\n'
            'path = "gears.pinion.face_width"\nrange = { from = 0.015, to = 0.025, points = 3 }\n'
            'linked = [{ path = "gears.gear.face_width", factor = 1.0 }]\n'
            '[[parameters]]\npath = "meshes.mesh.damping"\nvalues = [1e-5, 2e-5]\n'
            '[keep]\nfrequencies = 2\n')
    f = tmp_path / "grid.toml"
    f.write_text(text)
    assert main(["study", str(f), "--out", str(tmp_path / "g"), "--serial"]) == 0
    df = api.results(tmp_path / "g")
    assert len(df) == 6 and (df["status"] == "ok").all()
    np.testing.assert_array_equal(df["gears.pinion.face_width"], np.repeat([0.015, 0.02, 0.025], 2))
    # a wider gear is stiffer in bending: the first frequency rises with face width
    f1 = df.groupby("gears.pinion.face_width")["f1_hz"].mean().to_numpy()
    assert np.all(np.diff(f1) != 0)
    assert main(["study", "plot", str(tmp_path / "g")]) == 0
    out = capsys.readouterr().out
    pngs = sorted((tmp_path / "g" / "plots").glob("*.png"))
    assert [p.name for p in pngs] == ["f1_hz.png", "f2_hz.png"] and "written" in out
    assert all(p.stat().st_size > 10_000 for p in pngs)


CAMPBELL = f"""
description = "{ROOT / 'examples' / 'config1.toml'}"
[[parameters]]
path = "meshes.mesh.stiffness_per_length"
values = [2.0e7, 3.0e7]
[compute.campbell]
from = 0
to = 6000
points = 40
modes = 4
"""


def test_campbell_diagram_as_a_study_computation(tmp_path):
    # each sample's kept Campbell results equal a direct call on the varied description
    from gearbox.io.description_file import parse_text
    from gearbox.solve.campbell import campbell
    f = tmp_path / "campbell.toml"
    f.write_text(CAMPBELL)
    df = api.run(api.read(f), tmp_path / "out", serial=True)
    assert list(df["status"]) == ["ok", "ok"]
    text = (ROOT / "examples" / "config1.toml").read_text()
    for i, k in enumerate((2.0e7, 3.0e7)):
        tx = parse_text(text.replace("stiffness_per_length = 2.56e7",
                                     f"stiffness_per_length = {k!r}"), "varied")
        r = campbell(tx, 0.0, 6000.0, 40, n_modes=4)
        got = df.iloc[i]
        assert got["crossings"] == len(r.crossings) > 0
        assert got["first_crossing_rpm"] == pytest.approx(r.crossings[0]["speed_rpm"], rel=1e-12)
        assert got["f1_hz@6000rpm"] == pytest.approx(r.frequencies_hz[-1, 0], rel=1e-12)
    # a stiffer mesh raises the mesh-dominated frequency (mode 1, 72 % mesh strain energy) and
    # leaves the pure shaft mode (mode 4, bending normal to the line of action) where it is
    assert df["f1_hz@6000rpm"].iloc[1] > 1.05 * df["f1_hz@6000rpm"].iloc[0]
    assert df["f4_hz@6000rpm"].iloc[1] == pytest.approx(df["f4_hz@6000rpm"].iloc[0], rel=1e-12)
