"""``edd-sim generate``: rendered, labelled datasets in the real datasets' layout.

One scene = one task: sample (seed from the dataset seed, domain and index), render,
compute the MannersDB features, score with the domain's norm model, simulate raters,
then write ``Images/``, ``Masks/`` and, last, ``Scenes/<Domain>_<ref>.json`` — the
sidecar is the scene's completion mark. Re-running on the same folder skips scenes
whose sidecar exists, so an interrupted run resumes. The annotation CSVs and the
manifest are rebuilt from the sidecars at the end, in a fixed order, so a resumed run
ends byte for byte like an uninterrupted one (the manifest's timestamps aside).

Before the first scene: every input is checked (domains, their specs sampled once,
the robot name, ``OUT`` writable), ``OUT`` is locked against a second writer
(:func:`edd_sim.guard.output_lock`) and ``Rendered/manifest.json`` records the
settings with the run still ``unfinished``. A folder made with another seed, size,
robot or look (``style``: textured or flat; a manifest from before styles is flat) is
refused, and so is resuming an unfinished run with other domains or images
per domain; a finished dataset may be extended (more domains, more per domain: the
same files as one run making all of them).

Workers are processes, each with its own SAPIEN renderer; they die with the parent
(also on ``kill -9``) and ignore Ctrl-C, which the parent handles.
"""

from __future__ import annotations

import csv
import io
import json
import os
import signal
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime, timezone
from multiprocessing import get_context
from pathlib import Path
from typing import Callable

import numpy as np
from tqdm import tqdm

from . import __version__
from .constants import ACTIONS
from .guard import GuardError, check_robot, die_with_parent, output_lock
from .io import atomic_write, encode_png, json_bytes, write_json
from .sampling import SamplingError, sample_scene, scene_seed, stage_rng
from .surfaces import DEFAULT_STYLE, STYLES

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
    style: str = DEFAULT_STYLE  # the look (edd_sim.surfaces.STYLES); not part of the SceneConfig or its labels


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


def init_worker(workers: int, parent: int | None = None) -> None:
    """Run in each worker before SAPIEN loads: die with the parent process (also on ``kill -9``)
    and share the cores among workers, since Mesa's software renderer (llvmpipe) otherwise
    starts one thread per core in every worker and they fight over the same cores.

    Given its ``parent``'s PID (as :func:`worker_pool` does, which stops the workers itself
    on Ctrl-C) the worker also leaves Ctrl-C to the parent, so that one line, not a
    traceback per worker, is printed."""
    die_with_parent(parent or os.getppid())
    if parent is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("LP_NUM_THREADS", str(max(1, (os.cpu_count() or 1) // workers)))


@contextmanager
def worker_pool(workers: int):
    """A pool of ``workers`` spawned render processes that die with this one and leave Ctrl-C
    to it; on any exception in the block (Ctrl-C, a failed task) queued tasks are cancelled and
    the workers killed at once instead of finishing the queue."""
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=init_worker,
                               initargs=(workers, os.getpid()))
    try:
        yield pool
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        for process in list((getattr(pool, "_processes", None) or {}).values()):  # no public way before 3.14
            process.kill()
        raise
    pool.shutdown()


def _renderer(width: int, height: int, style: str = DEFAULT_STYLE):
    global _RENDERER
    if _RENDERER is None or (_RENDERER.width, _RENDERER.height, _RENDERER.style) != (width, height, style):
        from .render import Renderer

        _RENDERER = Renderer(width, height, style=style)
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
    from .spec import get_spec

    seed = scene_seed(job.seed, job.domain, job.index)
    if job.scene_fn is None:
        spec = get_spec(job.domain)
        try:
            config = sample_scene(spec, seed)
        except SamplingError as exc:
            raise GenerateError(f"{spec_file(job.domain)}: scene {job.index} cannot be sampled ({exc}); "
                                "loosen the spec (room size, counts, placement)") from None
    else:
        config, spec = job.scene_fn(job.domain, job.index, seed)
    frame = _renderer(job.width, job.height, job.style).render(config)
    sidecar = {
        "image_id": f"{job.robot}_{image_name(job.domain, job.index)}",
        "seed": seed,
        "config": config.to_dict(),
        "image_size": list(frame.instances.shape),
        "instances": instance_table(frame),
        **annotate(config, spec, seed),
    }
    return {"image": encode_png(frame.rgb), "mask": encode_png(frame.instances.astype(np.uint16)),
            "scene": json_bytes(sidecar)}


def instance_table(frame) -> dict[str, dict]:
    """The sidecar's instance table: id -> kind, agent index, visible pixels and, where visible, the tight
    box ``[x1, y1, x2, y2]`` (image pixels, x2 and y2 exclusive: the ground-truth Detections' boxes)."""
    from .frame import Detections, present_ids

    kinds = {k: v.kind for k, v in frame.table.items()}
    ids = present_ids(frame.instances, kinds)
    boxes = dict(zip(ids, Detections.from_instances(frame.instances, kinds, ids=ids).boxes.astype(int).tolist()))
    return {str(k): {"kind": v.kind, "agent": v.agent, "pixels": v.pixels, **({"box": boxes[k]} if k in boxes else {})}
            for k, v in frame.table.items()}


# ---------------------------------------------------------------- the dataset
class GenerateError(ValueError):
    """Bad generate input or a folder that holds another dataset; raised before any scene is rendered."""


def spec_file(domain: str):
    from .spec import spec_files

    return spec_files().get(domain, domain)


BACKENDS = ("local", "ray")  # ray: edd_sim.distributed (the [ray] extra); local never imports it


def check_request(domains: list[str], per_domain: int, seed: int, width: int, height: int, workers: int,
                  robot: str, scene_fn=None, backend: str = "local", address: str | None = None,
                  style: str = DEFAULT_STYLE) -> None:
    """Every input of :func:`generate`, checked before anything is written (GenerateError / SpecError)."""
    from .spec import get_spec

    if style not in STYLES:
        raise GenerateError(f"--style {style!r}: expected one of {', '.join(STYLES)}")

    if backend not in BACKENDS:
        raise GenerateError(f"--backend {backend!r}: expected {' or '.join(BACKENDS)}")
    if backend == "ray":  # Ray installed, the address reachable: before the manifest is written
        from .distributed.cluster import check_address

        check_address(address)
    elif address is not None:
        raise GenerateError("--address needs --backend ray")
    if not domains:
        raise GenerateError("--domains: no domain given")
    repeated = sorted({d for d in domains if domains.count(d) > 1})
    if repeated:
        raise GenerateError(f"--domains: {', '.join(repeated)} given twice")
    for name, value, low in (("--per-domain", per_domain, 1), ("--workers", workers, 1)):
        if not isinstance(value, int) or value < low:
            raise GenerateError(f"{name} must be an integer of at least {low}, got {value!r}")
    if not (16 <= width <= 3840 and 16 <= height <= 2160):
        raise GenerateError(f"size {width}x{height}: width must be 16-3840 and height 16-2160 pixels")
    try:
        check_robot(robot)
    except GuardError as exc:
        raise GenerateError(str(exc)) from None
    for domain in domains:
        spec = get_spec(domain)  # unknown domains and bad specs fail before any work
        if scene_fn is None:
            try:  # a spec can be valid and still leave no room for what it asks for
                sample_scene(spec, scene_seed(seed, domain, 0))
            except SamplingError as exc:
                raise GenerateError(f"{spec_file(domain)}: the spec is valid but its scenes cannot be sampled "
                                    f"({exc}); loosen it (room size, counts, placement)") from None


def _settings(seed: int, width: int, height: int, robot: str, style: str = DEFAULT_STYLE) -> dict:
    return {"seed": seed, "size": [width, height], "robot": robot, "n_raters": N_RATERS, "style": style}


def _read_manifest(path: Path) -> dict:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise GenerateError(f"{path}: unreadable ({exc}); this folder's settings are unknown: use another --out") \
            from None
    if not isinstance(data, dict):
        raise GenerateError(f"{path}: not a dataset manifest; use another --out")
    return data


def _check_resume(manifest_path: Path, previous: dict, folder: Path, domains: list[str], per_domain: int,
                  settings: dict) -> None:
    """Refuse to add scenes of other settings to what ``folder`` holds."""
    if previous and "style" not in previous:  # written before there were styles: the flat look
        previous = {**previous, "style": "flat"}
    for key, value in settings.items():
        if previous and key in previous and previous[key] != value:
            raise GenerateError(f"{manifest_path}: this dataset was made with {key}={previous[key]!r}, not "
                                f"{value!r}; use another --out or the same settings to resume it")
    unfinished = previous.get("unfinished")
    if unfinished and (unfinished["domains"] != domains or unfinished["per_domain"] != per_domain):
        raise GenerateError(f"{manifest_path}: an unfinished run of --domains {','.join(unfinished['domains'])} "
                            f"--per-domain {unfinished['per_domain']} is in this folder; run it again with those "
                            "settings to finish it first, or use another --out")
    if not previous:  # a folder from before manifests were written first: check one scene's seed
        for domain in domains:
            for sidecar in sorted((folder / "Scenes").glob(f"{domain}_*.json"))[:1]:
                index = sidecar.stem[len(domain) + 1:]
                expected = scene_seed(settings["seed"], domain, int(index)) if index.isdigit() else None
                try:
                    found = json.loads(sidecar.read_text()).get("seed")
                except (OSError, json.JSONDecodeError):
                    found = None
                if found != expected:
                    raise GenerateError(f"{sidecar}: this scene was not made with --seed {settings['seed']}; "
                                        "use another --out")


def _run_jobs(todo: list[Job], workers: int, bar, backend: str = "local", address: str | None = None) -> None:
    if backend == "ray":
        from .distributed.generate import run_jobs

        return run_jobs(todo, workers, bar, address)
    if workers <= 1:
        for job in todo:
            run_job(job)
            bar.update()
        return
    with worker_pool(workers) as pool:
        for future in as_completed([pool.submit(run_job, job) for job in todo]):
            future.result()
            bar.update()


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
             workers: int = 1, robot: str = "Pepper", progress: bool = True, scene_fn=None, backend: str = "local",
             address: str | None = None, style: str = DEFAULT_STYLE) -> Path:
    """Write (or complete) a rendered dataset; returns the collection folder.

    ``style`` is the look (``textured``, the default, or ``flat``: the frames of edd-sim before
    textures, so that an old dataset can be made again); the manifest records it and a folder
    of the other look is refused. Labels do not depend on it.

    ``backend="ray"`` runs the scenes as Ray tasks (:mod:`edd_sim.distributed.generate`) on the cluster at
    ``address`` or, without one, on a local Ray of ``workers`` CPUs; the dataset is the same byte for byte.

    ``scene_fn(domain, index, scene_seed) -> (SceneConfig, DomainSpec)`` replaces sampling
    (shifted sets, counterfactual pairs); see :class:`Job`. Bad input, a folder of
    another dataset and a folder another process is writing raise GenerateError /
    SpecError / GuardError before anything is written."""
    domains = list(domains)
    check_request(domains, per_domain, seed, width, height, workers, robot, scene_fn, backend, address, style)
    with output_lock(out, "edd-sim generate"):
        collection = Path(out) / COLLECTION
        folder = collection / robot
        manifest_path = collection / "manifest.json"
        previous = _read_manifest(manifest_path)
        settings = _settings(seed, width, height, robot, style)
        _check_resume(manifest_path, previous, folder, domains, per_domain, settings)
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        manifest = {"generator": f"edd-sim {__version__}", **settings, "domains": previous.get("domains", {}),
                    "created": previous.get("created", now), "updated": now}
        write_json(manifest_path, {**manifest, "unfinished": {"domains": domains, "per_domain": per_domain}})
        names = {d: [image_name(d, i) for i in range(per_domain)] for d in domains}
        todo = [Job(d, i, seed, str(folder), robot, width, height, scene_fn, style)
                for d in domains for i in range(per_domain) if not is_complete(folder, image_name(d, i))]
        bar = tqdm(total=len(todo), desc="generate", unit="scene", disable=not progress)
        _run_jobs(todo, workers, bar, backend, address)
        bar.close()
        for domain in domains:
            atomic_write(folder / "Annotations" / f"{domain}.csv", _annotation_csv(folder, domain, names[domain]))
        manifest["domains"] = {**manifest["domains"], **{d: per_domain for d in domains}}
        manifest["updated"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        write_json(manifest_path, manifest)
    return collection
