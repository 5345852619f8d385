"""Property-based tests: mutated example descriptions and bad CLI arguments (hypothesis).

Every mutated description pushed through load -> validate -> build -> modes gives either a
result with finite, non-negative frequencies and a symmetric assembly, or a SpecError whose every
problem names a path and a rule; through the CLI, exit status 0 or 2 and never a traceback.
Bounded: a few hundred cases in all (benchmarks/fuzz_descriptions.py runs ten thousand).
"""
import contextlib
import io
import json
import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gearbox.cli.main import main
from tests.fuzz_mutations import examples, mutate, outcome, to_toml

EXAMPLES = examples()
FAST = settings(max_examples=250, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(which=st.integers(0, len(EXAMPLES) - 1), seed=st.integers(0, 2 ** 32 - 1),
       n=st.integers(1, 3))
def test_mutated_descriptions_give_a_result_or_a_spec_error(which, seed, n):
    name, d = EXAMPLES[which]
    kind, detail = outcome(mutate(d, random.Random(seed), n))
    assert kind in ("ok", "spec_error"), (name, seed, n, kind, detail)


def _run(argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:             # argparse's own usage errors: status 2
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


@settings(max_examples=30, deadline=None, derandomize=True)
@given(which=st.integers(0, len(EXAMPLES) - 1), seed=st.integers(0, 2 ** 32 - 1))
def test_mutated_descriptions_through_the_cli(tmp_path_factory, which, seed):
    name, d = EXAMPLES[which]
    path = tmp_path_factory.mktemp("fuzz") / "d.toml"
    path.write_text(to_toml(mutate(d, random.Random(seed))), encoding="utf-8")
    for cmd in ("check", "modes"):
        rc, out, err = _run([cmd, str(path), *(["--json"] if cmd == "modes" else [])])
        assert rc in (0, 2), (name, seed, cmd, rc, err)
        assert "Traceback" not in err
        if rc == 2:
            assert "invalid input" in err
        elif cmd == "modes":
            data = json.loads(out, parse_constant=lambda c: pytest.fail(f"bare {c} in JSON"))
            assert all(math.isfinite(f) and f >= 0 for f in data["frequencies_hz"])


BAD_ARGS = [
    ["speedmap", "config1", "--points", "0"], ["speedmap", "config1", "--from", "10", "--to", "5"],
    ["speedmap", "config1", "--from", "-1"], ["speedmap", "config1", "--from", "nan"],
    ["speedmap", "config1", "--to", "1e308"], ["speedmap", "config1", "--points", "1e11"],
    ["speedmap", "config1", "--dof", "nope.y", "--points", "2"],
    ["speedmap", "config1", "--mesh-harmonics", "0"], ["speedmap", "config1", "--shaft-harmonics", "-1"],
    ["speedmap", "config1", "--mesh-harmonics", "50", "--shaft-harmonics", "50"],
    ["speedmap", "config1", "--plot", "x.txt"], ["speedmap", "config1", "--json", ""],
    ["speedmap", "config1", "--damping", "1e308"], ["speedmap", "config1", "--damping", "-1"],
    ["speedmap", "config1", "--case", "IV", "--case-mesh-harmonics", "1000000"],
    ["speedmap", "config1", "--stiffness-variation", "1"],
    ["response", "config1", "--speed", "0"], ["response", "config1", "--speed", "-3"],
    ["response", "config1", "--speed", "nan"], ["response", "config1", "--speed", "1e308"],
    ["response", "config1", "--speed", "30", "--top", "0"],
    ["response", "config1", "--speed", "30", "--points", "1"],
    ["response", "config1", "--speed", "30", "--periods", "0"],
    ["response", "config2", "--speed", "30"],                  # no gear named pinion: fine
    ["response", "config1", "--speed", "30", "--dof", "gear9.y"],
    ["simulate", "config1", "--speed", "1e12", "--duration", "1", "--step", "1e-3", "--log", "x.mcap"],
    ["simulate", "config1", "--speed", "30", "--duration", "1e12", "--step", "1e-3", "--log", "x.mcap"],
    ["simulate", "config1", "--speed", "30", "--duration", "1e308", "--step", "1e-3", "--log", "x.mcap"],
    ["simulate", "config1", "--speed", "30", "--duration", "1", "--step", "0", "--log", "x.mcap"],
    ["simulate", "config1", "--speed", "30", "--duration", "1", "--step", "-1", "--log", "x.mcap"],
    ["simulate", "config1", "--speed", "30", "--duration", "1", "--step", "2", "--log", "x.mcap"],
    ["simulate", "config1", "--speed", "30", "--duration", "100", "--step", "1e-9", "--log", "x.mcap"],
    ["replay", "missing.mcap", "--rtol", "nan"], ["modes", "nonexistent.toml"],
    ["check", ""], ["paper", "--out", ""], ["demo", "--out", " "], ["log", "info", ""],
    ["log", "recover", "missing.mcap", ""], ["log", "plot", "missing.mcap", "--out", ""],
    ["check", "config1", "--torque", "0"], ["check", "config1", "--torque", "nan"],
]


@pytest.mark.parametrize("argv", BAD_ARGS, ids=[" ".join(a)[:60] for a in BAD_ARGS])
def test_bad_cli_arguments_are_clear_errors_before_work(argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    rc, out, err = _run(argv)
    if argv[:3] == ["response", "config2", "--speed"]:
        assert rc == 0 and "gear1.y" in out             # the reference gear's y by default
        return
    assert rc == 2, (argv, rc, out, err)
    assert "Traceback" not in err
    assert not list(tmp_path.iterdir())                 # nothing written: stopped before work
    if "--dof" in argv:
        assert "unknown DOF (known: " in err


def _set(path, value):
    def f(d):
        node = d
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = value
    return f


ISSUE_CASES = [   # the findings listed in the issue, each now a SpecError naming its field
    ("config1", _set(("shafts", 0, "gears"), 1), "shafts[0].gears"),
    ("config3", _set(("shafts", 1, "gears", 0, "position"), 1e-300), "shafts[1].gears"),
    ("config1", _set(("shafts", 0, "outer_diameter"), 1e100), "shafts[0].outer_diameter"),
    ("config1", _set(("gears", 0, "mass"), 5e-324), "gears[0].mass"),
    ("config1", _set(("gears", 0, "face_width"), 1e308), "gears[0].face_width"),
    ("config1", _set(("meshes", 0, "excitation"), {"model": ["table"]}),
     "meshes[0].excitation.model"),
    ("config1", _set(("meshes", 0, "excitation"), {"model": "table", "file": "a\x00.csv"}),
     "meshes[0].excitation.file"),
    ("config1", _set(("meshes", 0, "excitation"), {"model": "fourier", "ste": {"terms": [
        {"amplitude": 1e-6, "mesh_order": 2 ** 63 - 1}]}}),
     "meshes[0].excitation.ste.terms[0].mesh_order"),
    ("config1", _set(("gears", 0, "teeth"), 1e20), "gears[0].teeth"),
    ("config1", _set(("gears", 0, "teeth"), 10 ** 6), "gears[0].teeth"),
    ("helical_pair", _set(("meshes", 0, "excitation", "max_mesh_order"), 10 ** 9),
     "meshes[0].excitation.max_mesh_order"),
    ("config1", _set(("shafts", 0, "gears", 0, "position"), 0.03), "shafts[0].stiffness_scale"),
    ("config1", _set(("meshes", 0, "excitation"), {"model": "geometrik"}),
     "meshes[0].excitation.model"),
    ("helical_pair", _set(("meshes", 0, "excitation", "tip_relief"), -1e-6),
     "meshes[0].excitation.tip_relief"),
]


@pytest.mark.parametrize("name, change, path", ISSUE_CASES,
                         ids=[c[2] for c in ISSUE_CASES])
def test_the_issue_findings_are_spec_errors_naming_the_field(name, change, path):
    import copy

    from gearbox.core.errors import SpecError
    from gearbox.model.validation import transmission_from_dict
    d = copy.deepcopy(dict(EXAMPLES)[name])
    change(d)
    with pytest.raises(SpecError) as err:
        transmission_from_dict(d)
    assert path in [p.path for p in err.value.problems], err.value
