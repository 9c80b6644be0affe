"""The README's examples run and say what the package does."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from conftest import REPO

README = (REPO / "README.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_quick_start_has_exactly_two_commands():
    section = README.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    commands = [b.strip() for b in re.findall(r"```bash\n(.*?)```", section, flags=re.S)]
    assert len(commands) == 2
    assert "flowportrait demo" in commands[0]
    assert "pytest" in commands[1] and "[test]" in commands[1]


def test_ci_runs_the_readme_test_command():
    ci = (REPO / ".ci" / "run").read_text()
    test_cmd = _blocks("bash")[1].strip()
    assert test_cmd in ci


def test_python_example_runs_and_prints_what_it_claims(capsys):
    code = _blocks("python")[0]
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("['saddle']") and "-30." in out[0]
    assert out[1].startswith("['spiral']") and "[[3. 4.]]" in out[1]


def test_fit_json_example_matches_the_command(tmp_path):
    from flowportrait.io import write_flow
    from flowportrait.synthetic import affine_field

    example = json.loads(_blocks("json")[0])
    path = tmp_path / "saddle.npy"
    write_flow(path, affine_field([[0, 1], [1, 0]], [30, 30], (10, 10)))
    out = subprocess.run([sys.executable, "-m", "flowportrait", "fit", str(path), "--json"],
                         capture_output=True, text=True, check=True).stdout
    doc = json.loads(out)
    assert set(doc) == set(example)
    assert set(doc["windows"][0]) == set(example["windows"][0])
    w, e = doc["windows"][0], example["windows"][0]
    assert w["type"] == e["type"] == "saddle"
    np.testing.assert_allclose(w["A"], e["A"], atol=1e-6)  # the .npy holds float32
    np.testing.assert_allclose(w["critical_point"], e["critical_point"], atol=1e-6)


@pytest.mark.parametrize("command", ["demo", "detect", "fit", "plot-fit", "synth", "evaluate", "report"])
def test_every_documented_command_exists(command):
    assert f"flowportrait {command}" in README
    r = subprocess.run([sys.executable, "-m", "flowportrait", command, "--help"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
