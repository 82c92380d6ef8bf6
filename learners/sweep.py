"""``edd-sim sweep SPEC.yaml``: a grid of ``train`` runs as Ray Tune trials.

Each trial is :func:`learners.runner.run_experiment` on one :class:`RunConfig` (the library
function ``edd-sim train`` calls) into ``OUT/runs/<trial>``: a run folder exactly as ``train``
writes it, so ``table``, ``stress``, ``probe`` and ``view`` take it, and a trial interrupted
half-way resumes from its last completed domain like any run. Trials whose folder already
holds the finished run of the same settings are skipped. Ray does the scheduling: the CPUs
(and GPU fraction) of each trial are Tune's resource request, placement is Ray's, a trial
that fails is re-run up to ``max_failures`` times by Tune, and the other trials go on.

Before any trial starts: the spec is read (:mod:`learners.sweep_spec`), the data rendered
(``data: {generate: ...}``, as Ray tasks on the same cluster; one dataset per data seed, ``OUT/data-s<seed>``,
with ``generate: {seeds: [...]}`` or ``--data-seeds``) and every trial's inputs
checked as ``train`` checks them, so a bad value is one line naming the spec and the trial.
At the end ``OUT/trials.csv`` lists every trial's state, and ``OUT/results.md`` /
``results.csv`` hold the paper's table for every finished trial with the no-image floor and
the noise-free ceiling (:mod:`learners.sweep_report`).

``OUT`` must be a folder every Ray node can write (the local disk on one machine, a shared
filesystem on a cluster). Tune's own experiment state lives in ``OUT/.tune``.
"""

from __future__ import annotations

import dataclasses
import itertools
import os
import sys
from pathlib import Path

import yaml

from edd_sim.constants import PAPER_DOMAINS

from .sweep_report import headline
from .sweep_spec import Sweep, SweepError, Trial


def _trainable(config: dict, trials: dict) -> None:
    """One Tune trial: the ``train`` run of ``trials[config['name']]`` (runs in a Ray worker)."""
    from ray import tune

    from .protocol import RunConfig
    from .runner import run_experiment

    from edd_sim.scene.spec import using_specs

    payload = trials[config["name"]]
    out = Path(payload["out"])
    argv, sys.argv = sys.argv, ["edd-sim", "sweep", payload["spec"], f"(trial {config['name']})"]
    try:  # the run's config.yaml records the command that made it; domain ids are the driver's
        with using_specs(payload["specs"]):
            run_experiment(RunConfig.from_dict(payload["run"]), out, progress=False,
                           log=lambda line: tune.report({"log": str(line)[:200]}))
    finally:
        sys.argv = argv
    import ray

    tune.report({"log": "finished", "node": ray.get_runtime_context().get_node_id(), **headline(out)})


def finished(run: Path, cfg) -> bool:
    """``run`` holds the finished run of ``cfg`` (same settings; ``train`` itself checks the data on resume)."""
    if not (run / "metrics.json").exists() or not (run / "config.yaml").exists():
        return False
    try:
        recorded = yaml.safe_load((run / "config.yaml").read_text())["config"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return False
    return recorded == yaml.safe_load(yaml.safe_dump(cfg.to_dict(), sort_keys=False))


def prepare(sweep: Sweep, out: Path, *, ray, log=print, progress: bool = True) -> list[Trial]:
    """The data (rendered when the spec says so) and every trial checked; returns the trials with their
    absolute data path. SweepError on the first bad trial."""
    from edd_sim.data.generate import generate

    from edd_sim.errors import USER_ERRORS

    from .protocol import load_inputs
    from .runner import read_images_once

    data = sweep.data
    if sweep.generate is not None:
        gen = dict(sweep.generate)
        domains = list(gen.pop("domains", PAPER_DOMAINS))
        per_domain = gen.pop("per_domain", 20)
        width, height = gen.pop("size", (256, 144))
        seeds = gen.pop("seeds", None)  # one dataset per data seed, or one for the spec's seed
        folders = {s: out / f"data-s{s}" for s in seeds} if seeds else {gen.pop("seed", 0): out / "data"}
        workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        for seed, folder in folders.items():
            log(f"data: rendering {per_domain} scenes per domain of {', '.join(domains)} (seed {seed}) into {folder}")
            generate(domains, per_domain, seed=seed, out=folder, width=width, height=height, workers=workers,
                     progress=progress,
                     backend="ray", **gen)
        data = str(out / "data")
    data = str(Path(data).resolve())

    def inputs(t: Trial):  # a seed's own dataset and cache; a relative cache is the driver's (Tune runs a
        if t.seed is not None:  # trial in a working directory of its own)
            return {"data": str((out / f"data-s{t.seed}").resolve()), "cache": str((out / f"cache-s{t.seed}").resolve())}
        return {"data": data, "cache": str(Path(t.config.cache).resolve()) if t.config.cache else None}

    trials = [dataclasses.replace(t, config=dataclasses.replace(t.config, **inputs(t))) for t in sweep.trials]
    loaded = []
    for trial in trials:
        try:
            df, _, detections = load_inputs(trial.config)
        except USER_ERRORS as exc:
            raise SweepError(f"{sweep.path}: trial {trial.name}: {exc}") from None
        loaded.append((trial.config, df, detections))
    read_images_once(loaded)  # here, not in every trial that starts at once
    return trials


def schedule(trials: list[Trial]) -> list[Trial]:
    """The trials in the order Tune starts them: one of each group that shares views and trunk outputs, then the
    next of each, and so on. Trials that start together then build different cache files, and a trial that
    starts later finds its group's files written. Only the order changes (the results are keyed files)."""
    from .runner import shared_builds

    groups: dict[tuple, list[Trial]] = {}
    for trial in trials:
        groups.setdefault(shared_builds(trial.config), []).append(trial)
    return [t for batch in itertools.zip_longest(*groups.values()) for t in batch if t is not None]


def check_resources(sweep: Sweep, ray) -> None:
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    if not any(r.get("CPU", 0) >= sweep.cpu for r in nodes):
        raise SweepError(f"{sweep.path}: resources.cpu: {sweep.cpu:g} CPUs per trial, but no Ray node has that many "
                         f"(largest: {max((r.get('CPU', 0) for r in nodes), default=0):g})")
    if sweep.gpu and not any(r.get("GPU", 0) >= min(sweep.gpu, 1) for r in nodes):
        raise SweepError(f"{sweep.path}: resources.gpu: {sweep.gpu:g} GPU per trial, but the Ray cluster has no GPU "
                         "(set gpu: 0 to train on CPUs)")


def run_sweep(sweep: Sweep, out: str | Path, *, address: str | None = None, log=print, progress: bool = True) -> dict:
    """Run every trial of ``sweep`` not yet finished under ``out``; returns the summary of
    :func:`learners.sweep_report.summarise` (trials, failures, written files)."""
    from edd_sim.data.cluster import describe, session
    from edd_sim.guard import output_lock
    from edd_sim.scene.spec import current_search, using_specs

    from . import sweep_report

    out = Path(out).resolve()
    # the driver and the trials look domain ids up where the spec's data section did
    sweep = dataclasses.replace(sweep, specs=sweep.specs or current_search())
    with using_specs(sweep.specs):
        with output_lock(out, "edd-sim sweep"), session(address, num_cpus=os.cpu_count()) as ray:
            log(describe(ray))
            check_resources(sweep, ray)
            trials = prepare(sweep, out, ray=ray, log=log, progress=progress)
            runs = {t.name: out / "runs" / t.name for t in trials}
            skipped = [t.name for t in trials if finished(runs[t.name], t.config)]
            todo = [t for t in trials if t.name not in skipped]
            log(f"{len(trials)} trial(s): {len(skipped)} finished before, {len(todo)} to run "
                f"({sweep.cpu:g} CPU{f', {sweep.gpu:g} GPU' if sweep.gpu else ''} each)")
            results = _tune(sweep, out, todo, runs, progress) if todo else {}
        return sweep_report.summarise(sweep, out, trials=trials, runs=runs, skipped=skipped, results=results, log=log)


def _tune(sweep: Sweep, out: Path, todo: list[Trial], runs: dict, progress: bool) -> dict:
    """Run ``todo`` as Tune trials; name -> (metrics dict or None, error text or None)."""
    os.environ.setdefault("RAY_AIR_NEW_OUTPUT", "0")  # Tune's classic output, silent at verbose=0: ours is the table
    from ray import tune

    from .sweep_report import LiveTable, one_line, tune_callback

    payloads = {t.name: {"run": t.config.to_dict(), "out": str(runs[t.name]), "spec": str(sweep.path),
                         "specs": sweep.specs} for t in todo}
    trainable = tune.with_resources(tune.with_parameters(_trainable, trials=payloads),
                                    {"cpu": sweep.cpu, "gpu": sweep.gpu})
    table = LiveTable([t.name for t in todo], enabled=progress)
    tuner = tune.Tuner(
        trainable,
        param_space={"name": tune.grid_search([t.name for t in schedule(todo)])},
        # reuse_actors: a trial that ends hands its worker process (torch and the project imported, the spec
        # files' domains and the weights file checked) to the next trial instead of Ray starting a fresh one
        tune_config=tune.TuneConfig(trial_name_creator=lambda trial: trial.config["name"],
                                    trial_dirname_creator=lambda trial: trial.config["name"], reuse_actors=True),
        run_config=tune.RunConfig(name=sweep.name, storage_path=str(out / ".tune"), verbose=0, callbacks=[tune_callback(table)],
                                  failure_config=tune.FailureConfig(max_failures=sweep.max_failures)),
    )
    with table:
        grid = tuner.fit()
    results = {}
    for result in grid:
        name = result.config["name"]
        done = result.error is None and (runs[name] / "metrics.json").exists()
        results[name] = (headline(runs[name]) if done else None,
                         None if done else one_line(result.error) if result.error else "did not finish")
    return results
