"""The README's main job, end to end, through the installed console script (as a user runs it):
`gearbox demo --quick` must finish with status 0 and write its tables, plots, FMU and logs.

It also runs the isolated co-simulation worker's exit path: an abort at process exit after
FMUs were freed (pythonfmu with numpy's runtime) once failed the run although its results were
complete. Whether that abort shows depends on the heap layout, so this test cannot always
reproduce it; the worker now ends without the C exit handlers."""
import subprocess
import sys
from pathlib import Path

import pytest


def test_demo_quick_end_to_end(tmp_path):
    script = Path(sys.executable).with_name("gearbox")
    if not script.exists():
        pytest.skip("console script not installed next to the interpreter")
    r = subprocess.run([str(script), "demo", "--out", str(tmp_path), "--quick"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    for rel in ("modes/tables.txt", "modes/fig5.png", "response/forced_response.txt",
                "response/speed_map_caseIV.png", "response/speed_map_caseIV_LTV.mcap",
                "fmu/Gearbox.fmu", "fmu/fmu_runup.png", "fmu/fmu_runup.mcap"):
        assert (tmp_path / rel).is_file(), rel
    replay = subprocess.run([str(script), "replay", str(tmp_path / "fmu" / "fmu_runup.mcap")],
                            capture_output=True, text=True, timeout=600)
    assert replay.returncode == 0 and "bit-identical: yes" in replay.stdout
