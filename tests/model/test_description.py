"""Vehicle description loader: every bad field gives a clear error that names the file and the field."""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from uamtool.errors import ConfigError
from uamtool.model.description import builtin_path, load_description

BASE = builtin_path("section6-quadrotor").read_text()


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "vehicle.toml"
    p.write_text(text)
    return p


def test_builtin_descriptions_load():
    for name in ("section6-quadrotor", "arcas-octorotor"):
        d = load_description(name)
        assert d.arm.dof == 6
        assert d.camera.width == 640


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.replace("mass = 3.85", ""), r"vehicle\.toml: base\.mass: missing required field"),
        (lambda t: t.replace("masses = [0.15,", "masses = [-0.15,"), r"arm\.masses\[0\]: must be > 0, got -0\.15"),
        (lambda t: t.replace("q_low_deg = [-90.0", "q_low_deg = [95.0"), r"arm\.q_low_deg\[0\]: joint 1 limit low 95 must be below high 90"),
        (lambda t: t.replace("fx = 525.0", 'fx = "wide"'), r"camera\.fx: must be a number, got 'wide'"),
        (lambda t: t.replace('a = "L3"', 'a = "L9"'), r"arm\.dh\[2\]\.a: 'L9' is not a number or a name from arm\.lengths"),
        (lambda t: t.replace("masses = [0.15, 0.25,", "masses = [0.25,"), r"arm\.masses: must have 6 entries, got 5"),
        (lambda t: t.replace('layout = "quad-x"', 'layout = "hex"'), r"rotors\.layout: must be one of"),
        (lambda t: t.replace("{ id = 2,", "{ id = 1,"), r"objects\.target\.markers: marker ids must be unique"),
    ],
)
def test_bad_fields_give_errors_naming_the_field(tmp_path, edit, message):
    text = edit(BASE)
    assert text != BASE
    with pytest.raises(ConfigError, match=message):
        load_description(write(tmp_path, text))


def test_invalid_toml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"vehicle\.toml: not valid TOML"):
        load_description(write(tmp_path, "name = \n"))
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read"):
        load_description(tmp_path / "nope.toml")


def test_cli_reports_bad_description_in_one_line_without_traceback(tmp_path):
    path = write(tmp_path, BASE.replace("masses = [0.15,", "masses = [-0.15,"))
    res = subprocess.run([sys.executable, "-m", "uamtool", "model", str(path)], capture_output=True, text=True)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in res.stderr
    assert re.search(r"arm\.masses\[0\]: must be > 0", lines[0])


def test_cli_version_and_help_are_fast_and_do_not_import_heavy_libraries():
    code = ("import sys, uamtool.cli.app; heavy = {'pinocchio','cv2','mujoco','rerun','pandas','matplotlib'};"
            "print(sorted(heavy & set(sys.modules)))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip() == "[]"
    res = subprocess.run([sys.executable, "-m", "uamtool", "--version"], capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.startswith("uamtool ")


def test_shipped_descriptions_are_plain_toml_with_documented_fields():
    doc = tomllib.loads(BASE)
    assert {"base", "rotors", "arm", "camera", "objects"} <= set(doc)
