"""Order tracks in speed-map logs: written, read, reported, drawn and replayed.

The references are independent of the logging path: the in-memory map the log was written
from (bit for bit), and for the values themselves a harmonic-balance steady state solved at
each speed by the full solver (not the map's reduced one), its outputs formed in the time
domain from the mesh functions (not by the map's convolution of spectra) and Fourier
transformed over the exact common period.
"""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import gearbox as gb
from gearbox.io.description_file import embedded_text
from gearbox.io.log_salvage import format_info, log_info
from gearbox.io.recorder import TOPIC_SPEED_MAP_ORDER_TRACKS
from gearbox.io.replay import replay
from gearbox.io.run_read import load_run
from gearbox.plot.logs import plot_run
from gearbox.plot.results import plot_order_tracks

CLI = [sys.executable, "-m", "gearbox.cli"]
DATA = os.path.join(os.path.dirname(__file__), "data")
TEXT = embedded_text("config1")
# case IV: shaft-order stiffness and STE, so every named order has a response, and the
# Floquet scan finds the speeds near 24.4 Hz parametrically unstable
SETTINGS = gb.ModelSettings(case="IV")
OUTPUTS = ["pinion.y", "mesh.dte", "mesh.force"]
SPEEDS = [12.0, 24.42, 60.0]


def bits(a):
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def gearbox(*args):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    tx = gb.parse_description(TEXT)
    result = gb.speed_map(tx, SETTINGS, SPEEDS, OUTPUTS, mesh_harmonics=2, shaft_harmonics=2)
    path = tmp_path_factory.mktemp("map") / "map.mcap"
    gb.log_speed_map(path, result, description_text=TEXT, model_settings=SETTINGS,
                     description_label="embedded:config1")
    return tx, result, path


def test_logged_tracks_are_the_maps_bit_for_bit(logged):
    _, result, path = logged
    assert result.stable.tolist() == [1.0, 0.0, 1.0]        # one unstable speed in the map
    run = load_run(path)
    data = run.topic(TOPIC_SPEED_MAP_ORDER_TRACKS)
    assert len(data) == len(SPEEDS)
    assert np.array_equal(data.times_ns, run.topic("/speed_map/points").times_ns)
    assert list(data.field_names[:4]) == ["point", "speed_hz", "pinion.y.1x_mesh",
                                          "pinion.y.2x_mesh"]
    for i, out in enumerate(OUTPUTS):
        for k, lab in enumerate(result.order_labels):
            col = run.columns(TOPIC_SPEED_MAP_ORDER_TRACKS)[f"{out}.{lab.replace(' ', '_')}"]
            assert np.array_equal(bits(col), bits(result.order_rms[:, i, k]))
    back = run.speed_map()
    assert back.order_labels == result.order_labels and back.order_base == result.order_base
    assert back.period_revs == result.period_revs == 34 and back.units == ("m", "m", "N")
    assert np.array_equal(bits(back.order_rms), bits(result.order_rms))
    assert np.array_equal(bits(back.rms), bits(result.rms))
    assert np.array_equal(bits(back.order_track("mesh.force", "1x mesh")),
                          bits(result.order_track("mesh.force", "1x mesh")))
    assert run.solver["tracked_orders"] == [[lab, k] for lab, k in
                                            zip(result.order_labels, result.order_base)]


def test_a_logged_track_is_the_harmonic_of_an_independent_steady_state(logged):
    tx, result, path = logged
    back = load_run(path).speed_map()
    system = gb.build_system(tx, SETTINGS)
    mesh = system.meshes[0]
    N = system.period_revs
    M = 1 << 15                    # samples over the common period: above twice every order
    for j, f in enumerate(SPEEDS):
        H = gb.HarmonicSet.from_orders(list(back.harmonic_sets[int(back.set_index[j])]))
        st = gb.steady_state(tx, SETTINGS, f, harmonics=H, system=system)
        assert 4 * st.harmonics.max() < M
        # q(t) and q'(t) over one common period from the coefficients, by an inverse FFT
        w0 = 2 * np.pi * f / N
        X = np.zeros((system.n_dof, M // 2 + 1), dtype=complex)
        X[:, st.harmonics] = st.Q * M
        q = np.fft.irfft(X, n=M, axis=1)
        X[:, st.harmonics] = st.Q * (1j * st.harmonics * w0) * M
        v = np.fft.irfft(X, n=M, axis=1)
        th = 2 * np.pi * N * np.arange(M) / M          # reference angle [rad]
        dte = mesh.W[0] @ q - mesh.ste(th)
        force = (mesh.a0(th) * dte + mesh.a1(th) * (mesh.W[1] @ q)
                 + mesh.damping * (mesh.a0(th) * (mesh.W[0] @ v) + mesh.a1(th) * (mesh.W[1] @ v)))
        signals = {"pinion.y": q[system.dof_names.index("pinion.y")], "mesh.dte": dte,
                   "mesh.force": force}
        for i, out in enumerate(OUTPUTS):
            Y = np.fft.rfft(signals[out]) / M
            total = np.sqrt(2 * np.sum(np.abs(Y[1:]) ** 2))
            assert back.rms[j, i] == pytest.approx(total, rel=1e-8)
            for k, (lab, order) in enumerate(zip(back.order_labels, back.order_base)):
                want = np.sqrt(2) * abs(Y[order])
                assert back.order_rms[j, i, k] == pytest.approx(want, rel=1e-7,
                                                                abs=1e-9 * total), (f, out, lab)
    # the named orders hold most of the mesh force here (the rest: sidebands)
    assert np.all(np.sum(back.order_rms[:, 2] ** 2, axis=1) > 0.5 * back.rms[:, 2] ** 2)


def test_replay_recomputes_the_tracks_bit_for_bit(logged):
    _, _, path = logged
    report = replay(path)
    topics = {c.topic: c for c in report.topics}
    assert topics[TOPIC_SPEED_MAP_ORDER_TRACKS].messages == len(SPEEDS)
    assert topics[TOPIC_SPEED_MAP_ORDER_TRACKS].bit_identical and report.bit_identical


def test_log_info_reports_the_tracks(logged):
    _, result, path = logged
    info = log_info(path)
    t = info["order_tracks"]
    assert t["outputs"] == OUTPUTS and t["period_revs"] == 34 and t["messages"] == 3
    assert [o["label"] for o in t["orders"]] == list(result.order_labels)
    assert t["orders"][0]["per_reference_rev"] == 27.0            # 1x mesh: 27 teeth
    # the largest track of each output over the stable speeds (12 and 60 Hz)
    ok = result.stable != 0
    for i, out in enumerate(OUTPUTS):
        cube = result.order_rms[ok, i]
        j, k = np.unravel_index(np.argmax(cube), cube.shape)
        assert t["largest"][out] == {"order": result.order_labels[k], "rms": cube[j, k],
                                     "speed_hz": result.speeds_hz[ok][j]}
    text = format_info(info)
    assert "order tracks (/speed_map/order_tracks, 3 speeds): 3 output(s) x 8 orders" in text
    assert "1x mesh 27, 2x mesh 54" in text and "1x pinion 1, " in text
    # at 12 Hz the second mesh harmonic (648 Hz) excites the 655 Hz torsion mode
    assert t["largest"]["mesh.force"]["order"] == "2x mesh"
    r = gearbox("log", "info", path)
    assert r.returncode == 0 and "mesh.force: largest 2x mesh" in r.stdout, r.stderr
    assert "N at 12 Hz (720 rpm)" in r.stdout
    r = gearbox("log", "info", path, "--json")
    assert json.loads(r.stdout)["order_tracks"]["largest"]["mesh.force"]["order"] == "2x mesh"


def test_log_plot_draws_a_track_plot_per_output_with_unstable_speeds_apart(logged, tmp_path):
    _, result, path = logged
    r = gearbox("log", "plot", path, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    names = [os.path.basename(p) for p in r.stdout.split()]
    assert names == ["speed_map.png"] + [f"order_tracks_{o}.png" for o in OUTPUTS]
    for n in names:
        assert (tmp_path / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (tmp_path / n).stat().st_size > 20_000
    fig = plot_order_tracks(load_run(path).speed_map(), outputs=["mesh.force"])
    ax = fig.axes[0]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    # every curve breaks at the unstable speed; the crosses sit there alone
    for label, ln in lines.items():
        y = np.asarray(ln.get_ydata(), dtype=float)
        if label.startswith(("total", "1x mesh")):
            assert np.isnan(y[1]) and np.isfinite(y[[0, 2]]).all()
    cross = lines["parametrically unstable (no steady state)"]
    assert list(cross.get_xdata()) == [24.42]
    # rpm on top and the mesh frequency above it
    labels = [a.get_xlabel() for a in ax.child_axes]
    assert "reference-gear speed [rpm]" in labels and "mesh frequency [Hz]" in labels
    r = gearbox("replay", path)
    assert r.returncode == 0 and "/speed_map/order_tracks" in r.stdout
    assert "bit-identical: yes" in r.stdout


def test_an_older_map_log_without_tracks_still_reads_plots_and_replays(tmp_path):
    path = os.path.join(DATA, "v1_speed_map.mcap")
    run = load_run(path)
    m = run.speed_map()
    assert m.order_labels == () and m.order_rms is None and m.dofs == ("pinion.y",)
    assert [p.name for p in plot_run(run, tmp_path)] == ["speed_map.png"]
    info = log_info(path)
    assert info["order_tracks"] is None and "order tracks" not in format_info(info)
    report = replay(path)
    assert [c.topic for c in report.topics] == ["/speed_map/points"]
    assert report.max_abs < 1e-16        # to rounding (tests/test_log_verification.py)
