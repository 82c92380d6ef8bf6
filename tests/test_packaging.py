"""A non-editable install finds scenes/ and assets/ as package data."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_wheel_ships_specs_recipes_and_norms(tmp_path: Path):
    wheel_dir, target = tmp_path / "wheel", tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT),
                    "-w", str(wheel_dir)], check=True, capture_output=True, cwd=tmp_path)
    wheel = next(wheel_dir.glob("edd_sim-*.whl"))
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target), str(wheel)],
                   check=True, capture_output=True)
    code = (
        "import edd_sim.resources as r, edd_sim.scene.spec as s, edd_sim.labels.norm_model as n, edd_sim.scene.assets as a\n"
        "assert str(r.scenes_dir()).startswith(%r), r.scenes_dir()\n"
        "assert 'Home' in s.spec_files() and len(s.load_sequences()) == 5\n"
        "s.get_spec('MeetingRoom'); n.default_model(); assert 'sofa' in a.furniture_recipes()\n"
        "print('ok')\n" % str(target)
    )
    env = {**os.environ, "PYTHONPATH": str(target)}
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, env=env)
    assert result.returncode == 0 and "ok" in result.stdout, result.stderr


# pip check's complaints that are expected, each with its reason (scripts/setup.sh, README "Set-up notes").
EXPECTED_PIP_CHECK = {
    # mediapipe 0.10.21 is installed with --no-deps: it declares numpy<2 but its selfie
    # segmentation runs on numpy 2, and it needs none of these for it.
    "mediapipe": ("jax", "jaxlib", "opencv-contrib-python", "sentencepiece", "sounddevice", "numpy"),
    # Avalanche 0.6.0's test extra goes in with --no-deps and only what its EWC, LwF and DER modules
    # import (scripts/setup.sh); these are what those packages declare beyond that.
    "wandb": ("setproctitle",),
    "tensorboard": ("grpcio", "markdown", "tensorboard-data-server", "werkzeug"),
    "beautifulsoup4": ("soupsieve",),
}


def _unexpected_pip_check(output: str) -> list[str]:
    """The lines of ``pip check`` output that EXPECTED_PIP_CHECK does not explain."""
    import re

    bad = []
    for line in output.splitlines():
        m = re.match(r"(\S+) \S+ (?:requires (\S+?),|has requirement (\S+?)[<>=!~ ,])", line)
        if not line.strip() or line.startswith("No broken requirements"):
            continue
        if not m or (m.group(2) or m.group(3)).lower() not in EXPECTED_PIP_CHECK.get(m.group(1).lower(), ()):
            bad.append(line)
    return bad


def test_pip_check_is_clean_apart_from_the_documented_exceptions():
    result = subprocess.run([sys.executable, "-m", "pip", "check"], capture_output=True, text=True)
    bad = _unexpected_pip_check(result.stdout + result.stderr)
    assert not bad, ("pip check complaints that are not documented (fix the install, or add the package and its "
                     "reason to EXPECTED_PIP_CHECK and the README's set-up notes):\n" + "\n".join(bad))
    # the filter itself: an undocumented complaint is reported, documented ones are not
    assert _unexpected_pip_check("mediapipe 0.10.21 requires jax, which is not installed.\n"
                                 "mediapipe 0.10.21 has requirement numpy<2, but you have numpy 2.4.6.") == []
    assert _unexpected_pip_check("edd-sim 0.1.0 requires pycocotools, which is not installed.") != []


def test_cv2_comes_from_one_opencv_distribution():
    from importlib.metadata import packages_distributions

    providers = packages_distributions().get("cv2", [])
    assert len(set(providers)) == 1, f"cv2 is shipped by {sorted(set(providers))}: one OpenCV must be installed"
    assert providers[0] == "opencv-python"  # the one SAPIEN requires
    import cv2

    cv2.HOGDescriptor_getDefaultPeopleDetector()  # OpenCV 4's built-in people detector (the hog source)


def test_building_the_package_prints_no_setuptools_warning(tmp_path: Path):
    """The builds scripts/setup.sh and a wheel install run raise no warning (pip shows those even with -q)."""
    code = (
        "import sys, warnings\n"
        "from setuptools import build_meta as b\n"
        "out = sys.argv[1]  # setuptools rewrites sys.argv\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    warnings.filterwarnings('ignore', 'Editable installation')  # as scripts/setup.sh does\n"
        "    b.build_wheel(out)\n"
        "    b.build_editable(out)\n"
        "for w in caught:\n"
        "    print('WARNING', w.category.__name__, str(w.message).splitlines()[0])\n"
    )
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "WARNING" not in result.stdout, result.stdout
    assert "PYTHONWARNINGS=\"ignore:Editable installation\"" in (ROOT / "scripts/setup.sh").read_text()
    # and what pip itself prints for a wheel build, quietly
    pip = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", str(ROOT),
                          "-w", str(tmp_path / "pip")], capture_output=True, text=True, cwd=tmp_path)
    assert pip.returncode == 0 and "warning" not in (pip.stdout + pip.stderr).lower(), pip.stderr[-3000:]
