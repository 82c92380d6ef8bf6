"""``edd-sim doctor``: what works on this machine and what is missing."""

from __future__ import annotations

import importlib
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Check:
    name: str
    ok: bool
    detail: str
    required: bool = True


def _render_device() -> Check:
    # In a child process: a missing Vulkan driver can abort the interpreter.
    code = (
        "import sapien, numpy as np\n"
        "s = sapien.Scene(); c = s.add_camera('c', 32, 18, 1.0, 0.1, 10); s.update_render(); c.take_picture()\n"
        "d = sapien.render.get_device_summary() if hasattr(sapien.render, 'get_device_summary') else ''\n"
        "print('RENDERED', sapien.__version__, str(d).strip().splitlines()[0] if str(d).strip() else '', flush=True)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    # Judged by the picture having been taken (SAPIEN's teardown can fail at exit).
    if "RENDERED" in proc.stdout:
        return Check("rendering device (SAPIEN, Vulkan)", True, "sapien " + proc.stdout.split("RENDERED", 1)[1].strip())
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return Check("rendering device (SAPIEN, Vulkan)", False,
                 f"{tail[0]} -- install a Vulkan driver: Mesa >= 25 lavapipe (bookworm-backports "
                 "mesa-vulkan-drivers) or a GPU driver; `make setup` does it on Debian bookworm as root")


def _module(name: str, label: str, required: bool = True, hint: str = "") -> Check:
    try:
        module = importlib.import_module(name)
    except Exception as exc:  # noqa: BLE001 - any import failure is what we report
        return Check(label, False, f"{type(exc).__name__}: {exc}" + (f" -- {hint}" if hint else ""), required)
    return Check(label, True, getattr(module, "__version__", "installed"), required)


def _torch() -> list[Check]:
    checks = [_module("torch", "torch"), _module("torchvision", "torchvision")]
    if all(c.ok for c in checks):
        import torch

        cuda = torch.cuda.is_available()
        checks.append(Check("CUDA", cuda, torch.cuda.get_device_name(0) if cuda else "not available: training runs on the CPU", False))
        from learners.weights import available

        for name, path, detail in available():
            checks.append(Check(f"encoder weights --weights {name}", path is not None, detail +
                                ("" if path or name != "imagenet" else ": encoders start from random weights unless "
                                 "--weights sim or PATH is given"), False))
    return checks


def _grounded_sam() -> Check:
    try:
        from edd_sim.segmentation.grounded_sam import missing_weights
    except ImportError as exc:
        return Check("segmenter: grounded-sam", False, f"unavailable ({exc})", False)
    missing = missing_weights()
    package = _module("autodistill_grounded_sam", "autodistill-grounded-sam", False)
    ok = package.ok and not missing
    detail = "ready" if ok else "; ".join(([] if package.ok else ["pip install autodistill-grounded-sam"]) +
                                          [f"missing {what}: put {path} (from {url})" for path, url, what in missing])
    return Check("segmenter: grounded-sam", ok, detail, False)


def run_checks() -> list[Check]:
    checks = [_render_device()]
    checks += _torch()
    checks.append(_module("rerun", "rerun-sdk (viewer logging)"))
    checks.append(_module("mani_skill", "mani-skill (gym env)"))
    checks.append(_module("cv2", "opencv (HOG segmenter)"))
    checks.append(_module("mediapipe", "segmenter: mediapipe", False, "pip install --no-deps mediapipe==0.10.21 (see README)"))
    checks.append(_grounded_sam())
    return checks
