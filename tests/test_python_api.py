"""The public Python API: every exported name exists, and docs/python_api.md's worked example
runs as written and gets right answers (checked against independent values here)."""
import re
from pathlib import Path

import numpy as np
import pytest

import gearbox

DOC = Path(__file__).resolve().parents[1] / "docs" / "python_api.md"


def test_every_exported_name_exists():
    missing = [n for n in gearbox.__all__ if not hasattr(gearbox, n)]
    assert not missing


def test_worked_example_runs_and_its_numbers_are_right(tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(encoding="utf-8"), re.S)
    assert len(blocks) == 2
    monkeypatch.chdir(tmp_path)
    ns = {}
    exec(compile(blocks[1] + "\n" + blocks[0], str(DOC), "exec"), ns)
    # the paper's Table 2: 656 Hz torsion/mesh mode (within its printed precision)
    assert ns["modes"].frequencies_hz[1] == pytest.approx(656, abs=1)
    # harmonic balance on the exact periodic solution (shooting)
    assert ns["gap"] / ns["steady"].rms("pinion.y") < 1e-5
    # the map's peak: the mesh frequency 27 f on the 1444.7 Hz mode (f_n6, Table 6's 53.5 Hz),
    # to within two steps of the log-spaced grid
    step = np.log(ns["result"].speeds_hz[1] / ns["result"].speeds_hz[0])
    assert abs(np.log(27 * ns["peak"] / 1444.7)) <= 2 * step
    assert ns["report"].bit_identical
    for name in ("speed_map.png", "steady_state.png", "run.mcap"):
        assert (tmp_path / name).stat().st_size > 0
    assert np.isfinite(ns["out"].mesh_force).all()
