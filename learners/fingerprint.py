"""What a training run was made from, so that a resume on anything else is refused.

``config.yaml`` holds the run's settings (``config``, the continual-learning method and its
options among them: a resume with another method or other options, e.g. ER's replay refill or
mix, is refused) and this fingerprint
(``fingerprint``): the images (their ids; the size and modification time of each
image, mask and scene file; the mean scores), the Detections file (path, size,
modification time), the encoder weights (loaded or not; the file's identity), the
resolved device and the number of torch CPU threads. Training on the CPU is
deterministic for a given thread count but not across thread counts (the reductions
split differently; ``predictions.csv`` differs), so the count is part of it.

Re-running ``train`` on a run folder compares both with what it would train now;
:func:`resume_changes` lists every difference in words (``[]``: resume).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS
from edd_sim.guard import changes, file_identity

# RunConfig fields that do not change results: a resumed run may differ in these. (threads does change
# them, but 0 means "torch's default": the resolved count is compared through the fingerprint instead.)
VOLATILE = ("workers", "threads", "cache")
LABELS = {"images": "images", "image_files": "image, mask or scene files (size or modification time)",
          "scores": "annotation scores", "detections": "Detections file (path, size or modification time)",
          "weights": "encoder weights (loaded or their file)", "device": "device", "torch_threads": "torch CPU threads"}
OPAQUE = ("image_files", "scores", "detections", "weights")


def _digest(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _stats(paths) -> list:
    out = []
    for path in paths:
        if path:
            st = os.stat(path)
            out.append([st.st_size, st.st_mtime_ns])
        else:
            out.append(None)
    return out


def data_fingerprint(df: pd.DataFrame, detections: str | None) -> dict:
    """The images, their files and scores (rows of :func:`edd_sim.data.dataset.load_dataset`) and the Detections file."""
    ids = [str(i) for i in df["image_id"]]
    files = [_stats(df[c]) for c in ("image_path", "mask_path", "scene_path")]
    return {
        "images": f"{len(ids)} ({_digest(ids)})",
        "image_files": _digest(files),
        "scores": _digest(np.round(df[list(ACTIONS)].to_numpy(float), 9).tolist()),
        "detections": file_identity(detections) if detections else "ground-truth masks",
    }


def run_fingerprint(cfg, df: pd.DataFrame, *, weights_info: dict, device, threads: int) -> dict:
    path = weights_info.get("path")
    weights = {"loaded": bool(weights_info.get("loaded")),
               "file": file_identity(path) if weights_info.get("loaded") and path and Path(path).is_file() else None}
    return {**data_fingerprint(df, cfg.detections), "weights": weights, "device": str(device),
            "torch_threads": int(threads)}


def _image_changes(out: Path, df: pd.DataFrame) -> list[str]:
    """Images added or removed since the run's splits.csv was written."""
    path = out / "splits.csv"
    if not path.exists():
        return []
    old = set(pd.read_csv(path, usecols=["image_id"], dtype={"image_id": str})["image_id"])
    new = set(df["image_id"].astype(str))
    out_ = []
    for what, ids in (("added", sorted(new - old)), ("removed", sorted(old - new))):
        if ids:
            out_.append(f"{len(ids)} image(s) {what} ({', '.join(ids[:3])}{' ...' if len(ids) > 3 else ''})")
    return out_


def _options(cfg: dict) -> dict:
    """A config's method options as the method resolves them (typed, defaults filled in), so that an
    option left out and the same option given at its default are the same run, and a run from before
    an option existed resumes under its default; the recorded ones where they do not resolve."""
    from .methods import MethodError, build_method

    given = dict(cfg.get("method_options") or {})
    try:
        return build_method(cfg.get("method"), given).opts
    except (MethodError, TypeError):
        return given


def resume_changes(out: Path, recorded: dict, *, cfg, fingerprint: dict, df: pd.DataFrame) -> list[str]:
    """Every difference between the run recorded in ``out/config.yaml`` (``recorded``) and this one."""
    old_cfg, new_cfg = dict(recorded.get("config") or {}), cfg.to_dict()
    if "method" not in old_cfg:  # a run from before methods: its regime's method, no options
        from .methods import REGIME_METHOD

        old_cfg.update(method=REGIME_METHOD.get(old_cfg.get("regime")), method_options={})
    old_cfg["method_options"], new_cfg["method_options"] = _options(old_cfg), _options(new_cfg)
    found = changes({k: old_cfg.get(k) for k in new_cfg if k not in VOLATILE},
                    {k: v for k, v in new_cfg.items() if k not in VOLATILE})
    images = _image_changes(out, df)
    old_fp = recorded.get("fingerprint")
    if old_fp is None:  # a run from before fingerprints: the image ids are all that can be compared
        return found + images
    if images:  # the digests of the image set, its files and scores change with it: said once above
        implied = dict.fromkeys(("images", "image_files", "scores"))
        old_fp, fingerprint = {**old_fp, **implied}, {**fingerprint, **implied}
    found += images + changes(old_fp, fingerprint, labels=LABELS, opaque=OPAQUE)
    if old_fp.get("torch_threads") != fingerprint.get("torch_threads"):
        found.append(f"results depend on the thread count: pass --threads {old_fp.get('torch_threads')} to resume")
    return found
