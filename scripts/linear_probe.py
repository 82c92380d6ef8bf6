"""What an encoder's pooled features carry: ridge regression from frozen MobileNetV2 features to the
ratings, beside the same ridge on ground-truth mask geometry.

Usage: python scripts/linear_probe.py RUN [WEIGHTS] [--fold K]

RUN is a finished ``edd-sim train`` run (its data, splits and cached views are reused); WEIGHTS is
``sim`` (default), a weights file, or a ``pretrain`` checkpoint. For each depth (blocks 14 and 19)
it fits scikit-learn's RidgeCV on the globally pooled features of both views of the fold's
training + validation images (all domains at once) and prints the test RMSE against the no-image
floor (the training mean). This is a diagnostic, not the protocol: joint, linear, one fold.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from sklearn.linear_model import RidgeCV

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edd_sim.constants import ACTIONS  # noqa: E402
from learners.networks import build_model  # noqa: E402
from learners.protocol import load_config, load_inputs  # noqa: E402
from learners.references import geometry_features, with_domain  # noqa: E402
from learners.runner import views_file  # noqa: E402
from learners.weights import features_state, resolve  # noqa: E402

DEPTHS = (14, 19)


def encoder_state(weights: str) -> dict:
    path = Path(weights)
    if weights != "sim" and path.is_file():
        state = torch.load(path, map_location="cpu", weights_only=True)
        state = state.get("model", state)  # a pretrain checkpoint: take the encoder's part
        return {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")} or state
    return features_state(resolve(weights))


@torch.no_grad()
def pooled(model, views: torch.Tensor, depths=DEPTHS, batch: int = 64) -> dict[int, np.ndarray]:
    """depth -> N x (views x channels) globally pooled features after that many blocks."""
    out = {d: [] for d in depths}
    for lo in range(0, len(views), batch):
        per_depth = {d: [] for d in depths}
        for v, encoder in enumerate(model.encoders()):
            h = model.normalise(views[lo : lo + batch, v])
            for b, block in enumerate(encoder.features[: max(depths)]):
                h = block(h)
                if b + 1 in per_depth:
                    per_depth[b + 1].append(h.mean((2, 3)))
        for d in depths:
            out[d].append(torch.cat(per_depth[d], 1))
    return {d: torch.cat(v).numpy() for d, v in out.items()}


def ridge_rmse(x: np.ndarray, y: np.ndarray, train: np.ndarray, test: np.ndarray) -> float:
    mu, sd = x[train].mean(0), x[train].std(0) + 1e-6
    x = (x - mu) / sd
    model = RidgeCV(alphas=np.logspace(-1, 5, 13)).fit(x[train], y[train])
    return float(np.sqrt(((np.clip(model.predict(x[test]), 1, 5) - y[test]) ** 2).mean()))


def noise_free_rmse(df: pd.DataFrame, y: np.ndarray, test: np.ndarray) -> float | None:
    """Test RMSE of the norm model's noise-free expected scores (rendered data only), else None."""
    if "scene_path" not in df or df["scene_path"].isna().any():
        return None
    expected = np.array([[json.loads(Path(p).read_text())["expected"][a] for a in ACTIONS]
                         for p in df["scene_path"].to_numpy()[test]])
    return float(np.sqrt(((expected - y[test]) ** 2).mean()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("weights", nargs="?", default="sim")
    parser.add_argument("--fold", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(args.run)
    df, order, _ = load_inputs(cfg)
    splits = pd.read_csv(Path(args.run) / "splits.csv", dtype={"image_id": str})
    fold = splits[splits["fold"] == args.fold]
    position = {image_id: n for n, image_id in enumerate(df["image_id"].astype(str))}
    train = np.array([position[i] for i in fold.loc[fold["part"] != "test", "image_id"]])
    test = np.array([position[i] for i in fold.loc[fold["part"] == "test", "image_id"]])
    y = df[list(ACTIONS)].to_numpy(np.float32)
    model, _ = build_model(cfg.arch, "none")
    state = encoder_state(args.weights)
    for encoder in model.encoders():
        encoder.features.load_state_dict(state)
    model.eval()
    views = torch.from_numpy(np.array(np.load(views_file(cfg, args.fold, Path(cfg.cache or Path(args.run) / "cache")),
                                              mmap_mode="r")))
    floor = float(np.sqrt(((y[test] - y[train].mean(0)) ** 2).mean()))
    ceiling = noise_free_rmse(df, y, test)
    rows = {"mask geometry (GT masks)": with_domain(geometry_features(df), df["domain"], order)}
    rows |= {f"pooled after block {d}": x for d, x in pooled(model, views).items()}
    print(f"{args.run}, fold {args.fold}, weights {args.weights}: ridge on all domains at once; test RMSE of "
          f"the no-image floor {floor:.4f}" + (f", of the noise-free ceiling {ceiling:.4f}" if ceiling else ""))
    for name, x in rows.items():
        rmse = ridge_rmse(x, y, train, test)
        gap = f"  gap closed {(floor - rmse) / (floor - ceiling):.2f}" if ceiling else ""
        print(f"  {name:26s} dim {x.shape[1]:5d}  test RMSE {rmse:.4f}{gap}")


if __name__ == "__main__":
    main()
