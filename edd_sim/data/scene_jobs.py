"""One scene of a rendered dataset: sample, render, label, write (``Images/``, ``Masks/``, then the
``Scenes/`` sidecar, the scene's completion mark). Shared by :mod:`edd_sim.data.generate`'s local worker
processes and its Ray backend (:mod:`edd_sim.data.ray_backend`).

Workers are processes, each with its own SAPIEN renderer; they die with the parent
(also on ``kill -9``) and ignore Ctrl-C, which the parent handles.
"""

from __future__ import annotations

import os
import signal
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np

from edd_sim.constants import ACTIONS
from edd_sim.guard import die_with_parent
from edd_sim.io import atomic_write, encode_png, json_bytes
from edd_sim.scene.surfaces import DEFAULT_STYLE
from edd_sim.scene.sampling import SamplingError, sample_scene, scene_seed, stage_rng
from edd_sim.scene.spec import DomainSpec, SpecSearch, adopt_search, current_search
from edd_sim.errors import EddSimError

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
    n_raters: int = N_RATERS
    style: str = DEFAULT_STYLE  # the look (edd_sim.scene.surfaces.STYLES); not part of the SceneConfig or its labels
    exposure: float = 0.0  # stops brighter than the look's own (edd_sim.scene.surfaces.EXPOSURE_RANGE); ditto
    # The domain's spec, resolved by the process that made the job (workers look no domain up by name);
    # None: the spec of ``domain`` in the process that runs the job.
    spec: DomainSpec | None = None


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
def annotate(config, spec, *, seed: int, n_raters: int = N_RATERS) -> dict:
    """Features, norm scores, the label's exact expectation and simulated raters of one scene.

    ``norm_scores`` are the norm model's (the raters' latent scores, the domain's modifiers
    included); ``expected`` is the exact expectation of the label given the scene under the
    rater model (:func:`edd_sim.labels.raters.expected_label`): the noise-free ceiling."""
    from edd_sim.labels.features import scene_features, scene_terms
    from edd_sim.labels.norm_model import expected_scores
    from edd_sim.labels.raters import default_model

    raters = default_model()
    scores = expected_scores(config, spec)
    ratings = raters.rate(scores, stage_rng(seed, "raters"), n_raters=n_raters)
    return {
        "features": scene_features(config),
        "scene_terms": scene_terms(config),
        "norm_scores": dict(zip(ACTIONS, np.round(scores, 6).tolist())),
        "expected": dict(zip(ACTIONS, np.round(raters.expected(scores), 6).tolist())),
        "raters": raters.version,
        "ratings": [dict(zip(ACTIONS, r.tolist())) for r in ratings],
    }


_RENDERER = None


def init_worker(workers: int, parent: int | None = None, specs: SpecSearch | None = None) -> None:
    """Run in each worker before SAPIEN loads: die with the parent process (also on ``kill -9``)
    and share the cores among workers, since Mesa's software renderer (llvmpipe) otherwise
    starts one thread per core in every worker and they fight over the same cores.

    Given its ``parent``'s PID (as :func:`worker_pool` does, which stops the workers itself
    on Ctrl-C) the worker also leaves Ctrl-C to the parent, so that one line, not a
    traceback per worker, is printed. Given the parent's spec search (``specs``), the worker looks
    domain ids up as the parent does (a dataset of a user's domain loads in a training worker)."""
    die_with_parent(parent or os.getppid())
    if parent is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if specs is not None:
        adopt_search(specs)
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))


_SHARED: dict[int, ProcessPoolExecutor] = {}  # workers -> the pool of an open shared_pool block


@contextmanager
def worker_pool(workers: int):
    """A pool of ``workers`` spawned render processes that die with this one and leave Ctrl-C
    to it; on any exception in the block (Ctrl-C, a failed task) queued tasks are cancelled and
    the workers killed at once instead of finishing the queue. Inside a :func:`shared_pool` block of
    as many workers, that block's pool."""
    if workers in _SHARED:
        yield _SHARED[workers]
        return
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=init_worker,
                               initargs=(workers, os.getpid(), current_search()))
    try:
        yield pool
    except BaseException:
        processes = list((getattr(pool, "_processes", None) or {}).values())  # no public way before 3.14;
        pool.shutdown(wait=False, cancel_futures=True)  # and shutdown forgets them
        for process in processes:
            process.kill()
        raise
    pool.shutdown()


@contextmanager
def shared_pool(workers: int):
    """Within the block every :func:`worker_pool` of ``workers`` processes is one pool, started once: a
    process's start (imports, the SAPIEN renderer, its shaders) is the dearest part of a small render, which
    a probe's sets and pairs or a demo's steps would otherwise pay per generate call
    (``benchmarks/bench_demo_steps.py`` measures it). Its processes live, idle, until the block ends."""
    if workers <= 1 or workers in _SHARED:
        yield
        return
    with worker_pool(workers) as pool:
        _SHARED[workers] = pool
        try:
            yield
        finally:
            del _SHARED[workers]


def pool_size(scenes: int, workers: int) -> int:
    """The render processes worth using for ``scenes`` scenes given ``workers``: all of them where a
    :func:`shared_pool` of ``workers`` is open (they are started already) or there are at least 8 scenes
    per worker (a worker's start then pays off); else 1, this process."""
    return workers if workers in _SHARED or scenes >= 8 * workers else 1


def shared_renderer(width: int, height: int, *, style: str = DEFAULT_STYLE, exposure: float = 0.0):
    """This process's one :class:`edd_sim.scene.render.Renderer`, made again only when the size, style or
    exposure changes."""
    global _RENDERER
    wanted = (width, height, style, exposure)
    if _RENDERER is None or (_RENDERER.width, _RENDERER.height, _RENDERER.style, _RENDERER.exposure) != wanted:
        from edd_sim.scene.render import Renderer

        _RENDERER = Renderer(width, height, style=style, exposure=exposure)
    return _RENDERER


def run_job(job: Job) -> str:
    """Render, label and write one scene (in whichever process runs it)."""
    return write_scene(Path(job.folder), image_name(job.domain, job.index), scene_files(job))


def write_scene(folder: Path, name: str, files: dict[str, bytes]) -> str:
    """Write one scene's files atomically, the sidecar last: it marks the scene complete."""
    paths = _paths(folder, name)
    for kind in ("image", "mask", "scene"):
        atomic_write(paths[kind], files[kind])
    return name


def scene_files(job: Job) -> dict[str, bytes]:
    """Render and label one scene: the bytes of its image, mask and sidecar, as :func:`write_scene` writes
    them. Every backend calls this, in whichever process runs the scene (its renderer stays warm there)."""
    from edd_sim.scene.spec import get_spec

    seed = scene_seed(job.seed, job.domain, job.index)
    if job.scene_fn is None:
        spec = job.spec or get_spec(job.domain)
        try:
            config = sample_scene(spec, seed)
        except SamplingError as exc:
            raise GenerateError(f"{spec.path or job.domain}: scene {job.index} cannot be sampled ({exc}); "
                                "loosen the spec (room size, counts, placement)") from None
    else:
        config, spec = job.scene_fn(job.domain, job.index, seed)
    frame = shared_renderer(job.width, job.height, style=job.style, exposure=job.exposure).render(config)
    sidecar = {
        "image_id": f"{job.robot}_{image_name(job.domain, job.index)}",
        "seed": seed,
        "config": config.to_dict(),
        "image_size": list(frame.instances.shape),
        "instances": instance_table(frame),
        **annotate(config, spec, seed=seed, n_raters=job.n_raters),
    }
    return {"image": encode_png(frame.rgb), "mask": encode_png(frame.instances.astype(np.uint16)),
            "scene": json_bytes(sidecar)}


def instance_table(frame) -> dict[str, dict]:
    """The sidecar's instance table: id -> kind, agent index, visible pixels and, where visible, the tight
    box ``[x1, y1, x2, y2]`` (image pixels, x2 and y2 exclusive: the ground-truth Detections' boxes)."""
    from edd_sim.scene.frame import Detections, present_ids

    kinds = {k: v.kind for k, v in frame.table.items()}
    ids = present_ids(frame.instances, kinds)
    boxes = dict(zip(ids, Detections.from_instances(frame.instances, kinds, ids=ids).boxes.astype(int).tolist()))
    return {str(k): {"kind": v.kind, "agent": v.agent, "pixels": v.pixels, **({"box": boxes[k]} if k in boxes else {})}
            for k, v in frame.table.items()}


class GenerateError(EddSimError):
    """Bad generate input or a folder that holds another dataset; raised before any scene is rendered."""
