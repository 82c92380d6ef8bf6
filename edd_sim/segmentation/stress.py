"""Stress-testing trained runs against mask error: ``edd-sim stress RUN [RUN …] --data DATA``.

For every fold of a trained run, the fold's TEST images (the run's ``splits.csv``)
are decomposed from each *setting* — a segmentation source, or the base source
(``gt``) under one corruption at one severity — with the run's strategy, decoy
count, seed and the fold's decoy pools (``folds/fold<k>/pools.npz``), and
predicted by the fold's final model. Every image is read once and every source
runs once per image; corruptions are applied to the base source's output.
The same Detections are scored against ground truth (mask quality: PQ/SQ/RQ,
mIoU of matched agents, TIDE-style counts; :mod:`.quality`, numpy backend).

Settings evaluated:

- ``<source> / none / 0`` for each ``--sources`` entry (``gt``, ``hog``, ``mediapipe``,
  ``grounded-sam``, …): the source as it is;
- ``<base> / <kind> / s`` for each ``--corruptions`` kind and ``--severities`` level
  (base = ``gt`` unless ``--base`` names another source);
- ``none / none / 0``: no masks at all (every agent missed), the reference of ``ce_nomask``.

Metrics per setting and fold: RMSE, PCC, CCC on the 1-5 scale as the run reports
them (per domain, macro-averaged over domains; PCC/CCC in the run's mode), then
mean and SD (ddof=1) over folds. Drops, per fold then mean/SD, positive = worse:
``d_rmse = rmse - rmse_ref``, ``d_pcc = pcc_ref - pcc``, ``d_ccc = ccc_ref - ccc``,
where *ref* is ``gt / none / 0`` (perfect masks) when ``gt`` is evaluated, else the
base source's clean setting.

mCE-style summary per run and corruption kind (``details/mce.csv``; ``mean`` row = over kinds):

- ``rmse_mean``: mean RMSE over the severities (ImageNet-C's unnormalised CE);
- ``rmse_increase``: mean over severities of (RMSE_s - RMSE of the clean base source),
  i.e. ImageNet-C's *relative* CE numerator per severity, in RMSE points;
- ``ce_nomask``: ``rmse_increase / (RMSE_nomask - RMSE_clean)``: the share of the damage
  done by losing every mask (0 = harmless, 1 = as bad as no masks; >1 is possible,
  e.g. spurious agents hide more than nothing does). Undefined (NaN) when no masks
  hurt the model by less than 0.001 RMSE;
- ``ce_vs_ref`` (several runs): ``rmse_increase / rmse_increase`` of the reference
  run (the first RUN, e.g. bbox) on the same kind: Hendrycks & Dietterich's relative
  CE with that run in AlexNet's place (< 1 = more robust than the reference; NaN when
  the reference's increase is below 0.001);
- ``d_ccc_mean``: mean CCC drop over the severities.

Output folder (``RUN/stress`` by default; with several runs each run gets its own
``RUN/stress`` and the side-by-side comparison goes to ``--out``)::

    robustness.csv        plot-ready: source, corruption, severity (0 = clean base on every
                          corruption's curve), rmse, rmse_sd, pcc, pcc_sd, ccc, ccc_sd, pq
                          (the one CSV at the top, read by viz: `edd-sim view RUN`, run_report)
    robustness.json       everything below plus the settings (sources' names, versions, settings)
    robustness.png        RMSE, its paired increase, the CCC drop and mask PQ against severity,
                          a curve per corruption, other sources as horizontal lines
    summary.md            the tables in Markdown, and which errors hurt most
    details/robustness-full.csv  one row per run x setting: n_images, detections per image, ms per
                          image, metrics mean/sd and per fold, drops, PQ/SQ/RQ/mIoU, TIDE counts
    details/mce.csv       the mCE-style summary
    details/quality.csv   mask quality per setting x domain x class
    details/predictions.csv  each test image's prediction under each setting
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from learners.metrics import mean_sd

from edd_sim.scene.frame import Detections
from edd_sim.segmentation.base import Source, SourceContext
from edd_sim.segmentation.stress_settings import MODEL_METRICS, NONE, Setting
from edd_sim.errors import EddSimError

DEFAULT_SOURCES = ("gt", "hog", "mediapipe")
QUALITY_COLUMNS = ("pq", "sq", "rq", "pq_env", "miou", "n_gt", "n_pred", "matched", "misclassified", "merged",
                   "split", "mislocated", "missed", "spurious")


class StressError(EddSimError):
    """Bad input to ``stress``; the message names the run or file and what is wrong."""


class NoMasks(Source):
    """The reference 'source' that finds nothing (every agent missed)."""

    name = NONE

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        return Detections.empty(*rgb.shape[:2])


# ---------------------------------------------------------------- parsing
def parse_list(text: str | Iterable[str]) -> list[str]:
    items = text.split(",") if isinstance(text, str) else list(text)
    return [s.strip() for s in items if s and s.strip()]


def parse_severities(text: str | Iterable[int]) -> list[int]:
    """``"1-5"``, ``"1,3,5"`` or ``"1-3,5"`` -> sorted unique ints in 1..5."""
    from edd_sim.segmentation.corruptions import MAX_SEVERITY

    if not isinstance(text, str):
        values = [int(v) for v in text]
    else:
        values = []
        for part in parse_list(text):
            lo, sep, hi = part.partition("-")
            try:
                values += list(range(int(lo), int(hi) + 1)) if sep else [int(part)]
            except ValueError:
                raise StressError(f"--severities {text!r}: expected levels like 1-5 or 1,3,5") from None
    bad = [v for v in values if not 1 <= v <= MAX_SEVERITY]
    if bad or not values:
        raise StressError(f"--severities {text!r}: levels must be 1-{MAX_SEVERITY} (0, the clean source, is "
                          "always evaluated)")
    return sorted(set(values))


def parse_corruptions(text: str | Iterable[str]) -> list[str]:
    """``"all"``, ``"none"`` or kinds ``"missed,dilate"``."""
    from edd_sim.segmentation.corruptions import CORRUPTIONS

    names = parse_list(text)
    if names == ["all"]:
        return list(CORRUPTIONS)
    if names in ([], [NONE]):
        return []
    unknown = [n for n in names if n not in CORRUPTIONS]
    if unknown:
        raise StressError(f"--corruptions: unknown kind(s) {unknown}; kinds: all, {', '.join(CORRUPTIONS)}")
    return list(dict.fromkeys(names))


def build_settings(sources: list[str], corruptions: list[str], *, severities: list[int], base: str) -> list[Setting]:
    settings = [Setting(s) for s in sources]
    settings += [Setting(base, c, s) for c in corruptions for s in severities]
    if NONE not in sources:
        settings.append(Setting(NONE))
    return list(dict.fromkeys(settings))


# ---------------------------------------------------------------- runs
@dataclass
class RunState:
    """What stress needs of one trained run."""

    path: Path
    cfg: object  # learners.protocol.RunConfig
    label: str
    test_fold: dict  # image_id -> the fold that tests it
    rows: pd.DataFrame  # the run's test images (dataset rows), in dataset order
    models: list
    steps: list  # (step, trained_through) of each fold's model
    pools: list  # per fold: domain -> boxes (or None)
    device: object = None


def _load_run(run: Path, df: pd.DataFrame, per_domain: int | None = None) -> RunState:
    from learners.evaluation import load_fold_model
    from learners.protocol import ProtocolError, load_config, load_pools

    from edd_sim.devices import device as torch_device
    from edd_sim.views.decomposition import STRATEGIES

    try:
        cfg = load_config(run)
    except ProtocolError as exc:
        raise StressError(str(exc)) from None
    splits_path = run / "splits.csv"
    if not splits_path.exists():
        raise StressError(f"{run}: no splits.csv (not a trained run folder)")
    splits = pd.read_csv(splits_path)
    test = splits[splits["part"] == "test"]
    if per_domain:
        test = test.groupby(["fold", "domain"], sort=False).head(per_domain)
    test_fold = dict(zip(test["image_id"].astype(str), test["fold"].astype(int)))
    known = set(df["image_id"])
    missing = [i for i in test_fold if i not in known]
    if missing:
        raise StressError(f"{run}: {len(missing)} of its test images are not in the dataset given "
                          f"({', '.join(missing[:3])}{' ...' if len(missing) > 3 else ''}); pass the dataset "
                          f"the run was trained on (its config says {cfg.data})")
    rows = df[df["image_id"].isin(test_fold)].reset_index(drop=True)
    device = torch_device(cfg.device)
    models, steps, pools = [], [], []
    uses_pool = STRATEGIES.get(cfg.strategy).uses_pool
    for k in range(cfg.folds):
        try:
            model, state = load_fold_model(run, k, cfg=cfg, device=device)
        except ProtocolError as exc:
            raise StressError(str(exc)) from None
        if not (run / "folds" / f"fold{k}" / "R.csv").exists():
            raise StressError(f"{run}: fold {k} has not finished training (last step {state['step']}); "
                              "run train again to finish it")
        models.append(model)
        steps.append((int(state["step"]), state["history"][-1]["trained_through"] if state["history"] else ""))
        pool_path = run / "folds" / f"fold{k}" / "pools.npz"
        if uses_pool and not pool_path.exists():
            raise StressError(f"{pool_path}: missing (the run's decoy pools)")
        pools.append(load_pools(pool_path) if uses_pool else None)
    return RunState(run, cfg, run.name, test_fold, rows, models, steps, pools, device)


def _labels(states: list[RunState]) -> None:
    """Label runs by strategy when that tells them apart, else by strategy and folder name."""
    strategies = [s.cfg.strategy for s in states]
    unique = len(set(strategies)) == len(strategies)
    for s in states:
        s.label = s.cfg.strategy if unique else f"{s.cfg.strategy} ({s.path.name})"


# ---------------------------------------------------------------- detections of every setting
def _sources(names: list[str], explicit: bool, log) -> dict[str, Source]:
    from edd_sim.segmentation.sources import source_from_spec

    built = {}
    for name in names:
        if name == NONE:
            built[name] = NoMasks()
            continue
        try:
            built[name] = source_from_spec(name)  # a registered name or a Detections file (PATH.npz)
        except (ImportError, FileNotFoundError, RuntimeError) as exc:
            if explicit:
                raise StressError(f"source {name!r} cannot run here: {exc}") from None
            log(f"note: skipping source {name!r} (not available here: {str(exc).splitlines()[0]})")
        except ValueError as exc:
            raise StressError(str(exc)) from None
    return built


def detect_all(rows: pd.DataFrame, settings: list[Setting], *, sources: dict[str, Source], sizes: set, seed: int,
               progress: bool = True):
    """Run every setting on every image once.

    Returns (reduced, quality, stats): ``reduced[setting][size]`` = list of
    (silhouette, boxes, robot box) per row at that training size; ``quality[setting]``
    a QualityAccumulator (None without ground truth); ``stats[setting]`` = detections
    and milliseconds per image.
    """
    from tqdm import tqdm

    from edd_sim.views.decomposition import resize_detections
    from edd_sim.io import read_rgb
    from edd_sim.segmentation.corruptions import corrupt
    from edd_sim.segmentation.quality import QualityAccumulator
    from edd_sim.segmentation.segment import source_context

    reduced = {s: {size: [] for size in sizes} for s in settings}
    quality = {s: QualityAccumulator(backend="numpy") for s in settings}
    stats = {s: {"detections": 0, "seconds": 0.0} for s in settings}
    has_gt = True
    bar = tqdm(total=len(rows), desc="segmenting test images", unit="img", disable=not progress, leave=False)
    for row in rows.to_dict("records"):
        rgb = read_rgb(row["image_path"])
        ctx = source_context(row)
        gt = Detections.from_instances(ctx.instances, ctx.kinds) if ctx.instances is not None else None
        has_gt &= gt is not None
        base_dets = {}
        for name in dict.fromkeys(s.source for s in settings):
            t0 = time.perf_counter()
            base_dets[name] = sources[name](rgb, ctx)
            stats[Setting(name)]["seconds"] += time.perf_counter() - t0
        for s in settings:
            det = base_dets[s.source]
            if s.corruption != NONE:
                t0 = time.perf_counter()
                det = corrupt(det, f"{s.corruption}:{s.severity}", seed=seed, image_id=row["image_id"], rgb=rgb)
                stats[s]["seconds"] += time.perf_counter() - t0
            stats[s]["detections"] += len(det)
            for size in sizes:
                reduced[s][size].append(resize_detections(det, size))
            if gt is not None:
                if det.shape != gt.shape:
                    raise StressError(f"{row['image_path']}: source {s.source!r} returned masks of {det.shape} "
                                      f"for an image of {gt.shape}")
                quality[s].add(str(row["domain"]), gt, det)
        bar.update(1)
    bar.close()
    for s in settings:
        stats[s] = {"detections_per_image": stats[s]["detections"] / max(1, len(rows)),
                    "ms_per_image": 1000 * stats[s]["seconds"] / max(1, len(rows))}
    return reduced, (quality if has_gt else None), stats


# ---------------------------------------------------------------- predictions
def _prepared(images: np.ndarray, rows: pd.DataFrame, reduced: list):
    from edd_sim.views.decomposition import Prepared

    counts = [len(r[1]) for r in reduced]
    return Prepared(
        image_ids=rows["image_id"].to_numpy().astype(str), domains=rows["domain"].to_numpy().astype(str),
        images=images, silhouettes=np.stack([r[0] for r in reduced]),
        boxes=np.concatenate([r[1] for r in reduced]).astype(np.float32) if reduced else np.zeros((0, 4), np.float32),
        first=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), robot=np.stack([r[2] for r in reduced]))


def predict_setting(state: RunState, images: np.ndarray, *, reduced: list, trunks: dict | None = None) -> pd.DataFrame:
    """Every test image of the run predicted by its test fold's model, decomposed from ``reduced``. A run with
    frozen blocks (``--freeze-blocks``) keeps each view's frozen-trunk outputs in ``trunks`` and takes those
    already there: the runs of one setting share a fold's images and, from the same initial weights, their
    frozen blocks, so a view they share (the bbox and silhouette social views) is computed once."""
    from learners.frozen import Tail, cached_trunk_outputs
    from learners.protocol import prediction_frame, seed_of
    from learners.train import predict

    from edd_sim.views.decomposition import box_pools, decompose

    cfg = state.cfg
    prepared = _prepared(images, state.rows, reduced)
    fold_of = state.rows["image_id"].map(state.test_fold).to_numpy()
    frames = []
    own = None
    for k, model in enumerate(state.models):
        idx = np.flatnonzero(fold_of == k)
        if not len(idx):
            continue
        pools = None
        if state.pools[k] is not None:
            if own is None:
                own = box_pools(prepared, np.arange(len(prepared)))
            pools = {**own, **state.pools[k]}
        views = decompose(prepared, cfg.strategy, pools=pools, m=cfg.decoys, seed=seed_of(cfg.seed, "decoys"),
                          indices=idx)
        if cfg.freeze_blocks and trunks is not None:
            trunk = cached_trunk_outputs(model, views, k=cfg.freeze_blocks, device=state.device, cache=trunks)
            pred = predict(Tail(model, cfg.freeze_blocks), trunk, idx=np.arange(len(idx)), device=state.device,
                           amp=cfg.amp)
        else:
            pred = predict(model, views, idx=np.arange(len(idx)), device=state.device, amp=cfg.amp)
        step, through = state.steps[k]
        frames.append(prediction_frame(k, step, through=through, rows=state.rows.iloc[idx].reset_index(drop=True),
                                       pred01=pred))
    return pd.concat(frames, ignore_index=True)


def fold_scores(pred: pd.DataFrame, mode: str) -> dict[int, dict]:
    """Per fold: rmse, pcc, ccc macro-averaged over domains (as the run's 'overall' group)."""
    from learners import metrics as M

    out = {}
    for k, part in pred.groupby("fold", sort=True):
        scores = M.domain_scores(part, mode)
        out[int(k)] = {m: float(scores[m].mean()) for m in MODEL_METRICS}
    return out


# ---------------------------------------------------------------- the command
def stress(runs: list[str | Path], *, data: str | Path | None = None, sources: str | list | None = None,
           corruptions: str | list = "all", severities: str | list = "1-5", base: str = "gt", seed: int = 0,
           out: str | Path | None = None, threads: int | None = None, progress: bool = True,
           log: Callable[[str], None] = print, per_domain: int | None = None) -> dict[str, Path]:
    """Stress-test trained runs under segmentation sources and corrupted masks.

    Each run's final models predict its test images with the views decomposed from each
    source's detections; the table, curves and summary of each run, and a comparison of all,
    are written.

    Args:
        runs: Run folders (``edd-sim train``), at least one.
        data: The dataset to read (None: the first run's).
        sources: Segmentation sources, a list or a comma-separated string (``edd-sim sources``;
            None: the default sources).
        corruptions: Corruptions of the ``base`` source's masks (``edd-sim corruptions``), a
            list, a comma-separated string, ``all`` or ``none``.
        severities: Corruption severities, a list or a string such as ``1-5`` or ``1,3,5``.
        base: The source whose masks are corrupted.
        seed: Seed of the corruptions.
        out: The output folder: of the run when there is one, of the comparison when there are
            several (each run's own results then go to ``RUN/stress``). None: ``RUN/stress`` for
            one run, a ``stress-A-vs-B`` folder beside the first run for the comparison.
        threads: torch CPU threads (None: torch's default).
        progress: Show progress bars.
        log: Called with each line of progress.
        per_domain: Keep the first N test images of each domain in each fold (in the order of the
            run's splits.csv): a quicker run on a subset every run shares. None keeps all.

    Returns:
        The folders written, each holding ``summary.md``, the tables and the curves: one per run
        label, and ``compare`` when there are several runs.

    Raises:
        StressError: No run, a bad option, or runs that cannot be compared.
    """
    opts = _stress_options(runs, data, sources, corruptions, severities, base, seed, out, per_domain)
    inputs = _stress_inputs(opts, per_domain, log)
    reduced, quality, stats = detect_all(inputs.union, inputs.settings, sources=inputs.built, sizes=inputs.sizes,
                                         seed=seed, progress=progress)
    for src in inputs.built.values():
        src.close()
    images = _resized_images(inputs.union, inputs.sizes)
    fold_values, predictions = _predict_settings(inputs, images, reduced, threads, progress)
    table = _stress_table(inputs, fold_values, stats, quality)
    return _write_stress(opts, inputs, table, quality, predictions, log)


@dataclass(frozen=True)
class _StressOptions:
    """What :func:`stress` was asked for, checked and parsed (``data``: the dataset to read)."""

    runs: list[Path]
    data: str | Path
    source_names: list[str]  # the base source first when corruptions wrap it
    explicit: bool  # sources were named (one that cannot run here is an error, not a note)
    kinds: list[str]
    levels: list[int]
    base: str
    seed: int
    out: str | Path | None


@dataclass(frozen=True)
class _StressInputs:
    """The runs, the settings that can run here, and the test images every run shares."""

    states: list[RunState]
    built: dict[str, Source]
    settings: list[Setting]
    union: pd.DataFrame  # every run's test images (dataset rows), in dataset order
    sizes: set  # the runs' training sizes
    reference: Setting  # the setting the drops are measured from


def _stress_options(runs, data, sources, corruptions, severities, base, seed, out, per_domain) -> _StressOptions:
    """The options of :func:`stress` checked and parsed; the dataset is the first run's unless ``data`` names one."""
    from learners.protocol import load_config

    from edd_sim.guard import check_output

    runs = [Path(r) for r in runs]
    if not runs:
        raise StressError("stress: give at least one run folder")
    if per_domain is not None and (isinstance(per_domain, bool) or not isinstance(per_domain, int) or per_domain < 1):
        raise StressError(f"--per-domain must be an integer of at least 1, got {per_domain!r}")
    if out is not None:
        check_output(out)  # a file in the way fails now, not after the predictions
    source_names = parse_list(sources if sources is not None else DEFAULT_SOURCES)
    kinds = parse_corruptions(corruptions)
    levels = parse_severities(severities)
    if kinds and base not in source_names:
        source_names.insert(0, base)
    first_cfg = load_config(runs[0]) if (runs[0] / "config.yaml").exists() else None
    if data is None:
        if first_cfg is None:
            raise StressError(f"{runs[0]}: not a run folder (no config.yaml)")
        data = first_cfg.data
    return _StressOptions(runs, data, source_names, sources is not None, kinds, levels, base, seed, out)


def _stress_inputs(opts: _StressOptions, per_domain: int | None, log) -> _StressInputs:
    """Load the dataset and every run, build the sources and the settings they allow, and log the plan."""
    from edd_sim.data.dataset import load_dataset

    df = load_dataset(opts.data)
    states = [_load_run(r, df, per_domain) for r in opts.runs]
    _labels(states)
    built = _sources(opts.source_names + [NONE], opts.explicit, log)
    kinds, levels, base = opts.kinds, opts.levels, opts.base
    if kinds and base not in built:
        raise StressError(f"--base {base!r} cannot run here, so corruptions have nothing to wrap")
    settings = [s for s in build_settings(opts.source_names, kinds, severities=levels, base=base) if s.source in built]
    union = df[df["image_id"].isin(set().union(*[s.test_fold for s in states]))].reset_index(drop=True)
    sizes = {tuple(s.cfg.size) for s in states}
    log(f"stress: {len(states)} run(s), {len(union)} test images, {len(settings)} settings "
        f"({', '.join(dict.fromkeys(s.source for s in settings))}; corruptions {', '.join(kinds) or 'none'} at "
        f"severities {','.join(map(str, levels))})")
    first = base if kinds else settings[0].source
    reference = Setting("gt") if "gt" in built and Setting("gt") in settings else Setting(first)
    return _StressInputs(states, built, settings, union, sizes, reference)


def _resized_images(union: pd.DataFrame, sizes: set) -> dict:
    """size -> every test image at that training size, channels first, in ``union``'s order."""
    from edd_sim.io import read_rgb
    from edd_sim.views.decomposition import resize_image

    return {size: np.stack([resize_image(read_rgb(p), size).transpose(2, 0, 1) for p in union["image_path"]])
            for size in sizes}


def _predict_settings(inputs: _StressInputs, images: dict, reduced: dict, threads: int | None, progress: bool):
    """Every run's test images predicted under every setting: ``(fold_values, predictions)``, by run label,
    ``fold_values[label][setting]`` = :func:`fold_scores` and ``predictions[label]`` a frame per setting."""
    from tqdm import tqdm

    from edd_sim.devices import torch_threads

    states, settings = inputs.states, inputs.settings
    pos = {i: n for n, i in enumerate(inputs.union["image_id"])}
    bar = tqdm(total=len(states) * len(settings), desc="predicting", unit="setting", disable=not progress,
               leave=False)
    fold_values = {state.label: {} for state in states}
    predictions = {state.label: [] for state in states}
    for s in settings:
        trunks: dict = {}  # this setting's frozen-trunk outputs, one per view shown (predict_setting)
        for state in states:
            cfg = state.cfg
            sel = np.array([pos[i] for i in state.rows["image_id"]])
            size = tuple(cfg.size)
            with torch_threads(threads if threads is not None else cfg.threads):
                pred = predict_setting(state, images[size][sel], reduced=[reduced[s][size][i] for i in sel],
                                       trunks=trunks)
            fold_values[state.label][s] = fold_scores(pred, cfg.mode)
            predictions[state.label].append(pred.assign(run=state.label, source=s.source, corruption=s.corruption,
                                                        severity=s.severity))
            bar.update(1)
    bar.close()
    return fold_values, predictions


def _stress_table(inputs: _StressInputs, fold_values: dict, stats: dict, quality: dict | None) -> pd.DataFrame:
    """One row per run x setting (run by run, settings in order): see :func:`_setting_record`."""
    records = []
    for state in inputs.states:
        ref = fold_values[state.label][inputs.reference]
        for s in inputs.settings:
            q = quality[s].report().overall if quality is not None else {}
            records.append(_setting_record(state, s, fold_values[state.label][s], ref, stats[s], q,
                                           inputs.reference))
    return pd.DataFrame(records)


def _setting_record(state: RunState, s: Setting, fv: dict, ref: dict, stats: dict, q: dict,
                    reference: Setting) -> dict:
    """A run's row under one setting: the run and setting, detection stats, each metric's mean/SD over folds,
    its drop from ``ref`` (positive = worse), its value per fold, and the mask quality ``q`` (NaN without it)."""
    cfg = state.cfg
    rec = {"run": state.label, "run_path": str(state.path), "strategy": cfg.strategy, "arch": cfg.arch,
           "regime": cfg.regime, "source": s.source, "corruption": s.corruption, "severity": s.severity,
           "setting": s.label, "n_images": len(state.rows), "folds": len(fv), **stats}
    for m in MODEL_METRICS:
        rec[m], rec[f"{m}_sd"] = mean_sd([fv[k][m] for k in fv])
        sign = 1 if m == "rmse" else -1
        rec[f"d_{m}"], rec[f"d_{m}_sd"] = mean_sd([sign * (fv[k][m] - ref[k][m]) for k in fv if k in ref])
    for m in MODEL_METRICS:
        for k in sorted(fv):
            rec[f"{m}_fold{k}"] = fv[k][m]
    rec["reference"] = reference.label
    for c in QUALITY_COLUMNS:
        rec[c] = q.get(c, float("nan"))
    return rec


def _write_stress(opts: _StressOptions, inputs: _StressInputs, table: pd.DataFrame, quality: dict | None,
                  predictions: dict, log) -> dict[str, Path]:
    """Write the output folders: one run's to ``out`` (default ``RUN/stress``); with several runs each run's
    to its ``RUN/stress`` and the comparison to ``out`` (default ``stress-A-vs-B`` beside the first run)."""
    from edd_sim.segmentation.stress_report import mce_table, quality_table, write_outputs

    states, settings, runs, out = inputs.states, inputs.settings, opts.runs, opts.out
    mce = mce_table(table, opts.base, levels=opts.levels, kinds=opts.kinds, runs=[s.label for s in states])
    qual = quality_table(quality, settings) if quality is not None else pd.DataFrame()
    preds = pd.concat([p for state in states for p in predictions[state.label]], ignore_index=True)  # run by run
    meta = {"runs": [str(s.path) for s in states], "labels": [s.label for s in states], "data": str(opts.data),
            "sources": {n: src.describe() for n, src in inputs.built.items()}, "base": opts.base,
            "corruptions": opts.kinds, "severities": opts.levels, "seed": opts.seed,
            "reference": inputs.reference.label, "images": len(inputs.union),
            "severity_table": "edd_sim.segmentation.corruptions (severity_table_markdown())"}
    written = {}
    if len(states) == 1:
        dest = Path(out) if out is not None else states[0].path / "stress"
        write_outputs(dest, table, mce=mce, quality=qual, predictions=preds, meta=meta, log=log)
        written[states[0].label] = dest
        return written
    for state in states:
        dest = state.path / "stress"
        part = table[table["run"] == state.label]
        write_outputs(dest, part, mce=mce[mce["run"] == state.label], quality=qual,
                      predictions=preds[preds["run"] == state.label],
                      meta={**meta, "runs": [str(state.path)], "labels": [state.label]}, log=log)
        written[state.label] = dest
    dest = Path(out) if out is not None else runs[0].parent / ("stress-" + "-vs-".join(r.name for r in runs))
    write_outputs(dest, table, mce=mce, quality=qual, predictions=preds, meta=meta, log=log)
    written["compare"] = dest
    return written
