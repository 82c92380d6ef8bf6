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
settings with the run still ``unfinished``. A folder made with another look (``style``: textured or
flat; a manifest from before styles is flat), ``exposure`` (none recorded: 0), camera ``tone``
(:func:`edd_sim.scene.surfaces.tone_version`; none recorded: 1), seed, size, robot,
number of raters or rater model (:mod:`edd_sim.labels.raters`; a manifest that names none is
of the rounded Gaussian raters before it) is refused, and so is resuming an unfinished
run with other domains or images per domain; a finished dataset may be extended (more
domains, more per domain: the same files as one run making all of them).

One scene's work (:mod:`edd_sim.data.scene_jobs`) runs in worker processes or as Ray tasks
(:mod:`edd_sim.data.ray_backend`).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from concurrent.futures import as_completed
from datetime import datetime, timezone
from pathlib import Path

from tqdm import tqdm

from edd_sim import __version__
from edd_sim.constants import ACTIONS
from edd_sim.guard import GuardError, check_robot, output_lock
from edd_sim.errors import EddSimError
from edd_sim.io import atomic_write, write_json
from edd_sim.scene.sampling import SamplingError, sample_scene, scene_seed
from edd_sim.scene.surfaces import DEFAULT_STYLE, STYLES, check_exposure, tone_version

from edd_sim.data.scene_jobs import (COLLECTION, N_RATERS, GenerateError, Job, image_name, is_complete, run_job,
                                     worker_pool)


# ---------------------------------------------------------------- the dataset
BACKENDS = ("local", "ray")  # ray: edd_sim.data.ray_backend (the [ray] extra); local never imports it


def check_request(domains: list[str], per_domain: int, *, seed: int, width: int, height: int, workers: int,
                  robot: str, scene_fn=None, backend: str = "local", address: str | None = None,
                  style: str = DEFAULT_STYLE, exposure: float = 0.0) -> dict:
    """Every input of :func:`generate`, checked before anything is written (GenerateError / SpecError); returns
    domain -> its spec (of the current spec search), which the scenes are then made from."""
    from edd_sim.scene.spec import get_spec

    if style not in STYLES:
        raise GenerateError(f"--style {style!r}: expected one of {', '.join(STYLES)}")
    try:
        check_exposure(exposure)
    except EddSimError as exc:
        raise GenerateError(str(exc)) from None

    if backend not in BACKENDS:
        raise GenerateError(f"--backend {backend!r}: expected {' or '.join(BACKENDS)}")
    if backend == "ray":  # Ray installed, the address reachable: before the manifest is written
        from edd_sim.data.cluster import check_address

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
    specs = {}
    for domain in domains:
        specs[domain] = spec = get_spec(domain)  # unknown domains and bad specs fail before any work
        if scene_fn is None:
            try:  # a spec can be valid and still leave no room for what it asks for
                sample_scene(spec, scene_seed(seed, domain, 0))
            except SamplingError as exc:
                raise GenerateError(f"{spec.path}: the spec is valid but its scenes cannot be sampled "
                                    f"({exc}); loosen it (room size, counts, placement)") from None
    return specs


def _settings(seed: int, width: int, height: int, robot: str, n_raters: int = N_RATERS,
              style: str = DEFAULT_STYLE, exposure: float = 0.0) -> dict:
    from edd_sim.labels.raters import version

    return {"seed": seed, "size": [width, height], "robot": robot, "n_raters": n_raters, "raters": version(),
            "style": style, "exposure": float(exposure), "tone": tone_version(style)}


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
    if previous:  # written before the exposure knob and the camera's tone: exposure 0, tone 1 (none)
        previous = {"exposure": 0.0, "tone": 1, **previous}
    from edd_sim.labels.raters import LEGACY_VERSION

    made_with = previous.get("raters", LEGACY_VERSION) if previous else None
    if made_with is not None and made_with != settings["raters"]:
        raise GenerateError(f"{manifest_path}: this dataset's labels come from rater model {made_with}, this edd-sim's "
                            f"from {settings['raters']}; finish or extend it with the edd-sim that made it, or use "
                            "another --out")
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
                    scene = json.loads(sidecar.read_text())
                    found, raters = scene.get("seed"), scene.get("raters", LEGACY_VERSION)
                except (OSError, json.JSONDecodeError, AttributeError):
                    found = raters = None
                if found != expected:
                    raise GenerateError(f"{sidecar}: this scene was not made with --seed {settings['seed']}; "
                                        "use another --out")
                if raters != settings["raters"]:
                    raise GenerateError(f"{sidecar}: this scene's labels come from rater model {raters}, this "
                                        f"edd-sim's from {settings['raters']}; use another --out")


def _check_specs(manifest_path: Path, previous: dict, specs: dict) -> dict:
    """What the manifest records of the specs (domain -> DomainSpec) the scenes are made from: file, content hash,
    fields. Refuses a domain whose spec fields changed since the folder's scenes of it were made (two specs mixed in
    one domain would go unnoticed otherwise)."""
    from edd_sim.scene.spec import changed_fields, spec_digest

    digests = {d: spec_digest(spec) for d, spec in specs.items()}
    for domain, digest in digests.items():
        old = previous.get("specs", {}).get(domain)
        changed = changed_fields(old.get("fields"), digest["fields"]) if old else []
        if changed:  # a comment or the file's layout may change: the fields decide
            raise GenerateError(f"{manifest_path}: the spec of {domain} changed since this dataset was made "
                                f"({digest['file']}: {', '.join(changed)}); undo the edit to resume, or use "
                                "another --out")
    return digests


def _run_jobs(todo: list[Job], workers: int, bar, backend: str = "local", address: str | None = None) -> None:
    if backend == "ray":
        from edd_sim.data.ray_backend import run_jobs

        return run_jobs(todo, workers, bar=bar, address=address)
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


def generate(domains: list[str], per_domain: int, *, seed: int, out: Path, width: int = 256, height: int = 144,
             workers: int = 1, robot: str = "Pepper", progress: bool = True, scene_fn: Callable | None = None, backend: str = "local",
             address: str | None = None, n_raters: int = N_RATERS, style: str = DEFAULT_STYLE,
             exposure: float = 0.0) -> Path:
    """Write (or complete) a rendered dataset in the real datasets' layout.

    Scenes already in ``out`` are kept, so calling it again after an interruption finishes the
    job; the dataset is the same whatever the number of workers or the backend.

    Args:
        domains: Domain ids of the current spec search, in order (:func:`edd_sim.scene.spec.resolve_domains`
            adds spec files to it); each scene's job carries its domain's spec, resolved here once.
        per_domain: Scenes per domain.
        seed: The dataset's base seed (each scene's seed derives from it, the domain and the index).
        out: The dataset root; the images go to ``out/<collection>/<robot>/Images``.
        width: Image width in pixels.
        height: Image height in pixels.
        workers: Processes rendering in parallel (local backend) or CPUs of a local Ray.
        robot: The robot's name in the layout (``Pepper``, ``NAO``, ...).
        progress: Show a progress bar.
        scene_fn: ``scene_fn(domain, index, scene_seed) -> (SceneConfig, DomainSpec)`` in place of
            sampling (shifted sets, counterfactual pairs); see :class:`Job`.
        backend: ``local`` (a process pool) or ``ray`` (Ray tasks, :mod:`edd_sim.data.ray_backend`).
        address: The Ray cluster to use with ``backend="ray"``; None starts a local Ray.
        n_raters: Simulated raters that answer for each image (:mod:`edd_sim.labels.raters`).
        style: The look: ``textured`` (the default) or ``flat``. The manifest records it and a
            folder of the other look is refused; labels do not depend on it.
        exposure: Stops brighter (> 0) or darker (< 0) than the look's own (-4 to 4); recorded and
            checked on resuming like ``style``; labels do not depend on it.

    Returns:
        The collection folder (``out/<collection>``).

    Raises:
        GenerateError: Bad input or a folder holding another dataset (before anything is written).
        SpecError: An unknown domain or a spec that does not parse.
        GuardError: Another process is writing into ``out``.
    """
    domains = list(domains)
    domain_specs = check_request(domains, per_domain, seed=seed, width=width, height=height, workers=workers,
                                 robot=robot, scene_fn=scene_fn, backend=backend, address=address,
                                 style=style, exposure=exposure)
    if isinstance(n_raters, bool) or not isinstance(n_raters, int) or n_raters < 1:
        raise GenerateError(f"--raters must be an integer of at least 1, got {n_raters!r}")
    with output_lock(out, "edd-sim generate"):
        collection = Path(out) / COLLECTION
        folder = collection / robot
        manifest_path = collection / "manifest.json"
        previous = _read_manifest(manifest_path)
        exposure = float(exposure)
        settings = _settings(seed, width, height, robot, n_raters, style, exposure)
        _check_resume(manifest_path, previous, folder, domains, per_domain, settings)
        specs = {**previous.get("specs", {}), **_check_specs(manifest_path, previous, domain_specs)}
        now = datetime.now(timezone.utc).isoformat(timespec="seconds")
        manifest = {"generator": f"edd-sim {__version__}", **settings, "domains": previous.get("domains", {}),
                    "specs": specs, "created": previous.get("created", now), "updated": now}
        write_json(manifest_path, {**manifest, "unfinished": {"domains": domains, "per_domain": per_domain}})
        names = {d: [image_name(d, i) for i in range(per_domain)] for d in domains}
        todo = [Job(d, i, seed, str(folder), robot, width, height, scene_fn, n_raters, style, exposure, domain_specs[d])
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
