"""``edd-sim generate``: rendered, labelled datasets in the real datasets' layout.

One scene = one task: sample (seed from the dataset seed, domain and index), render,
compute the MannersDB features, score with the domain's norm model, simulate raters,
then write ``Images/``, ``Masks/`` and, last, ``Scenes/<Domain>_<ref>.json`` — the
sidecar is the scene's completion mark. Re-running on the same folder skips scenes
whose sidecar exists, so an interrupted run resumes. The annotation CSVs and the
manifest are rebuilt from the sidecars at the end, in a fixed order, so a resumed run
ends byte for byte like an uninterrupted one (the manifest's timestamps aside).

Workers are processes, each with its own SAPIEN renderer.
"""

from __future__ import annotations

import csv
import io
import json
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import datetime, timezone
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from . import __version__
from .constants import ACTIONS
from .io import atomic_write, encode_png, write_json
from .sampling import sample_scene, scene_seed, stage_rng

COLLECTION = "Rendered"
N_RATERS = 3


@dataclass(frozen=True)
class Job:
    domain: str
    index: int
    seed: int  # the dataset seed
    folder: str  # ROOT/<COLLECTION>/<Robot>
    robot: str
    width: int
    height: int
    # (domain, index, scene seed) -> (SceneConfig, DomainSpec that labels it); None samples the domain's spec.
    # Module-level functions (or partials of them) so that worker processes can unpickle it.
    scene_fn: Callable[[str, int, int], tuple] | None = None


def image_name(domain: str, index: int) -> str:
    return f"{domain}_{index}"


def _paths(folder: Path, name: str) -> dict[str, Path]:
    return {
        "image": folder / "Images" / f"{name}.png",
        "mask": folder / "Masks" / f"{name}.png",
        "scene": folder / "Scenes" / f"{name}.json",
    }


def is_complete(folder: Path, name: str) -> bool:
    return all(p.exists() for p in _paths(folder, name).values())


# ---------------------------------------------------------------- one scene
def annotate(config, spec, seed: int) -> dict:
    """Features, expected scores and simulated raters of one scene."""
    from .features import scene_features, scene_terms
    from .norm_model import expected_scores
    from .raters import rate

    expected = expected_scores(config, spec)
    ratings = rate(expected, stage_rng(seed, "raters"), n_raters=N_RATERS)
    return {
        "features": scene_features(config),
        "scene_terms": scene_terms(config),
        "expected": dict(zip(ACTIONS, np.round(expected, 6).tolist())),
        "ratings": [dict(zip(ACTIONS, r.tolist())) for r in ratings],
    }


_RENDERER = None


def init_worker(workers: int) -> None:
    """Run in each worker before SAPIEN loads: share the cores among workers, since
    Mesa's software renderer (llvmpipe) otherwise starts one thread per core in every
    worker and they fight over the same cores."""
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))


def _renderer(width: int, height: int):
    global _RENDERER
    if _RENDERER is None or (_RENDERER.width, _RENDERER.height) != (width, height):
        from .render import Renderer

        _RENDERER = Renderer(width, height)
    return _RENDERER


def run_job(job: Job) -> str:
    """Render, label and write one scene (in whichever process runs it)."""
    from .spec import get_spec

    seed = scene_seed(job.seed, job.domain, job.index)
    if job.scene_fn is None:
        spec = get_spec(job.domain)
        config = sample_scene(spec, seed)
    else:
        config, spec = job.scene_fn(job.domain, job.index, seed)
    frame = _renderer(job.width, job.height).render(config)
    name = image_name(job.domain, job.index)
    paths = _paths(Path(job.folder), name)
    atomic_write(paths["image"], encode_png(frame.rgb))
    atomic_write(paths["mask"], encode_png(frame.instances.astype(np.uint16)))
    sidecar = {
        "image_id": f"{job.robot}_{name}",
        "seed": seed,
        "config": config.to_dict(),
        "instances": {str(k): {"kind": v.kind, "agent": v.agent, "pixels": v.pixels} for k, v in frame.table.items()},
        **annotate(config, spec, seed),
    }
    write_json(paths["scene"], sidecar)  # last: marks the scene complete
    return name


# ---------------------------------------------------------------- the dataset
def _annotation_csv(folder: Path, domain: str, names: list[str]) -> bytes:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["IMAGE_ID", *ACTIONS, "Rater", "Reason"])
    for name in names:
        sidecar = json.loads((folder / "Scenes" / f"{name}.json").read_text())
        for r, rating in enumerate(sidecar["ratings"]):
            writer.writerow([sidecar["image_id"], *(rating[a] for a in ACTIONS), f"sim-{r}", "simulated rater (norm model)"])
    return out.getvalue().encode()


def generate(domains: list[str], per_domain: int, seed: int, out: Path, width: int = 256, height: int = 144,
             workers: int = 1, robot: str = "Pepper", progress: bool = True, scene_fn=None) -> Path:
    """Write (or complete) a rendered dataset; returns the collection folder.

    ``scene_fn(domain, index, scene_seed) -> (SceneConfig, DomainSpec)`` replaces sampling
    (shifted sets, counterfactual pairs); see :class:`Job`."""
    from .spec import get_spec

    for domain in domains:
        get_spec(domain)  # unknown domains and bad specs fail before any work
    if per_domain < 1:
        raise ValueError(f"--per-domain must be at least 1, got {per_domain}")
    collection = Path(out) / COLLECTION
    folder = collection / robot
    manifest_path = collection / "manifest.json"
    previous = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    for key, value in (("seed", seed), ("size", [width, height]), ("robot", robot)):
        if previous and previous.get(key) != value:
            raise ValueError(f"{manifest_path}: this dataset was made with {key}={previous.get(key)!r}, not {value!r}; "
                             "use another --out or the same settings to resume it")
    names = {d: [image_name(d, i) for i in range(per_domain)] for d in domains}
    todo = [Job(d, i, seed, str(folder), robot, width, height, scene_fn)
            for d in domains for i in range(per_domain) if not is_complete(folder, image_name(d, i))]
    bar = tqdm(total=len(todo), desc="generate", unit="scene", disable=not progress)
    if workers <= 1:
        for job in todo:
            run_job(job)
            bar.update()
    else:
        with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=init_worker,
                                 initargs=(workers,)) as pool:
            for future in as_completed([pool.submit(run_job, job) for job in todo]):
                future.result()
                bar.update()
    bar.close()
    for domain in domains:
        atomic_write(folder / "Annotations" / f"{domain}.csv", _annotation_csv(folder, domain, names[domain]))
    domains_done = {**previous.get("domains", {}), **{d: per_domain for d in domains}}
    write_json(manifest_path, {
        "generator": f"edd-sim {__version__}",
        "robot": robot,
        "domains": domains_done,
        "seed": seed,
        "size": [width, height],
        "n_raters": N_RATERS,
        "created": previous.get("created", datetime.now(timezone.utc).isoformat(timespec="seconds")),
        "updated": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    })
    return collection
