"""Finished runs: their predictions and order, each fold's final model, predictions on other data."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from edd_sim.data.dataset import load_dataset
from edd_sim.devices import device as torch_device, torch_threads
from edd_sim.guard import output_lock

from .protocol import (MODES, ProtocolError, RunConfig, load_config, load_pools, prediction_frame, read_run_yaml,
                       seed_of, write_csv)
from .runner import write_metrics


def read_predictions(run: str | Path) -> pd.DataFrame:
    path = Path(run) / "predictions.csv"
    if not path.exists():
        raise ProtocolError(f"{run}: no predictions.csv (the run has not finished; run train again to resume)")
    return pd.read_csv(path)


def run_order(run: str | Path) -> list[str]:
    return read_run_yaml(run)["resolved"]["order"]


# ---------------------------------------------------------------- evaluation of a finished run
def load_fold_model(run: str | Path, k: int, *, cfg: RunConfig | None = None, device="cpu"):
    """Fold k's model after its last completed step."""
    import torch

    from .networks import build_model

    cfg = cfg or load_config(run)
    path = Path(run) / "folds" / f"fold{k}" / "checkpoint.pt"
    if not path.exists():
        raise ProtocolError(f"{path}: missing (the fold has not trained yet)")
    state = torch.load(path, map_location="cpu", weights_only=True)
    model, _ = build_model(cfg.arch, "none")
    model.load_state_dict(state.get("predictor") or state["model"])  # methods that predict with another network
    return model.to(device), state


def predict_with_run(run: str | Path, df: pd.DataFrame, *, detections=None, detections_id: str = "gt",
                     progress: bool = False) -> pd.DataFrame:
    """Predictions of each fold's final model on the images of ``df``.

    Images the run trained or validated on in a fold are left out of that fold
    (so evaluating on the run's own data reproduces its test predictions). Decoy
    pools: the run's pools for its domains, the evaluated images' own boxes for
    other domains. Usable with any Detections (e.g. corrupted masks).
    """
    from edd_sim.views.decomposition import box_pools, check_detections, decompose, STRATEGIES, prepare_cached

    from .train import predict

    run = Path(run)
    cfg = load_config(run)
    check_detections(df, detections)
    device = torch_device(cfg.device)
    cache = Path(cfg.cache) if cfg.cache else run / "cache"
    prepared = prepare_cached(df, cache, detections=detections, detections_id=detections_id, size=tuple(cfg.size),
                              workers=cfg.workers)
    splits = pd.read_csv(run / "splits.csv")
    uses_pool = STRATEGIES.get(cfg.strategy).uses_pool
    own_pools = box_pools(prepared, np.arange(len(df))) if uses_pool else None
    frames = []
    for k in range(cfg.folds):
        model, state = load_fold_model(run, k, cfg=cfg, device=device)
        seen = set(splits[(splits["fold"] == k) & (splits["part"] != "test")]["image_id"])
        idx = np.flatnonzero(~df["image_id"].isin(seen).to_numpy())
        pools = None
        if uses_pool:
            pools = dict(own_pools)
            pools.update(load_pools(run / "folds" / f"fold{k}" / "pools.npz"))
        views = decompose(prepared, cfg.strategy, pools=pools, m=cfg.decoys, seed=seed_of(cfg.seed, "decoys"),
                          indices=idx)
        pred = predict(model, views, idx=np.arange(len(idx)), device=device, amp=cfg.amp)
        through = state["history"][-1]["trained_through"] if state["history"] else ""
        frames.append(prediction_frame(k, state["step"], through=through, rows=df.iloc[idx].reset_index(drop=True),
                                       pred01=pred))
    return pd.concat(frames, ignore_index=True)


def evaluate_run(run: str | Path, *, data: str | None = None, detections: str | None = None,
                 mode: str | None = None, log=print) -> dict:
    """Recompute a run's metrics from predictions.csv, or predict ``data`` with its final models.

    Without ``data`` writes ``metrics.json``/``metrics.csv`` (``metrics-<mode>.*`` for
    another PCC/CCC mode). With ``data`` writes ``eval/<name>/predictions.csv`` and
    its metrics.
    """
    from edd_sim.data.detections_io import load_detections

    run = Path(run)
    cfg = load_config(run)
    mode = mode or cfg.mode
    if mode not in MODES:
        raise ProtocolError(f"--mode {mode!r}: expected {' or '.join(MODES)}")
    order = run_order(run)
    with output_lock(run, "edd-sim evaluate"):
        if data is None:
            name = "metrics" if mode == cfg.mode else f"metrics-{mode}"
            summary = write_metrics(run, read_predictions(run), order=order, mode=mode, name=name)
            log(f"wrote {run / (name + '.json')} and {run / (name + '.csv')}")
            return summary
        df = load_dataset(data, robot=cfg.robot)
        dets, det_id = None, "gt"
        if detections:
            try:
                dets = load_detections(detections)
            except ValueError as exc:
                raise ProtocolError(f"--detections {exc}") from None
            det_id = f"{Path(detections).resolve()}:{os.stat(detections).st_mtime_ns}"
        with torch_threads(cfg.threads):
            predictions = predict_with_run(run, df, detections=dets, detections_id=det_id)
        eval_order = [d for d in order if d in set(df["domain"])] + sorted(set(df["domain"]) - set(order))
        dest = run / "eval" / Path(data).resolve().name
        write_csv(dest / "predictions.csv", predictions)
        summary = write_metrics(dest, predictions, order=eval_order, mode=mode)
        log(f"wrote {dest}: predictions.csv, metrics.json, metrics.csv")
        return summary
