"""Validation of transmission descriptions: every problem reported with path, rule and value;
the CLI prints them and exits 2 without a traceback."""
import copy
import subprocess
import sys

import pytest
from conftest import pair_dict

from gearbox.core.errors import SpecError
from gearbox.model.validation import transmission_from_dict


def problems_of(d):
    with pytest.raises(SpecError) as err:
        transmission_from_dict(d)
    return err.value.problems


def test_valid_pair_passes(pair):
    tx = transmission_from_dict(pair)
    assert tx.gear_names == ("pinion", "wheel")


def test_collects_every_problem(pair):
    d = copy.deepcopy(pair)
    d["gears"][0]["teeth"] = 0
    d["gears"][1]["face_width"] = -0.01
    d["meshes"][0]["stiffness_per_length"] = float("nan")
    d["shafts"][0]["bearings"][0]["stiffness"] = [1e9, -1, 0]
    d["shafts"][1]["outer_diameter"] = 0.0
    paths = {p.path for p in problems_of(d)}
    assert {"gears[0].teeth", "gears[1].face_width", "meshes[0].stiffness_per_length",
            "shafts[0].bearings[0].stiffness", "shafts[1].outer_diameter"} <= paths


def test_problem_names_rule_and_value(pair):
    d = copy.deepcopy(pair)
    d["gears"][0]["teeth"] = 3
    (p,) = problems_of(d)
    assert p.path == "gears[0].teeth" and "must be an integer >= 5" in p.rule and p.value == 3
    assert "gears[0].teeth: must be an integer >= 5, got 3" in str(SpecError([p]))


@pytest.mark.parametrize("mutate, path, words", [
    (lambda d: d["meshes"][0].__setitem__("gears", ["pinion", "idler2"]), "meshes[0].gears",
     "unknown gear"),
    (lambda d: d["gears"].append(dict(d["gears"][0])), "gears[2].name", "duplicate"),
    (lambda d: d["shafts"].pop(), "gears[1]", "gear on no shaft"),
    (lambda d: d["gears"][1].__setitem__("helix_angle_deg", 10.0), "meshes[0].gears",
     "opposite hand"),
    (lambda d: d["gears"][1].__setitem__("module", 0.003), "meshes[0].gears", "same module"),
    (lambda d: d["shafts"][0]["gears"][0].__setitem__("position", 5.0),
     "shafts[0].gears[0].position", "outside its shaft"),
    (lambda d: d["gears"][0].__setitem__("colour", "red"), "gears[0].colour", "unknown field"),
    (lambda d: d["meshes"][0].__setitem__("flank", 2), "meshes[0].flank", "+1 or -1"),
    (lambda d: d["meshes"].clear(), "meshes", "disconnected"),
    # below the sum of the base radii no profile shift makes them fit (0.07 m, above the
    # standard 0.061 m, is now a profile-shifted pair at 35 deg operating pressure angle)
    (lambda d: d["meshes"][0].__setitem__("centre_distance", 0.05), "meshes[0].centre_distance",
     "must exceed the sum of the base radii"),
    (lambda d: d["shafts"][0]["bearings"].pop(), "shafts[0].bearings", "at least two bearings"),
])
def test_rules(pair, mutate, path, words):
    d = copy.deepcopy(pair)
    mutate(d)
    probs = problems_of(d)
    assert any(p.path == path and words in p.rule for p in probs), [str(p) for p in probs]


def test_loop_that_does_not_close():
    d = pair_dict()
    d["gears"].append({"name": "third", "teeth": 27, "module": 0.002, "face_width": 0.02})
    d["shafts"].append({"name": "s3", "length": 0.2, "outer_diameter": 0.03,
                        "gears": [{"gear": "third", "position": 0.1}],
                        "bearings": [{"position": 0.0}, {"position": 0.2}]})
    d["meshes"].append({"gears": ["wheel", "third"], "angle_deg": 0.0,
                        "stiffness_per_length": 1e9, "contact_length": 0.02})
    d["meshes"].append({"gears": ["third", "pinion"], "angle_deg": 0.0,
                        "stiffness_per_length": 1e9, "contact_length": 0.02})
    probs = problems_of(d)
    assert any("loop does not close" in p.rule for p in probs)


def test_cli_bad_file_exits_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[[gears]]\nname = "a"\nteeth = 2\nface_width = 0.01\nmodule = 0.002\n')
    r = subprocess.run([sys.executable, "-m", "gearbox.cli", "check", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "gears[0].teeth: must be an integer >= 5, got 2" in r.stderr


def test_cli_toml_syntax_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[[gears]\nname=")
    r = subprocess.run([sys.executable, "-m", "gearbox.cli", "modes", str(bad)],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "not valid TOML" in r.stderr


def test_cli_missing_file():
    r = subprocess.run([sys.executable, "-m", "gearbox.cli", "modes", "/nonexistent.toml"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no such file" in r.stderr


def test_cli_modes_json():
    import json
    r = subprocess.run([sys.executable, "-m", "gearbox.cli", "modes", "config1", "--json"],
                       capture_output=True, text=True, check=True)
    data = json.loads(r.stdout)
    assert data["rigid_modes"] == 1
    f = data["frequencies_hz"]
    assert f == sorted(f) and f[0] == 0.0 and len(data["modes"]) == 12
    assert {"frequency_hz", "kind"} <= set(data["modes"][1])
