"""Reference predictors that put a run's figures in scale, on the run's own splits and test images.

Every one returns ``predictions.csv`` rows (as :func:`learners.evaluation.read_predictions`)
for the same folds, steps and test images as the run, so the run's metrics code scores
them unchanged:

- ``floor`` -- *train mean (no image)*: at each step the mean training scores of the
  domains trained through so far. A model that does not beat it has not used the image.
- ``ceiling`` -- *norm model (noise-free)*: the sidecar's ``expected`` scores, the exact expectation of
  the label given the scene under the simulated raters' response model (:mod:`edd_sim.labels.raters`;
  in datasets made before it, the norm model's scores the raters' answers were drawn around);
  rendered data only. The rest is rater noise.
- ``oracle`` -- *perception oracle*: EDD's regression head trained, with the run's
  regime, replay buffer, splits and optimiser, on the 29 MannersDB features of each
  SceneConfig plus the domain: what perfect perception would give at this data size.
- ``geometry`` -- *mask geometry*: the same head on features read from the ground-truth
  instance masks alone (agents per class, the robot's box, the nearest agents' box
  offsets and sizes relative to the robot's box) plus the domain: how much of the
  ceiling the social view's layout carries without any pixels.

The two learned references train for up to 60 epochs per step whatever the run's
budget (they are cheap), so they say what the *data* allows, not the compute.
:func:`fraction_of_gap` turns a score into the fraction of the floor-to-ceiling gap
it closes.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES

from . import metrics as M
from edd_sim.errors import EddSimError, unknown

LABELS = {
    "floor": "train mean (no image)",
    "ceiling": "norm model (noise-free truth)",
    "oracle": "perception oracle (29 features)",
    "geometry": "mask geometry (GT masks)",
}
REFERENCE_EPOCHS = 60
_DIRECTION = [c for c in MANNERSDB_FEATURES if c.startswith("Direction")]
_DISTANCE = [c for c in MANNERSDB_FEATURES if c.startswith("Distance") or c == "Group radius"]
NEAREST = 3  # humans described one by one in the mask-geometry features


# ---------------------------------------------------------------- feature tables
def _scene(path: str) -> dict:
    return json.loads(Path(path).read_text())


def oracle_features(table: pd.DataFrame) -> np.ndarray:
    """N x F: the 29 MannersDB features of each SceneConfig, made learnable.

    Distances are capped at 10 m with an "absent" flag for MannersDB's 50 m sentinel;
    directions become (sin, cos), zero when absent (MannersDB's 1000).
    """
    rows = []
    for path in table["scene_path"]:
        f = _scene(path)["features"]
        row = []
        for name in MANNERSDB_FEATURES:
            v = float(f[name])
            if name in _DIRECTION:
                present = v < 999
                row += [math.sin(math.radians(v)) if present else 0.0, math.cos(math.radians(v)) if present else 0.0]
            elif name in _DISTANCE:
                row += [min(v, 10.0), float(v >= 49.99)]
            else:
                row.append(v)
        rows.append(row)
    return np.asarray(rows, np.float32)


def _box_features(box: np.ndarray | None, robot: np.ndarray, scale: float) -> list[float]:
    """Offset of a box's bottom centre from the robot's, in robot heights, its size ratio and presence."""
    if box is None:
        return [0.0, 0.0, 0.0, 0.0, 0.0]
    rx, ry = (robot[0] + robot[2]) / 2, robot[3]
    bx, by = (box[0] + box[2]) / 2, box[3]
    dx, dy = (bx - rx) / scale, (by - ry) / scale
    return [dx, dy, math.hypot(dx, dy), (box[3] - box[1]) / scale, 1.0]


def geometry_row(classes: list[str], boxes: np.ndarray, *, height: int, width: int) -> list[float]:
    """Mask-geometry features of one image's detections (classes, xyxy boxes in pixels)."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    counts = [float(sum(c == k for c in classes)) for k in ("human", "robot", "dog", "cat")]
    robots = [i for i, c in enumerate(classes) if c == "robot"]
    if not robots:
        return counts + [0.0] * (5 + 5 * (NEAREST + 1) + 3)
    robot = boxes[max(robots, key=lambda i: (boxes[i, 2] - boxes[i, 0]) * (boxes[i, 3] - boxes[i, 1]))]
    scale = max(robot[3] - robot[1], 1.0)
    robot_row = [(robot[0] + robot[2]) / 2 / width, robot[3] / height, (robot[2] - robot[0]) / width,
                 (robot[3] - robot[1]) / height, 1.0]

    def ranked(kinds) -> list[np.ndarray]:
        own = [boxes[i] for i, c in enumerate(classes) if c in kinds]
        return sorted(own, key=lambda b: _box_features(b, robot, scale)[2])

    humans, animals = ranked(("human",)), ranked(("dog", "cat"))
    near = []
    for k in range(NEAREST):
        near += _box_features(humans[k] if k < len(humans) else None, robot, scale)
    near += _box_features(animals[0] if animals else None, robot, scale)
    dists = [_box_features(b, robot, scale)[2] for b in humans]
    within = [float(sum(d <= r for d in dists)) for r in (1.0, 2.0, 4.0)]
    return counts + robot_row + near + within


def geometry_features(table: pd.DataFrame) -> np.ndarray:
    """N x F mask-geometry features from each rendered image's ground-truth instance map."""
    from edd_sim.data.dataset import gt_detections

    rows = []
    for row in table.to_dict("records"):
        det = gt_detections(row)
        rows.append(geometry_row(det.classes, det.boxes, height=det.shape[0], width=det.shape[1]))
    return np.asarray(rows, np.float32)


def with_domain(features: np.ndarray, domains, order: list[str]) -> np.ndarray:
    onehot = (np.asarray(domains)[:, None] == np.asarray(order)[None, :]).astype(np.float32)
    return np.concatenate([features, onehot], 1)


# ---------------------------------------------------------------- the head on features
def feature_head(n_features: int, mean: np.ndarray, std: np.ndarray):
    """EDD's regression head behind a fixed standardisation of its input features."""
    import torch
    from torch import nn

    from .networks import regression_head

    class FeatureHead(nn.Module):
        def __init__(self):
            super().__init__()
            self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
            self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))
            self.head = regression_head(n_features)

        def forward(self, x):
            return self.head((x - self.mean) / self.std)

    return FeatureHead()


def learned_reference(cfg, order: list[str], *, splits: pd.DataFrame, features: np.ndarray,
                      table: pd.DataFrame) -> pd.DataFrame:
    """predictions.csv of EDD's head trained on ``features`` (rows aligned with ``table``) with the
    regime, buffer (an ER run's refill and mix among them) and optimiser settings of ``cfg`` (a
    RunConfig) on ``splits`` (a run's splits.csv), up to 60 epochs per step."""
    import dataclasses

    import torch

    from .methods.er import ER
    from .protocol import prediction_frame, seed_of
    from .train import predict, train_step

    table = table.astype({"image_id": str}).reset_index(drop=True)
    position = {i: n for n, i in enumerate(table["image_id"])}
    x = torch.from_numpy(np.asarray(features, np.float32))
    y = torch.from_numpy((table[list(ACTIONS)].to_numpy(np.float32) - 1) / 4)
    settings = dataclasses.replace(cfg.settings(), epochs=max(cfg.epochs, REFERENCE_EPOCHS), precise_bn=False)
    steps = [order] if cfg.regime == "joint" else [[d] for d in order]
    through = ["joint"] if cfg.regime == "joint" else list(order)
    domain_of = table["domain"].to_numpy()
    frames = []
    for k in sorted(splits["fold"].unique()):
        part = {p: np.array([position[i] for i in splits[(splits["fold"] == k) & (splits["part"] == p)]["image_id"]],
                            np.int64) for p in ("train", "val", "test")}
        train_all = part["train"]
        # standardised with the fold's whole training part (feature statistics, no labels), also under CL
        mean, std = x[train_all].mean(0).numpy(), x[train_all].std(0).numpy() + 1e-3
        with torch.random.fork_rng():
            torch.manual_seed(seed_of(cfg.seed, "reference-init", k))
            model = feature_head(x.shape[1], mean, std)
        # ER's replay (with an ER run's refill and mix options) for every replay method's run
        replay = ER.hooks(cfg.buffer, cfg.build_method().opts if cfg.method == "er" else {}) \
            if cfg.regime == "cl" else None
        for s, step_domains in enumerate(steps):
            on = np.isin(domain_of, step_domains)
            train_idx, val_idx = part["train"][on[part["train"]]], part["val"][on[part["val"]]]
            if replay is not None:
                replay.new_domain()
            train_step(model, x, targets=y, train_idx=train_idx, val_idx=val_idx, settings=settings,
                       seed=seed_of(cfg.seed, "reference", k, s), device="cpu",
                       hooks=replay)
            if replay is not None:
                replay.end_step(through[s], train_idx, np.random.default_rng(seed_of(cfg.seed, "buffer", k, s)))
            pred = predict(model, x, idx=part["test"], device="cpu")
            frames.append(prediction_frame(k, s, through=through[s],
                                           rows=table.iloc[part["test"]].reset_index(drop=True), pred01=pred))
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------- the registry
def _floor(run: Path, table: pd.DataFrame) -> pd.DataFrame:
    from .evaluation import read_predictions, run_order
    from .protocol import load_config

    cfg, order = load_config(run), run_order(run)
    predictions = read_predictions(run)
    splits = pd.read_csv(run / "splits.csv", dtype={"image_id": str})
    scores = table.astype({"image_id": str}).set_index("image_id")[list(ACTIONS)]
    parts = []
    for (k, s), part in predictions.groupby(["fold", "step"], sort=True):
        seen = order if cfg.regime == "joint" else order[: s + 1]
        train = splits[(splits["fold"] == k) & (splits["part"] == "train") & splits["domain"].isin(seen)]
        parts.append(part.assign(**dict(zip(M.PRED, scores.loc[train["image_id"]].to_numpy(float).mean(0)))))
    return pd.concat(parts, ignore_index=True)


def _rendered(table: pd.DataFrame) -> bool:
    return "scene_path" in table and not table["scene_path"].isna().any() and all(table["scene_path"])


def _ceiling(run: Path, table: pd.DataFrame) -> pd.DataFrame | None:
    from .evaluation import read_predictions

    if not _rendered(table):
        return None
    expected = {}
    for image_id, path in zip(table["image_id"].astype(str), table["scene_path"]):
        scene = _scene(path)
        if "expected" not in scene:
            return None
        expected[image_id] = [scene["expected"][a] for a in ACTIONS]
    predictions = read_predictions(run)
    values = np.array([expected[i] for i in predictions["image_id"].astype(str)], float)
    return predictions.assign(**dict(zip(M.PRED, values.T)))


def _learned(make: Callable[[pd.DataFrame], np.ndarray], needs: str):
    def reference(run: Path, table: pd.DataFrame) -> pd.DataFrame | None:
        from .evaluation import run_order
        from .protocol import load_config

        if not _rendered(table) or needs not in _scene(table["scene_path"].iloc[0]):
            return None
        order = run_order(run)
        table = table[table["domain"].isin(order)].reset_index(drop=True)
        splits = pd.read_csv(run / "splits.csv", dtype={"image_id": str})
        features = with_domain(make(table), table["domain"], order)
        return learned_reference(load_config(run), order, splits=splits, features=features, table=table)

    return reference


LEARNED = ("oracle", "geometry")  # the references that train EDD's head (seconds each)
REFERENCES: dict[str, Callable[[Path, pd.DataFrame], pd.DataFrame | None]] = {
    "floor": _floor,
    "ceiling": _ceiling,
    "oracle": _learned(oracle_features, "features"),
    "geometry": _learned(geometry_features, "instances"),
}


def reference_predictions(run: str | Path, name: str, table: pd.DataFrame | None = None) -> pd.DataFrame | None:
    """predictions.csv rows of reference ``name`` on ``run``'s splits; None where it does not apply
    (the ceiling and learned references need rendered data's sidecars)."""
    from edd_sim.data.dataset import load_dataset

    from .protocol import load_config

    if name not in REFERENCES:
        raise EddSimError(unknown("reference", name, allowed=REFERENCES))
    run = Path(run)
    if table is None:
        cfg = load_config(run)
        table = load_dataset(cfg.data, robot=cfg.robot)
    return REFERENCES[name](run, table)


def reference_summaries(run: str | Path, *, names=("floor", "ceiling"), table: pd.DataFrame | None = None,
                        workers: int = 1) -> dict:
    """label -> :func:`learners.metrics.summarise` result of each applicable reference, cached in
    ``RUN/references/<name>.csv`` (the learned ones take a while: with ``workers`` > 1 those missing are
    trained side by side in worker processes, one torch thread each)."""
    from edd_sim.data.dataset import load_dataset

    from .evaluation import run_order
    from .protocol import load_config, write_csv

    run = Path(run)
    cfg, order = load_config(run), run_order(run)
    learned = [name for name in names if name in LEARNED and not _stored(run, name)]
    if workers > 1 and len(learned) > 1:
        from edd_sim.data.scene_jobs import worker_pool

        with worker_pool(workers) as pool:
            list(pool.map(_store_reference, [str(run)] * len(learned), learned))
    if table is None:
        table = load_dataset(cfg.data, robot=cfg.robot)
    out = {}
    for name in names:
        if _stored(run, name):
            predictions = pd.read_csv(_reference_file(run, name))
        else:
            predictions = reference_predictions(run, name, table)
            if predictions is None:
                continue
            write_csv(_reference_file(run, name), predictions)
        out[LABELS[name]] = M.summarise(predictions, order, cfg.mode)
    return out


def _reference_file(run: Path, name: str) -> Path:
    return run / "references" / f"{name}.csv"


def _stored(run: Path, name: str) -> bool:
    """Reference ``name`` of ``run`` is in its cache file, written after the run's predictions."""
    path = _reference_file(run, name)
    return path.exists() and path.stat().st_mtime >= (run / "predictions.csv").stat().st_mtime


def _store_reference(run: str, name: str) -> None:
    """Reference ``name`` of ``run`` into its cache file, on one torch thread (in a worker process)."""
    import torch

    from .protocol import write_csv

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        predictions = reference_predictions(run, name)
        if predictions is not None:
            write_csv(_reference_file(Path(run), name), predictions)
    finally:
        torch.set_num_threads(threads)


def fraction_of_gap(value: float, floor: float, ceiling: float) -> float:
    """(floor - value) / (floor - ceiling) for RMSE, (value - floor) / (ceiling - floor) for PCC/CCC:
    both are ``(value - floor) / (ceiling - floor)``. 0 = the floor, 1 = the ceiling."""
    gap = ceiling - floor
    return float("nan") if not gap else (value - floor) / gap


def _folds(summary: dict, metric: str, group: str = "overall") -> np.ndarray:
    return np.array([np.nan if v is None else v for v in summary["summary"][group][metric]["folds"]], float)


def gap_text(row: dict, metric: str) -> str:
    """A :func:`gap_row`'s fraction of the gap for ``metric`` as a table cell: ``mean (SD)``."""
    return f"{row[f'gap_{metric}']:.2f} ({row[f'gap_{metric}_sd']:.2f})"


def gap_row(summary: dict, floor: dict, *, ceiling: dict | None, metrics=("rmse", "pcc", "ccc")) -> dict:
    """Overall mean and SD over folds of each metric and, with a ceiling, of the fraction of the
    floor-to-ceiling gap it closes (per fold, with that fold's floor and ceiling): keys ``rmse``,
    ``rmse_sd``, ``gap_rmse``, ``gap_rmse_sd``, ... (``summary``s as :func:`learners.metrics.summarise`)."""
    row = {}
    for m in metrics:
        v = _folds(summary, m)
        row[m], row[f"{m}_sd"] = M.mean_sd(v)
        if ceiling is not None:
            gap = np.array([fraction_of_gap(x, f, c) for x, f, c in zip(v, _folds(floor, m), _folds(ceiling, m))])
            row[f"gap_{m}"], row[f"gap_{m}_sd"] = M.mean_sd(gap)
    return row
