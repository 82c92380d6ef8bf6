"""``edd-sim probe RUN``: probe a trained run on rendered shifts.

What a probe computes, each from plain tables so that every number can be recomputed:

1. **Shift metrics.** The requested shifts (:mod:`edd_sim.probe.shifts`) are rendered at the
   requested severities, ``per_shift`` scenes per domain, with the probe seed; the unshifted
   baseline is the same domains rendered with the same seed (shifted image ``<Domain>_<i>``
   pairs with baseline image ``<Domain>_<i>``). Every fold's final model (``folds="all"``,
   the default; ``folds="last"`` keeps only the last fold, 1/k of the cost) predicts every
   image. RMSE / PCC / CCC (:func:`learners.metrics.domain_scores`, the run's PCC/CCC mode)
   are computed per fold and domain; ``overall`` is the mean over domains; tables give the
   mean and SD over folds and the change vs the baseline (per fold, then averaged).
2. **Counterfactual consistency.** Environment-swap and social-swap pairs
   (:mod:`edd_sim.probe.counterfactual`) are rendered; for each pair and action the model's
   predicted change ``pred(b) - pred(a)`` is compared with the norm model's true change.
   :func:`consistency` is the Pearson correlation over (pairs x actions), per pair kind and
   per action, per fold (mean and SD over folds). A predictor whose change has no variance
   (a constant model) scores 0 by definition: it carries no information about the change.
3. **Branch attribution** (dual-branch runs). For each image, the mean over actions of
   ``|pred - pred'|`` on the 1-5 scale, where ``pred'`` replaces one branch's post-LayerNorm
   1280-d features by that branch's mean over the fold's training images (``splits.csv``
   part ``train``, the run's own views and decoy pools). Reported per branch (social,
   environment) per set and domain. When the run's training data cannot be read any more
   the mean is taken over the probe's unshifted baseline instead (``mean_source`` says so).
4. **Sim-to-real gap** per domain: the run's own test metrics (``predictions.csv``, each
   fold's last step) beside the rendered baseline's metrics of the same domain and fold
   models; ``gap = rendered - test``. Labelled ``sim-to-real`` for runs trained on real data
   (no ``Scenes/`` sidecars) and ``rendered-vs-rendered`` for runs trained on rendered data
   (then it compares the training data's test split with freshly rendered scenes of another
   seed: a check of the probe itself, ~0 up to sampling noise).

Rendered sets are cached under ``OUT/render/<key>/`` (key: seed, size, robot, domains) and
reused when present (rendering resumes). ``data_dir`` reads sets rendered elsewhere: every
dataset root below it whose collection holds ``shift.json`` (written by
:func:`edd_sim.probe.shifts.render_shifted`) is a shifted set, an unshifted rendered collection of
the same seed is the baseline (rendered when absent), and a folder with ``pairs.json``
(:func:`edd_sim.probe.counterfactual.render_pairs`) gives the pairs.

The network's parts live in :mod:`edd_sim.probe.model`, the sets (``--shifts``, rendering,
finding, pairs) in :mod:`edd_sim.probe.sets`, the measures in :mod:`edd_sim.probe.metrics`.
The report (:mod:`edd_sim.probe.report`) is a folder: ``summary.md`` with tables and PNGs,
the CSVs, ``probe.json`` and ``probe.rrd``.
"""


from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Optional, Sequence

import numpy as np
import typer

from edd_sim.constants import ACTIONS

from edd_sim.probe.metrics import (  # noqa: F401  (re-exported: the probe's measures live in probe_metrics)
    BASELINE, BRANCHES, METRIC_NAMES, PAIR_KINDS, PRED, TRUE, attribution_table, consistency,
    consistency_by_action, consistency_table, fold_domain_scores, pair_changes, shift_metrics, sim_to_real)
from edd_sim.probe.model import feature_means, predict_and_attribute
from edd_sim.probe.sets import (ProbeError, ProbeSet, find_sets, load_set_table, pair_sets, parse_shift_list, read_pairs,
                         render_key, render_sets)

if TYPE_CHECKING:
    import pandas as pd


# ---------------------------------------------------------------- the run
@dataclass
class ProbeRun:
    """A finished run's final models and what probing needs from it."""

    path: Path
    cfg: object  # learners.protocol.RunConfig
    order: list[str]
    folds: list[int]
    models: dict = field(default_factory=dict)  # fold -> model (eval mode, on device)
    states: dict = field(default_factory=dict)  # fold -> checkpoint state (step, history)
    pools: dict = field(default_factory=dict)  # fold -> {domain: boxes}
    device: object = "cpu"
    dual: bool = False
    means: dict = field(default_factory=dict)  # fold -> [branch mean features]
    mean_source: str = ""
    train_rendered: bool | None = None  # was the training data rendered (Scenes sidecars)?
    train_seed: int | None = None  # the training data's manifest seed (rendered data)
    notes: list[str] = field(default_factory=list)


def _manifest_seed(data: Path) -> int | None:
    for path in [data / "manifest.json", *sorted(data.glob("*/manifest.json"))]:
        try:
            return int(json.loads(path.read_text())["seed"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def load_probe_run(run: str | Path, folds: str = "all", device: str | None = None) -> ProbeRun:
    """Load each fold's final model (``folds="all"``) or only the last fold's (``"last"``)."""
    from learners.evaluation import load_fold_model, run_order
    from learners.protocol import ProtocolError, load_config, load_pools

    from edd_sim.devices import device as torch_device
    from edd_sim.views.decomposition import STRATEGIES

    run = Path(run)
    try:
        cfg = load_config(run)
        order = run_order(run)
    except (ProtocolError, OSError, KeyError) as exc:
        raise ProbeError(str(exc)) from None
    if folds not in ("all", "last"):
        raise ProbeError(f"folds must be 'all' or 'last', got {folds!r}")
    ks = list(range(cfg.folds)) if folds == "all" else [cfg.folds - 1]
    dev = torch_device(device or cfg.device)
    out = ProbeRun(run, cfg, order, ks, device=dev)
    uses_pool = STRATEGIES.get(cfg.strategy).uses_pool
    for k in ks:
        try:
            model, state = load_fold_model(run, k, cfg=cfg, device=dev)
        except ProtocolError as exc:
            raise ProbeError(str(exc)) from None
        model.eval()
        out.models[k], out.states[k] = model, state
        if uses_pool:
            path = run / "folds" / f"fold{k}" / "pools.npz"
            out.pools[k] = load_pools(path) if path.is_file() else {}
    out.dual = cfg.arch == "dual"
    data = Path(cfg.data)
    out.train_seed = _manifest_seed(data) if data.is_dir() else None
    return out


def _training_means(pr: ProbeRun, workers: int, log) -> bool:
    """Fill ``pr.means`` from each fold's training images; False when the training data is unreadable."""
    import pandas as pd

    from learners.protocol import ProtocolError, load_inputs, seed_of

    from edd_sim.data.dataset import DatasetError
    from edd_sim.views.decomposition import DecompositionError, dataset_key, decompose, STRATEGIES, prepare_cached

    cfg = pr.cfg
    try:
        df, _, detections = load_inputs(cfg)
    except (ProtocolError, DatasetError, DecompositionError, OSError) as exc:
        pr.notes.append(f"training data {cfg.data} not readable ({exc}); branch means over the probe baseline")
        return False
    pr.train_rendered = bool(df["scene_path"].notna().any())
    det_id = f"{Path(cfg.detections).resolve()}:{os.stat(cfg.detections).st_mtime_ns}" if cfg.detections else "gt"
    cache = Path(cfg.cache) if cfg.cache else pr.path / "cache"
    splits = pd.read_csv(pr.path / "splits.csv")
    if not pr.dual:
        return True
    log(f"  branch means over the training images ({len(df)} images in {cfg.data})")
    prepared = prepare_cached(df, cache, detections=detections, detections_id=det_id, size=tuple(cfg.size),
                              workers=workers)
    position = {i: n for n, i in enumerate(df["image_id"])}
    uses_pool = STRATEGIES.get(cfg.strategy).uses_pool
    for k in pr.folds:
        ids = splits[(splits["fold"] == k) & (splits["part"] == "train")]["image_id"]
        idx = np.array(sorted(position[i] for i in ids if i in position), int)
        if not len(idx):
            pr.notes.append(f"fold {k}: no training images found in splits.csv")
            return False
        pools = pr.pools.get(k) if uses_pool else None
        pr.means[k] = _stored_means(pr, k, prepared, pools, dataset_key(df, det_id, tuple(cfg.size)), idx)
        if pr.means[k] is None:  # the whole network on each training image's views
            views = decompose(prepared, cfg.strategy, pools=pools, m=cfg.decoys, seed=seed_of(cfg.seed, "decoys"),
                              indices=idx)
            pr.means[k] = feature_means(pr.models[k], views, device=pr.device, amp=cfg.amp)
    pr.mean_source = "training images of each fold (splits.csv part train)"
    return True


def _stored_means(pr: ProbeRun, k: int, prepared, pools, key: str, idx) -> list | None:
    """Each branch's mean feature over the training images ``idx`` of fold ``k`` from the views and trunk outputs
    the run stored in its cache (runs with every block frozen: their trunk outputs are pooled features), or None
    where the cache does not hold those of these views and weights. The same numbers as :func:`feature_means` on
    the views up to float rounding, without the network's forward pass over every training image."""
    import torch

    from learners.frozen import BLOCKS, Tail, stored_trunk_outputs
    from learners.protocol import seed_of
    from learners.runner import views_file

    from edd_sim.io import stored_npy
    from edd_sim.views.decomposition import views_key

    cfg, model = pr.cfg, pr.models[k]
    if cfg.freeze_blocks != BLOCKS or not cfg.cache or pr.device.type != "cpu":
        return None
    key = views_key(prepared, cfg.strategy, pools=pools, m=cfg.decoys, seed=seed_of(cfg.seed, "decoys"), key=key)
    views = stored_npy(views_file(cfg, k, Path(cfg.cache)), key, mmap_mode="r")
    trunk = None if views is None else stored_trunk_outputs(model, BLOCKS, device=pr.device, cache=cfg.cache,
                                                            views=views,
                                                            threads=cfg.threads or None)
    if trunk is None:
        return None
    x = torch.from_numpy(np.ascontiguousarray(trunk[idx]))
    with torch.no_grad():
        return [f.mean(0) for f in Tail(model, BLOCKS).features(x)]


def _baseline_means(pr: ProbeRun, prepared, pools_for) -> None:
    from learners.protocol import seed_of

    from edd_sim.views.decomposition import decompose

    for k in pr.folds:
        views = decompose(prepared, pr.cfg.strategy, pools=pools_for(k), m=pr.cfg.decoys,
                          seed=seed_of(pr.cfg.seed, "decoys"))
        pr.means[k] = feature_means(pr.models[k], views, device=pr.device, amp=pr.cfg.amp)
    pr.mean_source = "the probe's unshifted baseline (training data not readable)"


# ---------------------------------------------------------------- predicting a set
def _set_pools(pr: ProbeRun, prepared):
    """fold -> decoy pools: the run's fold pools for its domains, the set's own boxes for others."""
    from edd_sim.views.decomposition import box_pools, STRATEGIES

    if not STRATEGIES.get(pr.cfg.strategy).uses_pool:
        return lambda k: None
    own = box_pools(prepared, np.arange(len(prepared)))

    def pools_for(k: int) -> dict:
        pools = dict(own)
        pools.update(pr.pools.get(k, {}))
        return pools

    return pools_for


def predict_set(pr: ProbeRun, ps: ProbeSet, *, cache: Path, workers: int = 2, attribute: bool = True,
                prepared=None) -> pd.DataFrame:
    """Rows: set, shift, kind, severity, fold, step, image_id, domain, pred:* , true:* (1-5) and, for
    dual-branch runs with branch means, ``delta:<branch>`` (attribution, 1-5 scale)."""
    import pandas as pd

    from learners.protocol import seed_of

    from edd_sim.views.decomposition import decompose, prepare_cached

    df = ps.table
    cfg = pr.cfg
    prepared = prepared if prepared is not None else prepare_cached(df, cache, detections=None, detections_id="gt",
                                                                    size=tuple(cfg.size), workers=workers)
    pools_for = _set_pools(pr, prepared)
    frames = []
    for k in pr.folds:
        views = decompose(prepared, cfg.strategy, pools=pools_for(k), m=cfg.decoys, seed=seed_of(cfg.seed, "decoys"))
        means = pr.means.get(k) if attribute and pr.dual else None
        pred, delta = predict_and_attribute(pr.models[k], views, means=means, device=pr.device, amp=cfg.amp)
        frame = pd.DataFrame({"set": ps.name, "shift": ps.shift, "kind": ps.kind, "severity": ps.severity, "fold": k,
                              "step": pr.states[k]["step"], "image_id": df["image_id"].to_numpy(),
                              "domain": df["domain"].to_numpy()})
        frame = pd.concat([frame, pd.DataFrame(1 + 4 * pred, columns=PRED),
                           pd.DataFrame(df[list(ACTIONS)].to_numpy(float), columns=TRUE)], axis=1)
        if delta is not None:
            for j, b in enumerate(BRANCHES):
                frame[f"delta:{b}"] = delta[:, j]
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------- the probe
def probe_run(run: str | Path, *, shifts: str | Sequence[str] | Sequence[tuple[str, int]] | None = None,
              per_shift: int = 8, seed: int | None = None, out: str | Path | None = None, pairs: int = 4,
              domains: Sequence[str] | None = None, data_dir: str | Path | None = None, size: tuple[int, int] = (144, 256),
              workers: int = 1, threads: int = 0, folds: str = "all", device: str | None = None,
              rrd: bool = True, rrd_images: int = 2, progress: bool = True, log: Callable[[str], None] = print
              ) -> dict[str, Path]:
    """Probe a finished run on rendered shifts and counterfactual pairs.

    An unshifted baseline and each (shift, severity) set are rendered and predicted by the
    run's final models; the report compares each set with the baseline.

    Args:
        run: A finished run folder (``edd-sim train``).
        shifts: ``"dim:3,camera-low:1,3"``, or a list of such strings or of (name, severity)
            tuples (``edd-sim shifts`` lists the names).
        per_shift: Scenes per domain in each set and in the baseline.
        seed: The probe's scene seed (None: the training data's manifest seed + 1 for rendered
            runs, 1 otherwise, so that the baseline is not the training scenes).
        out: The output folder (None: ``RUN/probe``).
        pairs: Counterfactual pairs per kind (0: none; with ``data_dir``, a ``pairs.json`` found
            there is used instead of rendering).
        domains: The domains to render (None: those of the run's order that have a spec).
        data_dir: Read sets rendered earlier (``edd-sim generate`` of shifted sets) instead of
            rendering them.
        size: Render size (height, width).
        workers: Rendering processes.
        threads: torch CPU threads (0: torch's default).
        folds: ``all`` (each fold's final model) or ``last``.
        device: ``auto``, ``cpu`` or ``cuda[:N]`` (None: the run's).
        rrd: Also write ``probe.rrd``, a Rerun recording of the sets.
        rrd_images: Images per domain of each set in ``probe.rrd``.
        progress: Show progress bars.
        log: Called with each line of progress.

    Returns:
        ``{name: path}`` of everything written (``summary``: the report in Markdown, ...).

    Raises:
        ProbeError: A bad option, an unfinished run, or a domain without a spec.
    """
    from edd_sim.data.scene_jobs import shared_pool
    from edd_sim.devices import torch_threads
    from edd_sim.guard import output_lock
    from edd_sim.scene.spec import spec_files

    t0 = time.perf_counter()
    run = Path(run)
    opts = _ProbeOptions(run, Path(out) if out is not None else run / "probe", _requested_shifts(shifts), per_shift,
                         seed, pairs, domains, data_dir, size, workers, progress, log)
    pr = _checked_run(opts, folds, device)
    known = set(spec_files())
    # one pool of render processes for the baseline, every shifted set and the pairs
    with output_lock(opts.out, "edd-sim probe"), torch_threads(threads), shared_pool(workers):
        cfg = pr.cfg
        log(f"probe of {run} ({cfg.arch}-branch, {cfg.regime}, {cfg.strategy}; folds {pr.folds}) -> {opts.out}")
        _training_means(pr, max(1, workers), log)
        found = _probe_sets(pr, opts, known)
        written = _predict_and_report(pr, opts, found, rrd_images if rrd else 0)
    log(f"probe written to {opts.out} in {time.perf_counter() - t0:.1f} s (summary: {written['summary']})")
    return written


@dataclass(frozen=True)
class _ProbeOptions:
    """What :func:`probe_run` was asked for, its shifts parsed and its output folder resolved."""

    run: Path
    out: Path
    requested: list
    per_shift: int
    seed: int | None
    pairs: int
    domains: Sequence[str] | None
    data_dir: str | Path | None
    size: tuple[int, int]
    workers: int
    progress: bool
    log: Callable[[str], None]


@dataclass(frozen=True)
class _ProbeSets:
    """The probe's sets (the baseline first, tables loaded) and the render settings they share."""

    sets: list
    domains: list[str]
    seed: int
    width: int
    height: int
    robot: str
    folder: Path  # OUT/render/<key>: where rendered sets and pairs are cached
    pairs_dir: Path | None  # pairs found in --data-dir (None: rendered when asked for)


def _checked_run(opts: _ProbeOptions, folds: str, device: str | None) -> ProbeRun:
    """The run's final models, once the options are known to ask for something to probe."""
    if not opts.requested and opts.data_dir is None:
        raise ProbeError("no shifts to probe: pass --shifts name[:severity,...] (see `edd-sim shifts`) or --data-dir")
    pr = load_probe_run(opts.run, folds, device)
    if opts.per_shift < 1:
        raise ProbeError(f"--per-shift must be at least 1, got {opts.per_shift}")
    return pr


def _requested_shifts(shifts) -> list:
    """The (name, severity) pairs asked for: a list of such tuples as given, else parsed from shift strings."""
    if shifts and not isinstance(shifts, str) and all(isinstance(s, (tuple, list)) for s in shifts):
        return [tuple(s) for s in shifts]
    return parse_shift_list(shifts)


def _probe_sets(pr: ProbeRun, opts: _ProbeOptions, known: set[str]) -> _ProbeSets:
    """The baseline and shifted sets, found in ``opts.data_dir`` or rendered, each with its table loaded
    (a set rendered here holds exactly ``per_shift`` scenes per domain, even where a cached folder holds more)."""
    found = _found_sets(opts, known) if opts.data_dir is not None else _rendered_sets(pr, opts, known)
    for ps in found.sets:
        if ps.table is None:
            load_set_table(ps, found.domains if ps.shift == BASELINE else None,
                           opts.per_shift if opts.data_dir is None else None)
    return found


def _found_sets(opts: _ProbeOptions, known: set[str]) -> _ProbeSets:
    """The sets rendered earlier under ``opts.data_dir``; an unshifted baseline of their seed is rendered when
    none is there (as many scenes per domain as the largest shifted set has)."""
    found = find_sets(opts.data_dir, opts.requested)
    seed, (width, height), robot = found["seed"], found["size"], found["robot"]
    domains = [d for d in found["domains"] if d in known]
    folder = opts.out / "render" / render_key(seed, width, height=height, robot=robot, domains=domains)
    sets = [load_set_table(ps, None, None) for ps in found["shifted"]]
    if found["baseline"] is not None:
        sets = [ProbeSet(BASELINE, BASELINE, "none", 0, found["baseline"]), *sets]
    else:
        n = max(int(ps.table["domain"].value_counts().max()) for ps in sets)
        opts.log(f"  no unshifted baseline of seed {seed} in {opts.data_dir}: rendering {n} per domain")
        sets = [*render_sets(domains, [], per_shift=n, seed=seed, folder=folder, width=width, height=height,
                             workers=opts.workers, robot=robot, progress=opts.progress,
                             log=opts.log), *sets]
    return _ProbeSets(sets, domains, seed, width, height, robot, folder, found["pairs"])


def _rendered_sets(pr: ProbeRun, opts: _ProbeOptions, known: set[str]) -> _ProbeSets:
    """The baseline and the requested shifted sets rendered (or reused) under ``OUT/render/<key>``."""
    height, width = opts.size
    robot = pr.cfg.robot or "Pepper"
    domains = list(opts.domains) if opts.domains else [d for d in pr.order if d in known]
    missing = [d for d in domains if d not in known]
    if missing or not domains:
        raise ProbeError(f"no scene spec for domain(s) {missing or pr.order}; known: {', '.join(sorted(known))}")
    skipped = [d for d in pr.order if d not in known]
    if skipped:
        pr.notes.append(f"run domains without a scene spec, not rendered: {', '.join(skipped)}")
    seed = _probe_seed(pr, opts.seed, domains)
    folder = opts.out / "render" / render_key(seed, width, height=height, robot=robot, domains=domains)
    sets = render_sets(domains, opts.requested, per_shift=opts.per_shift, seed=seed, folder=folder, width=width,
                       height=height, workers=opts.workers, robot=robot,
                       progress=opts.progress, log=opts.log)
    return _ProbeSets(sets, domains, seed, width, height, robot, folder, None)


def _probe_seed(pr: ProbeRun, seed: int | None, domains: list[str]) -> int:
    """The probe's scene seed: ``seed``, else the training data's seed + 1 (rendered runs) or 1; a note when
    the seed given is the training data's own on the run's domains (the baseline is then in-sample)."""
    if seed is None:
        return (pr.train_seed + 1) if pr.train_seed is not None else 1
    if pr.train_seed is not None and seed == pr.train_seed and set(domains) & set(pr.order):
        pr.notes.append(f"probe seed {seed} is the training data's seed: the baseline scenes are the "
                        "training scenes (in-sample)")
    return seed


def _predict_and_report(pr: ProbeRun, opts: _ProbeOptions, found: _ProbeSets, rrd_images: int) -> dict[str, Path]:
    """Predict every set with every fold model, compute the probe's tables and write the report folder."""
    import pandas as pd

    from edd_sim.probe.report import write_report
    from edd_sim.views.decomposition import prepare_cached

    cfg, sets = pr.cfg, found.sets
    if cfg.detections:
        pr.notes.append(f"the run was trained on the detections in {cfg.detections}; the rendered probe "
                        "images are decomposed with their ground-truth masks")
    cache = opts.out / "cache"
    prepared = {ps.name: prepare_cached(ps.table, cache, detections=None, detections_id="gt", size=tuple(cfg.size),
                                        workers=max(1, opts.workers))
                for ps in sets}
    if pr.dual and not pr.means:
        _baseline_means(pr, prepared[BASELINE], _set_pools(pr, prepared[BASELINE]))
    opts.log(f"  predicting {sum(len(ps.table) for ps in sets)} images x {len(pr.folds)} fold model(s)")
    predictions = pd.concat([predict_set(pr, ps, cache=cache, workers=opts.workers,
                                         prepared=prepared[ps.name]) for ps in sets],
                            ignore_index=True)
    metrics = shift_metrics(predictions, cfg.mode)
    attribution = attribution_table(predictions) if pr.dual else None
    pairs_dir, changes, consistency = _pair_consistency(pr, opts, found, cache)
    gap = _sim_to_real_gap(pr, opts.run, predictions)
    info = _report_info(pr, opts, found, pairs_dir)
    view_pools = {ps.name: _set_pools(pr, prepared[ps.name])(pr.folds[-1]) for ps in sets}
    return write_report(opts.out, info, sets=sets, predictions=predictions, metrics=metrics, attribution=attribution,
                        changes=changes, consistency=consistency, gap=gap,
                        rrd_images=rrd_images, pools=view_pools, log=opts.log)


def _pair_consistency(pr: ProbeRun, opts: _ProbeOptions, found: _ProbeSets, cache: Path):
    """``(pairs_dir, changes, consistency table)`` of the counterfactual pairs; the pairs are those found in
    ``--data-dir`` when there are any, else rendered (or reused) under the render folder. No pairs asked for:
    ``(found pairs_dir, None, None)``."""
    import pandas as pd

    pairs, pairs_dir = opts.pairs, found.pairs_dir
    if pairs <= 0:
        return pairs_dir, None, None
    if pairs_dir is None:
        from edd_sim.probe.counterfactual import pairs as make_pairs, render_pairs

        pairs_dir = found.folder / f"pairs-n{pairs}"
        opts.log(f"  counterfactual pairs: {pairs} environment + {pairs} social swaps -> {pairs_dir}")
        if not (pairs_dir / "pairs.json").exists():
            render_pairs(make_pairs(found.domains, pairs, seed=found.seed), pairs_dir, width=found.width,
                         height=found.height, workers=opts.workers, robot=found.robot, progress=opts.progress)
    records = read_pairs(pairs_dir)
    pair_pred = pd.concat([predict_set(pr, ps, cache=cache, workers=opts.workers, attribute=False)
                           for ps in pair_sets(pairs_dir, records)], ignore_index=True)
    changes = pair_changes(records, pair_pred)
    return pairs_dir, changes, consistency_table(changes)


def _sim_to_real_gap(pr: ProbeRun, run: Path, predictions: pd.DataFrame):
    """The run's test metrics beside the rendered baseline's, or None (with a note) where they cannot be read."""
    from learners.evaluation import read_predictions

    try:
        return sim_to_real(read_predictions(run), predictions[predictions["set"] == BASELINE], order=pr.order,
                           rendered_train=pr.train_rendered, mode=pr.cfg.mode)
    except Exception as exc:  # a run without predictions.csv still gets the rest of the probe
        pr.notes.append(f"sim-to-real gap not computed: {exc}")
        return None


def _report_info(pr: ProbeRun, opts: _ProbeOptions, found: _ProbeSets, pairs_dir: Path | None) -> dict:
    """The probe's settings and provenance as ``probe.json`` records them."""
    cfg, sets, data_dir = pr.cfg, found.sets, opts.data_dir
    return {"run": str(opts.run), "out": str(opts.out), "arch": cfg.arch, "regime": cfg.regime,
            "strategy": cfg.strategy, "order": pr.order, "folds": pr.folds, "seed": found.seed,
            "per_shift": opts.per_shift, "pairs": opts.pairs, "domains": found.domains,
            "size": [found.width, found.height], "robot": found.robot, "mode": cfg.mode,
            "shifts": [[ps.shift, ps.severity] for ps in sets if ps.shift != BASELINE],
            "sets": {ps.name: str(ps.root) for ps in sets}, "pairs_dir": str(pairs_dir) if pairs_dir else None,
            "mean_source": pr.mean_source if pr.dual else None, "train_rendered": pr.train_rendered,
            "train_seed": pr.train_seed, "notes": pr.notes, "data_dir": str(data_dir) if data_dir else None,
            "train_size": list(cfg.size), "decoys": cfg.decoys, "run_seed": cfg.seed}


__all__ = [
    "BRANCHES", "ProbeRun", "attribution_table", "consistency", "consistency_by_action", "consistency_table",
    "load_probe_run", "pair_changes", "predict_set", "probe_command", "probe_run", "shift_metrics", "sim_to_real",
]


# ---------------------------------------------------------------- the command
def probe_command(
    run: Path = typer.Argument(..., help="A finished run folder (config.yaml, splits.csv, folds/, predictions.csv)."),
    *, shifts: Optional[str] = typer.Option(None, help="Shifts to render: name[:severity[,severity...]],... e.g. "
                                         "dim:3,camera-low:1,3 (see `edd-sim shifts`; no severity: the shift's "
                                         "own list)."),
    per_shift: int = typer.Option(8, min=1, help="Scenes per domain in each (shift, severity) set and the baseline."),
    seed: Optional[int] = typer.Option(None, help="Probe scene seed (default: the training data's seed + 1, or 1)."),
    domains: Optional[str] = typer.Option(None, help="Domains to render, A,B (default: the run's order)."),
    pairs: int = typer.Option(4, min=0, help="Counterfactual pairs per kind (environment, social); 0: none."),
    out: Optional[Path] = typer.Option(None, help="Report folder (default RUN/probe); rendered sets are cached "
                                       "under OUT/render and reused."),
    data_dir: Optional[Path] = typer.Option(None, help="Read shifted sets rendered elsewhere (<root>/Rendered/"
                                            "shift.json) instead of rendering; a baseline / pairs.json there too."),
    size: str = typer.Option("256x144", help="Render size WIDTHxHEIGHT."),
    folds: str = typer.Option("all", help="all: each fold's final model; last: only the last fold (cheaper)."),
    workers: int = typer.Option(1, min=1, help="Render worker processes."),
    threads: int = typer.Option(0, help="torch CPU threads (0: torch's default; 1 is fastest on a busy machine)."),
    device: Optional[str] = typer.Option(None, help="auto | cpu | cuda[:N] (default: the run's)."),
    rrd_images: int = typer.Option(2, min=0, help="Images per domain of each set in probe.rrd (0: no recording)."),
    quiet: bool = typer.Option(False, help="No progress bars."),
) -> None:
    """Probe a trained run on rendered shifts: metrics per shift beside the unshifted baseline.

    Also counterfactual consistency, branch attribution and the sim-to-real gap; writes a report folder."""
    from edd_sim.errors import USER_ERRORS
    from edd_sim.scene.render import parse_size
    from edd_sim.scene.spec import resolve_domains

    from edd_sim.guard import interruptible

    try:
        height, width = parse_size(size)
        with interruptible("rendered sets are kept under the report folder's render/: run the same command again "
                           "to resume"):
            written = probe_run(run, shifts=shifts, per_shift=per_shift, seed=seed, out=out, pairs=pairs,
                                domains=resolve_domains(domains) if domains else None,
                                data_dir=data_dir, size=(height, width), workers=workers, threads=threads,
                                folds=folds, device=device, rrd_images=rrd_images, progress=not quiet,
                                log=typer.echo)
    except USER_ERRORS as exc:
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    typer.echo("\nwritten:")
    for name, path in written.items():
        typer.echo(f"  {name:22} {path}")
    if "rrd" in written:
        typer.echo(f"open: {written['summary']} ; recording: rerun {written['rrd']}")
