"""A non-editable install finds scenes/ and assets/ as package data."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_wheel_ships_specs_recipes_and_norms(tmp_path: Path):
    wheel_dir, target = tmp_path / "wheel", tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT),
                    "-w", str(wheel_dir)], check=True, capture_output=True, cwd=tmp_path)
    wheel = next(wheel_dir.glob("edd_sim-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    code = (
        "import edd_sim.resources as r, edd_sim.spec as s, edd_sim.norm_model as n, edd_sim.assets as a\n"
        "assert str(r.scenes_dir()).startswith(%r), r.scenes_dir()\n"
        "assert 'Home' in s.spec_files() and len(s.load_sequences()) == 5\n"
        "s.get_spec('MeetingRoom'); n.default_model(); assert 'sofa' in a.furniture_recipes()\n"
        "print('ok')\n" % str(target)
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr
