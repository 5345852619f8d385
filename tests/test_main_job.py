"""The README's main job, end to end, through the installed console script (as a user runs it):
`gearbox demo --quick` must finish with status 0 and write its tables, plots, FMU and logs.

It also runs the isolated co-simulation worker's exit path: an abort at process exit after
FMUs were freed (pythonfmu with numpy's runtime) once failed the run although its results were
complete. Whether that abort shows depends on the heap layout, so this test cannot always
reproduce it; the worker now ends without the C exit handlers.

It never skips: without a console script of this interpreter (next to it or in its scripts
directory) it runs the same entry point as ``python -m gearbox.cli``."""
import importlib.util
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest


def gearbox_command() -> list[str]:
    """The command that runs this interpreter's ``gearbox``: its console script if installed,
    else ``python -m gearbox.cli``; fails (never skips) when neither exists."""
    name = "gearbox.exe" if os.name == "nt" else "gearbox"
    for folder in (Path(sys.executable).parent, Path(sysconfig.get_path("scripts"))):
        if (folder / name).is_file():
            return [str(folder / name)]
    if importlib.util.find_spec("gearbox.cli.__main__") is not None:
        return [sys.executable, "-m", "gearbox.cli"]
    pytest.fail(f"no gearbox command for {sys.executable}: no console script in "
                f"{Path(sys.executable).parent} or {sysconfig.get_path('scripts')}, and "
                "gearbox.cli is not importable; install the package (make install)")


def test_gearbox_command_is_this_interpreters():
    r = subprocess.run(gearbox_command() + ["check", "config1"], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.slow
def test_demo_quick_end_to_end(tmp_path):
    cmd = gearbox_command()
    r = subprocess.run(cmd + ["demo", "--out", str(tmp_path), "--quick"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "Traceback" not in r.stderr
    for rel in ("modes/tables.txt", "modes/fig5.png", "response/forced_response.txt",
                "response/speed_map_caseIV.png", "response/speed_map_caseIV_LTV.mcap",
                "fmu/Gearbox.fmu", "fmu/fmu_runup.png", "fmu/fmu_runup.mcap"):
        assert (tmp_path / rel).is_file(), rel
    replay = subprocess.run(cmd + ["replay", str(tmp_path / "fmu" / "fmu_runup.mcap")],
                            capture_output=True, text=True, timeout=600)
    assert replay.returncode == 0 and "bit-identical: yes" in replay.stdout
