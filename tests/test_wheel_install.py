"""The package as a user installs it: a wheel (not editable), run from another working directory.

The project is copied (without virtual environments, build folders or caches, so that nothing
stale can enter the wheel), built with ``pip wheel --no-deps``, installed with
``pip install --no-deps --target SITE`` and run with this interpreter and ``PYTHONPATH=SITE``
from an unrelated folder. The checks: the import resolves to SITE and not to the source tree,
the embedded descriptions load, and the FMU builds from the installed package alone (its slave
and ``gearbox`` copy come from SITE). The demo from the installed wheel is the slow test.
"""
import filecmp
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_SKIP = shutil.ignore_patterns(".git", ".venv", "venv", "build", "dist", "out", "*.egg-info",
                               "__pycache__", ".pytest_cache", "*.fmu", "*.mcap")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(site folder, working folder, environment) of a wheel built from this checkout."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=_SKIP, symlinks=True)
    wheels, site, cwd = tmp / "wheels", tmp / "site", tmp / "elsewhere"
    cwd.mkdir()
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)],
        cwd=tmp, timeout=300)
    built = sorted(wheels.glob("gearbox-*.whl"))
    assert len(built) == 1, built
    run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site),
         str(built[0])], cwd=tmp, timeout=300)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env.update(PYTHONPATH=str(site), PYTHONNOUSERSITE="1", OPENBLAS_NUM_THREADS="1",
               OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    return {"wheel": built[0], "site": site, "cwd": cwd, "env": env}


def run(cmd, *, cwd, env=None, timeout=120):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} exited {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    assert "Traceback" not in r.stderr, r.stderr[-3000:]
    return r


def py(installed, code, timeout=120):
    return run([sys.executable, "-c", code], cwd=installed["cwd"], env=installed["env"],
               timeout=timeout)


def test_wheel_holds_the_package_and_its_data_only(installed):
    names = zipfile.ZipFile(installed["wheel"]).namelist()
    assert all(n.startswith(("gearbox/", "gearbox-0")) for n in names), names
    for needed in ("gearbox/data/config1.toml", "gearbox/data/config2.toml",
                   "gearbox/data/config3.toml", "gearbox/fmi/sources/gearbox_fmu.py",
                   "gearbox/fmi/sources/signal_source.py", "gearbox/cli/__main__.py",
                   "gearbox/transient/stepper_kernel.c"):
        assert needed in names, needed


def test_installed_wheel_compiles_and_uses_the_stepper_kernel(installed, tmp_path):
    code = ("import os; os.environ['GEARBOX_KERNEL_CACHE'] = os.environ['CACHE']\n"
            "from gearbox.model.settings import build, ModelSettings\n"
            "from gearbox.io.description_file import load\n"
            "from gearbox.transient.methods import create_stepper\n"
            "st = create_stepper(build(load('config1'), ModelSettings()), 'fast')\n"
            "print(st.options['kernel'])")
    env = dict(installed["env"], CACHE=str(tmp_path / "cache"))
    r = run([sys.executable, "-c", code], cwd=installed["cwd"], env=env)
    assert r.stdout.split() == ["c"], r.stdout + r.stderr
    assert list((tmp_path / "cache").glob("stepper_kernel-*.so")), "no library in the cache"


def test_import_resolves_to_the_installed_wheel(installed):
    out = py(installed, "import gearbox, gearbox.fmi.build as b; print(gearbox.__file__); "
                        "print(b.__file__)").stdout.split()
    site = installed["site"].resolve()
    for path in out:
        assert Path(path).resolve().is_relative_to(site), (path, site)
        assert not Path(path).resolve().is_relative_to(ROOT), path


def test_check_of_an_embedded_description_from_the_wheel(installed):
    r = run([sys.executable, "-m", "gearbox.cli", "check", "config1"], cwd=installed["cwd"],
            env=installed["env"])
    assert r.stdout.startswith("config1: ok (2 gears, 2 shafts, 1 meshes, 12 DOF)"), r.stdout


@pytest.mark.fmu
def test_fmu_builds_from_the_installed_package(installed):
    dest = installed["cwd"] / "fmu"
    out = py(installed, "from gearbox.fmi.build import build_fmu; "
                        f"print(build_fmu({str(dest)!r}))", timeout=300).stdout.strip().splitlines()
    fmu = Path(out[-1])
    assert fmu.is_file() and fmu.parent == dest
    site = installed["site"] / "gearbox"
    unpacked = installed["cwd"] / "fmu_unpacked"
    with zipfile.ZipFile(fmu) as z:
        names = z.namelist()
        z.extractall(unpacked)
    assert "modelDescription.xml" in names
    shipped = sorted(n[len("resources/gearbox/"):] for n in names
                     if n.startswith("resources/gearbox/") and n.endswith(".py"))
    assert shipped == sorted(str(p.relative_to(site)) for p in site.rglob("*.py")), \
        "the FMU must carry the installed package's modules"
    _, mismatch, errors = filecmp.cmpfiles(site, unpacked / "resources" / "gearbox", shipped,
                                           shallow=False)
    assert not mismatch and not errors, (mismatch, errors)
    assert filecmp.cmp(site / "fmi" / "sources" / "gearbox_fmu.py",
                       unpacked / "resources" / "gearbox_fmu_slave.py", shallow=False)
    py(installed, "from fmpy import read_model_description; "
                  f"md = read_model_description({str(fmu)!r}); "
                  "assert md.coSimulation is not None and md.modelVariables")


@pytest.mark.slow
def test_demo_quick_from_the_installed_wheel(installed):
    out = installed["cwd"] / "out"
    run([sys.executable, "-m", "gearbox.cli", "demo", "--quick", "--out", str(out)],
        cwd=installed["cwd"], env=installed["env"], timeout=900)
    for rel in ("modes/tables.txt", "modes/fig5.png", "response/forced_response.txt",
                "fmu/Gearbox.fmu", "fmu/fmu_runup.png", "fmu/fmu_runup.mcap"):
        assert (out / rel).is_file(), rel
