"""Running the protocol: train and evaluate a RunConfig with k-fold CV into a run folder.

The loop is the same for every continual-learning method (:mod:`learners.methods`): per
fold the model and the method's fold context, then per step (a domain, or all domains for
a joint method) the method fits, stores what it keeps after the step and predicts every
test image; each step ends with an atomic checkpoint (model, the method's state, history).
See :mod:`learners.protocol` for the run folder's layout.
"""

from __future__ import annotations

import json
import os
import platform
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import image_warnings
from edd_sim.guard import clear_output, output_lock
from edd_sim.devices import device as torch_device, torch_threads
from edd_sim.io import read_back, write_with

from . import metrics as M
from .fingerprint import resume_changes, run_fingerprint
from .frozen import Tail, cached_trunk_outputs, trunk_outputs
from .methods.base import cpu_state
from .protocol import (CONSTANT_PREDICTION, ProtocolError, RunConfig, load_inputs, make_folds, prediction_frame,
                       read_run_yaml, save_pools, seed_of, write_csv, write_text)


def prepared_images(cfg: RunConfig, df, *, detections, cache: Path, progress=None):
    """(the images and reduced detections at the training size, their cache key), from the ``cache``
    folder where it holds them (``df`` and ``detections`` as :func:`load_inputs` gives them)."""
    from edd_sim.views.decomposition import dataset_key, prepare_cached

    det_id = f"{Path(cfg.detections).resolve()}:{os.stat(cfg.detections).st_mtime_ns}" if cfg.detections else "gt"
    prepared = prepare_cached(df, cache, detections=detections, detections_id=det_id, size=tuple(cfg.size),
                              workers=cfg.workers, progress=progress)
    return prepared, dataset_key(df, det_id, tuple(cfg.size))


def read_images_once(inputs) -> None:
    """Read and resize the images of several runs into their cache folders before any of them starts, once per
    (cache, images, size, detections): runs that start together then find them there instead of each decoding
    them. ``inputs``: (RunConfig, df, detections) per run, as :func:`load_inputs` gives them."""
    read = set()
    for cfg, df, detections in inputs:
        key = (cfg.cache, tuple(df["image_id"]), tuple(cfg.size), cfg.detections)
        if cfg.cache and key not in read:
            read.add(key)
            with torch_threads(cfg.threads):
                prepared_images(cfg, df, detections=detections, cache=Path(cfg.cache))


def shared_builds(cfg: RunConfig) -> tuple:
    """What the cached views and frozen-trunk outputs a run builds depend on, beyond its data: runs with one key
    and one cache folder share them (every order, regime and method of one decomposition and architecture), so
    the first to start builds them and the others read them."""
    if not cfg.cache:
        return (id(cfg),)  # its own RUN/cache: nothing shared
    return (cfg.cache, cfg.strategy, cfg.arch, cfg.freeze_blocks, cfg.weights, cfg.seed, cfg.folds, cfg.val_fraction,
            tuple(cfg.size), cfg.decoys, cfg.threads, cfg.device)


def views_file(cfg: RunConfig, k: int, cache: Path) -> Path:
    """Fold ``k``'s views file in ``cache``. Views drawn from a pool of the fold's training images (bbox
    decoys) are the fold's own; the others are the same for every fold, hence one file. (The trunk outputs
    are kept per view, by its pixels: :func:`learners.frozen.cached_trunk_outputs`.)"""
    from edd_sim.views.decomposition import STRATEGIES

    fold = f"-fold{k}" if STRATEGIES.get(cfg.strategy).uses_pool else ""
    return cache / f"views-{cfg.strategy}{fold}.npy"


def _prepare_views(cfg: RunConfig, fold_parts, k, cache: Path, prepared, key: str):
    """The fold's views (the bbox pool from the fold's training images) and the pools."""
    from edd_sim.views.decomposition import box_pools, cached_views, STRATEGIES

    pools = box_pools(prepared, fold_parts["train"]) if STRATEGIES.get(cfg.strategy).uses_pool else None
    views, _ = cached_views(prepared, cfg.strategy, path=views_file(cfg, k, cache), pools=pools, m=cfg.decoys,
                            seed=seed_of(cfg.seed, "decoys"), key=key)
    return views, pools


def run_experiment(cfg: RunConfig, out: str | Path, *, progress: bool = True, log: Callable[[str], None] = print,
                   stop_after: int | None = None, overwrite: bool = False) -> Path | None:
    """Train and evaluate a run config into a run folder, resuming what is already there.

    Every input is checked before anything is written, and ``out`` is locked against a second
    writer.

    Args:
        cfg: What to train and how (:class:`RunConfig`).
        out: The run folder: config.yaml, splits, checkpoints, predictions, metrics.
        progress: Show progress bars.
        log: Called with each line of progress and each warning.
        stop_after: End after this many newly trained steps, as an interruption would (for
            tests of resuming); the call then returns None.
        overwrite: Empty ``out`` first. Without it a run there made from other data or settings
            (its fingerprint, :mod:`learners.fingerprint`) is refused.

    Returns:
        ``out`` once the run is complete (None after ``stop_after``).

    Raises:
        ProtocolError: Bad settings, or ``out`` holds another run.
        DamagedFileError: A file of the run read back on resuming is truncated or unreadable.
    """
    out = Path(out)
    with torch_threads(cfg.threads):
        inputs = load_inputs(cfg)
        for warning in image_warnings(inputs[0]):
            log(f"warning: {warning}")
        with output_lock(out, "edd-sim train"):
            if overwrite:
                clear_output(out, "config.yaml", "a run folder")
            return _run(cfg, out, inputs, progress, log, stop_after)


def _resume_check(out: Path, cfg: RunConfig, df, fingerprint: dict, log) -> dict | None:
    """The recorded weights of the run in ``out`` (None: a new run); ProtocolError if it is another run."""
    if not (out / "config.yaml").exists():
        return None
    recorded = read_run_yaml(out)
    found = resume_changes(out, recorded, cfg=cfg, fingerprint=fingerprint, df=df)
    if found:
        raise ProtocolError(f"{out} holds a run with a different config or data ({'; '.join(found)}); to start "
                            f"afresh add --overwrite (it removes what {out} holds) or use another --out")
    log(f"resuming the run in {out}")
    return recorded["resolved"].get("weights")


def _checkpoint(state) -> dict:
    """A loaded checkpoint, checked to hold what resuming reads."""
    if not isinstance(state, dict) or not {"model", "history", "step"} <= set(state):
        raise ValueError("not a checkpoint of this run: expected model, history and step")
    return state


def _redo_fold(fdir: Path, k: int) -> str:
    return f"move {fdir} aside and run the same command again: fold {k} is trained again"


def _check_splits(path: Path, splits: pd.DataFrame) -> None:
    """A resumed run must keep its splits (runs from before the scikit-learn splits cannot resume)."""
    if not path.exists():
        return
    old = read_back(path, lambda p: pd.read_csv(p, dtype={"image_id": str}),
                    "start afresh with --overwrite (or use another --out): the run's folds are recorded there")
    key = ["fold", "part", "image_id"]
    same = len(old) == len(splits) and (old[key].sort_values(key).to_numpy()
                                        == splits.astype({"image_id": str})[key].sort_values(key).to_numpy()).all()
    if not same:
        raise ProtocolError(f"{path} holds other folds than this version of edd-sim makes (its splits now "
                            "come from scikit-learn, on the dataset's row order whatever the training order); to start afresh add --overwrite or use another --out")


def _run(cfg: RunConfig, out: Path, inputs, progress, log, stop_after) -> Path | None:
    """Train every fold step by step into ``out`` (resuming from its checkpoints) and write the run's results;
    None when it stopped after ``stop_after`` newly trained steps."""
    ctx, folds = _start_run(cfg, out, inputs, progress, log)
    trained = 0
    for k, parts in enumerate(folds):
        n = _train_fold(ctx, k, parts, None if stop_after is None else stop_after - trained)
        if n is None:
            return None
        trained += n
    return finish_run(out, cfg, order=ctx.order, log=log)


@dataclass(frozen=True)
class _RunContext:
    """What every fold of a run shares: the data, the images read at the training size, the steps."""

    cfg: RunConfig
    out: Path
    df: pd.DataFrame
    order: list[str]
    device: object  # torch.device
    fingerprint: dict
    old_weights: dict | None  # the weights the run in ``out`` was started with (None: a new run)
    cache: Path
    prepared: object  # edd_sim.views.decomposition.Prepared
    pkey: str  # the prepared images' cache key
    targets: object  # torch tensor of every image's scores on the 0-1 scale
    steps: list  # the domains each step trains on
    through: list  # each step's name (the domains trained through)
    domain_of: np.ndarray
    progress: bool
    log: Callable[[str], None]


@dataclass(frozen=True)
class _Fold:
    """One fold being trained: its parts (train/val/test indices), folder, model, method and history so far."""

    k: int
    parts: dict
    fdir: Path
    model: object
    method: object
    history: list


def _start_run(cfg: RunConfig, out: Path, inputs, progress, log) -> tuple[_RunContext, list]:
    """Check that ``out`` holds no other run, write the folds' splits and read the images: the run's context
    and its folds."""
    import torch
    from tqdm import tqdm

    from .networks import build_model

    df, order, detections = inputs
    device = torch_device(cfg.device)
    with torch.random.fork_rng():  # what the encoders start from, for the fingerprint (and a bad file fails here)
        _, weights_info = build_model(cfg.arch, cfg.weights)
    fingerprint = run_fingerprint(cfg, df, weights_info=weights_info, device=device, threads=torch.get_num_threads())
    old_weights = _resume_check(out, cfg, df, fingerprint, log)
    cache = Path(cfg.cache) if cfg.cache else out / "cache"
    folds = make_folds(df["domain"].to_numpy(), folds=cfg.folds, val_fraction=cfg.val_fraction, seed=cfg.seed)
    splits = pd.concat([pd.DataFrame({"fold": k, "image_id": df["image_id"].to_numpy()[idx], "domain":
                                      df["domain"].to_numpy()[idx], "part": part})
                        for k, f in enumerate(folds) for part, idx in f.items()], ignore_index=True)
    _check_splits(out / "splits.csv", splits)
    write_csv(out / "splits.csv", splits)

    bar = tqdm(total=len(df), desc="reading images", unit="img", disable=not progress, leave=False)
    prepared, pkey = prepared_images(cfg, df, detections=detections, cache=cache, progress=bar.update)
    bar.close()
    targets = torch.from_numpy(((df[list(ACTIONS)].to_numpy(np.float32)) - 1) / 4)
    steps, through = run_steps(cfg, order)
    ctx = _RunContext(cfg, out, df, order, device, fingerprint, old_weights, cache, prepared, pkey, targets, steps,
                      through, df["domain"].to_numpy(), progress, log)
    return ctx, folds


def _train_fold(ctx: _RunContext, k: int, parts: dict, budget: int | None) -> int | None:
    """Train fold ``k``'s steps not yet in its checkpoint, then write its history and R matrix: the number of
    steps trained, or None when ``budget`` (steps it may still train; None: no limit) ran out first."""
    fdir = ctx.out / "folds" / f"fold{k}"
    ckpt_path = fdir / "checkpoint.pt"
    model, settings = _fold_model(ctx, k)
    history, done, state = _read_checkpoint(ckpt_path, k, model)
    if done == len(ctx.steps) - 1 and (fdir / "R.csv").exists():
        return 0
    method = _fold_method(ctx, k, parts, fdir, model, settings, state)
    fold = _Fold(k, parts, fdir, model, method, history)
    trained = 0
    for s in range(done + 1, len(ctx.steps)):
        _train_step(ctx, fold, s)
        _save_checkpoint(ckpt_path, ctx.cfg, fold, s)
        trained += 1
        if budget is not None and trained >= budget:
            ctx.log(f"stopped after {trained} step(s) as asked; run again with the same --out to resume")
            return None
    write_csv(fdir / "history.csv", pd.DataFrame(history))
    fold_pred = pd.concat([read_back(fdir / f"predictions-step{s}.csv", pd.read_csv, _redo_fold(fdir, k))
                           for s in range(len(ctx.steps))])
    write_csv(fdir / "R.csv", M.r_matrix(fold_pred, ctx.order).rename_axis("trained_through").reset_index())
    return trained


def _fold_model(ctx: _RunContext, k: int):
    """Fold ``k``'s model, its head initialised from the fold's seed, and the method's settings; the first fold
    also checks the encoder weights against a resumed run's and writes the run's config."""
    import torch

    from .networks import build_model

    cfg = ctx.cfg
    with torch.random.fork_rng():  # the head's initialisation, seeded per fold
        torch.manual_seed(seed_of(cfg.seed, "init", k))
        model, weights_info = build_model(cfg.arch, cfg.weights)
    if k == 0:
        old_weights = ctx.old_weights
        if old_weights is not None and old_weights["loaded"] != weights_info["loaded"]:
            raise ProtocolError(f"{ctx.out} was started with encoder weights loaded={old_weights['loaded']} "
                                f"but now loaded={weights_info['loaded']}; use another --out")
        _write_config(ctx.out, cfg, ctx.order, ctx.df, weights_info, ctx.device, ctx.fingerprint)
    return model, cfg.settings(random_encoders=not weights_info["loaded"])


def _read_checkpoint(ckpt_path: Path, k: int, model) -> tuple[list, int, dict | None]:
    """``(history, last step done, state)`` of fold ``k``'s checkpoint, its weights loaded into ``model``;
    ``([], -1, None)`` without one."""
    import torch

    if not ckpt_path.exists():
        return [], -1, None
    state = read_back(ckpt_path, lambda p: _checkpoint(torch.load(p, map_location="cpu", weights_only=True)),
                      f"move it aside and run the same command again: fold {k} is trained again from "
                      "its start")
    model.load_state_dict(state["model"])
    return state["history"], state["step"], state


def _fold_method(ctx: _RunContext, k: int, parts: dict, fdir: Path, model, settings, state: dict | None):
    """The fold's views (and decoy pools, saved) on the run's device and the method's fold context over them,
    its state restored from the checkpoint ``state``."""
    cfg, device = ctx.cfg, ctx.device
    views, pools = _prepare_views(cfg, parts, k, ctx.cache, ctx.prepared, ctx.pkey)
    if pools is not None:
        save_pools(fdir / "pools.npz", pools)
    if device.type == "cuda":
        views, targets_d = views.to(device), ctx.targets.to(device)
    else:
        targets_d = ctx.targets
    model.to(device)
    method = fold_method(cfg, model, views=views, targets=targets_d, df=ctx.df, device=device, settings=settings,
                         trunk_cache=ctx.cache)
    if state is not None:
        method.load_state_dict(state.get("method", state))  # checkpoints before methods: the ER buffer
    return method


def _train_step(ctx: _RunContext, fold: _Fold, s: int) -> None:
    """Fit step ``s`` of the fold, keep what the method stores after it and write its test predictions
    (``predictions-step<s>.csv``); a warning when the model predicts the same scores for every test image."""
    from tqdm import tqdm

    cfg, k, parts, method = ctx.cfg, fold.k, fold.parts, fold.method
    mask = np.isin(ctx.domain_of, ctx.steps[s])
    train_idx, val_idx = parts["train"][mask[parts["train"]]], parts["val"][mask[parts["val"]]]
    name = ctx.through[s]
    ebar = tqdm(total=cfg.epochs, desc=f"fold {k + 1}/{cfg.folds} {name} ({s + 1}/{len(ctx.steps)})",
                unit="ep", disable=not ctx.progress, leave=False)

    def on_epoch(row, ebar=ebar):
        ebar.update(1)
        ebar.set_postfix(epoch=row["epoch"], val=f"{row['val_loss']:.4f}", best=f"{row['best_val']:.4f}")

    hist = method.fit(train_idx, val_idx, seed=seed_of(cfg.seed, "train", k, s), on_epoch=on_epoch)
    ebar.close()
    best = min(h["val_loss"] for h in hist)
    ctx.log(f"fold {k + 1}/{cfg.folds} {name}: {len(hist)} epochs, best val loss {best:.4f}")
    fold.history.extend({"fold": k, "step": s, "trained_through": name, **h} for h in hist)
    method.end_step(name, train_idx, np.random.default_rng(seed_of(cfg.seed, "buffer", k, s)))
    test = parts["test"]
    pred = method.predict(test)
    if len(test) > 1 and float(pred.std(0).max()) < CONSTANT_PREDICTION:
        ctx.log(f"WARNING: fold {k + 1} after {name}: the model predicts the same scores for every test "
                "image (its output does not depend on the input). With encoders from random weights and "
                "few training steps, BatchNorm's running statistics have not settled; train on more "
                "images or epochs, or use --weights imagenet.")
    write_csv(fold.fdir / f"predictions-step{s}.csv",
              prediction_frame(k, s, through=name, rows=ctx.df.iloc[test], pred01=pred))


def _save_checkpoint(ckpt_path: Path, cfg: RunConfig, fold: _Fold, s: int) -> None:
    """Write the fold's checkpoint after step ``s`` atomically: model, method state, history and seeds."""
    import torch

    k, model, method = fold.k, fold.model, fold.method
    state = {"step": s, "model": cpu_state(model.state_dict()), "method": method.state_dict(),
             "predictor": cpu_state(method.predictor_state() or {}), "history": fold.history,
             "rng": {"torch": torch.get_rng_state(), "train_seed": seed_of(cfg.seed, "train", k, s),
                     "buffer_seed": seed_of(cfg.seed, "buffer", k, s)}}
    write_with(ckpt_path, lambda tmp: torch.save(state, tmp))


def _write_config(out: Path, cfg: RunConfig, order, df, weights_info, device, fingerprint: dict) -> None:
    import torch
    import torchvision

    resolved = {
        "order": list(order), "weights": weights_info, "device": str(device),
        "method": {"name": cfg.method, "options": cfg.build_method().opts},
        "recipe": recipe(cfg),
        "precise_bn": cfg.settings(random_encoders=not weights_info["loaded"]).precise_bn,
        "images_per_domain": {d: int(n) for d, n in df["domain"].value_counts().reindex(order).items()},
        "versions": {"python": platform.python_version(), "torch": str(torch.__version__),
                     "torchvision": str(torchvision.__version__)},
        "command": " ".join(sys.argv),
    }
    write_text(out / "config.yaml", yaml.safe_dump({"config": cfg.to_dict(), "resolved": resolved,
                                                    "fingerprint": fingerprint}, sort_keys=False))


def recipe(cfg: RunConfig) -> dict:
    """The training recipe a run used, in words (``resolved.recipe`` of config.yaml): early stopping and,
    for ER, how its buffer refills and when its mix is drawn (``--opt refill``, ``--opt mix``)."""
    out = {"early_stopping": {"patience": cfg.patience, "min_delta": cfg.min_delta,
                              "restores_best": "when patience runs out and at the last epoch"}}
    if cfg.method == "er":
        opts = cfg.build_method().opts
        out["replay"] = {
            "buffer": cfg.buffer,
            "refill": {"kept": "kept: past domains downsampled from what the buffer kept",
                       "full": "full: past domains re-drawn from their whole training sets"}[opts["refill"]],
            "mix": {"epoch": "epoch: the replay mix drawn afresh every epoch",
                    "domain": "domain: the replay mix drawn once per domain, reshuffled every epoch"}[opts["mix"]]}
    return out


def finish_run(out: Path, cfg: RunConfig, *, order: list[str], log=print) -> Path:
    """Gather the folds' files into predictions.csv / history.csv and compute the metrics."""
    steps = len(run_steps(cfg, order)[0])
    preds, hist = [], []
    for k in range(cfg.folds):
        fdir = out / "folds" / f"fold{k}"
        preds += [read_back(fdir / f"predictions-step{s}.csv", pd.read_csv, _redo_fold(fdir, k))
                  for s in range(steps)]
        hist.append(read_back(fdir / "history.csv", pd.read_csv, _redo_fold(fdir, k)))
    predictions = pd.concat(preds, ignore_index=True)
    write_csv(out / "predictions.csv", predictions)
    write_csv(out / "history.csv", pd.concat(hist, ignore_index=True))
    write_metrics(out, predictions, order=order, mode=cfg.mode)
    log(f"wrote {out}: predictions.csv, metrics.json, metrics.csv, history.csv, folds/")
    return out


def write_metrics(out: Path, predictions: pd.DataFrame, *, order: list[str], mode: str = "image",
                  name: str = "metrics") -> dict:
    summary = M.summarise(predictions, order, mode)
    write_text(out / f"{name}.json", json.dumps(summary, indent=1))
    write_csv(out / f"{name}.csv", M.summary_table(summary))
    return summary


def run_steps(cfg: RunConfig, order: list[str]) -> tuple[list[list[str]], list[str]]:
    """The steps of a run (domains trained in each) and what each step is called (trained_through)."""
    if cfg.method_class().joint:
        return [list(order)], ["joint"]
    return [[d] for d in order], list(order)


def fold_method(cfg: RunConfig, model, *, views, targets, df, device, settings, trunk_cache=None):
    """The run's method, started on a fold: with ``--freeze-blocks`` it trains the tail on the
    frozen blocks' outputs (computed once per fold; with ``trunk_cache``, a cache folder, kept there
    for other runs and folds of the same views), otherwise the whole model on the views."""
    from .methods import FoldContext

    k = cfg.freeze_blocks

    def wrap(m):
        return Tail(m, k) if k else m

    def to_inputs(v, m):
        return trunk_outputs(m, v, k=k, device=device) if k else v

    if k and trunk_cache is not None:
        inputs = cached_trunk_outputs(model, views, k=k, device=device, cache=trunk_cache)
    else:
        inputs = to_inputs(views, model)
    method = cfg.build_method()
    method.start_fold(FoldContext(model=model, learner=wrap(model), inputs=inputs, views=views,
                                  targets=targets, rows=df, device=device, settings=settings,
                                  buffer_size=cfg.buffer, amp=cfg.amp, wrap=wrap, to_inputs=to_inputs))
    return method
