"""What an encoder's pooled features carry: ridge regression from frozen MobileNetV2 features to the
ratings, beside the same ridge on ground-truth mask geometry; and where the labels' variance comes from.

Usage: python scripts/linear_probe.py RUN [RUN ...] [--weights W[,W ...]] [--folds 0,1,2] [--out FILE]

Each RUN is a finished ``edd-sim train`` run (its data, splits and views are reused, read only: a views
file in the cache whose key is not the run's is rebuilt in memory). ``--weights`` is ``run`` (default:
each run's own ``weights``), ``sim``, a weights file or a ``pretrain`` checkpoint; several, comma-separated,
probe every run with each (the table's *encoder* column names them). Per fold (default every
fold of the run) it fits scikit-learn's RidgeCV on the fold's training + validation images (all domains at
once) and scores the test images: for a dual run the globally pooled features of the social view, of the
environmental view and of both, for a single run those of its one view (the full image), each after
blocks 14 and 19; the mask geometry of the ground-truth masks with the domain; the domain alone. Every row
gives the test RMSE and the fraction of the gap from the no-image floor (the training mean) to the
noise-free ceiling (the sidecars' expected scores) it closes, mean (SD over folds). This is a diagnostic,
not the protocol: joint, linear, frozen.

Then, per rendered dataset of the runs and per action, the Shapley split of R2 of the noise-free label on
the norm model's additive parts (:func:`label_parts`), beside what MannersDB's derived figures
(``assets/norms``) give for the real ratings (:func:`real_split`). ``--out`` writes both tables as the
results file ``linear-probe`` (:mod:`edd_sim.results`).
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import torch
from sklearn.linear_model import RidgeCV

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edd_sim import results  # noqa: E402
from edd_sim.constants import ACTIONS  # noqa: E402
from learners.networks import build_model  # noqa: E402
from learners.protocol import RunConfig, load_config, load_inputs, seed_of  # noqa: E402
from learners.references import geometry_features, with_domain  # noqa: E402
from learners.runner import views_file  # noqa: E402
from learners.weights import features_state, resolve  # noqa: E402

DEPTHS = (14, 19)
CODE = ("scripts/linear_probe.py", "learners/references.py", "edd_sim/views/decomposition.py",
        "edd_sim/labels", "scenes", "assets/norms", "assets/weights")
VIEW_ROWS = {"dual": {"social view": (0,), "environment view": (1,), "both views": (0, 1)},
             "single": {"full image": (0,)}}


# ---------------------------------------------------------------- the run's inputs
def resolved(run: Path, cfg: RunConfig) -> RunConfig:
    """``cfg`` with a relative ``data`` / ``cache`` resolved against the nearest ancestor of ``run`` that holds
    them (runs record the paths as given on the command line)."""
    def locate(path: str | None) -> str | None:
        if not path or Path(path).is_absolute():
            return path
        for base in (Path.cwd(), *run.resolve().parents):
            if (base / path).exists():
                return str(base / path)
        return path

    return RunConfig.from_dict({**cfg.to_dict(), "data": locate(cfg.data), "cache": locate(cfg.cache)})


def encoder_state(weights: str) -> dict:
    path = Path(weights)
    if weights != "sim" and path.is_file():
        state = torch.load(path, map_location="cpu", weights_only=True)
        state = state.get("model", state)  # a pretrain checkpoint: take the encoder's part
        return {k[len("features."):]: v for k, v in state.items() if k.startswith("features.")} or state
    return features_state(resolve(weights))


def fold_parts(run: Path, df: pd.DataFrame, fold: int) -> dict[str, np.ndarray]:
    """Row positions in ``df`` of the fold's train, val and test images, in splits.csv's order."""
    splits = pd.read_csv(run / "splits.csv", dtype={"image_id": str})
    splits = splits[splits["fold"] == fold]
    position = {image_id: n for n, image_id in enumerate(df["image_id"].astype(str))}
    return {part: np.array([position[i] for i in splits.loc[splits["part"] == part, "image_id"]])
            for part in ("train", "val", "test")}


def prepared_images(cfg: RunConfig, df: pd.DataFrame):
    """(the images at the run's size, their key): the cache's file when it is there, else read in memory."""
    from edd_sim.views.decomposition import Prepared, dataset_key, prepare

    key = dataset_key(df, "gt", tuple(cfg.size))
    path = Path(cfg.cache or "") / f"prepared-{key}.npz"
    if cfg.cache and path.is_file():
        prepared = Prepared.load(path)
        if list(prepared.image_ids) == list(df["image_id"]):
            return prepared, key
    return prepare(df, size=tuple(cfg.size), workers=cfg.workers), key


def fold_views(cfg: RunConfig, run: Path, prepared, pkey: str, parts: dict, fold: int) -> np.ndarray:
    """The fold's views as training made them: the cached file if its key is this run's, else decomposed."""
    from edd_sim.io import stored_npy
    from edd_sim.views.decomposition import STRATEGIES, box_pools, decompose, views_key

    pools = box_pools(prepared, parts["train"]) if STRATEGIES.get(cfg.strategy).uses_pool else None
    seed = seed_of(cfg.seed, "decoys")
    key = views_key(prepared, cfg.strategy, pools=pools, m=cfg.decoys, seed=seed, key=pkey)
    stored = stored_npy(views_file(cfg, fold, Path(cfg.cache or run / "cache")), key, mmap_mode="r")
    if stored is not None:
        return np.asarray(stored)
    return decompose(prepared, cfg.strategy, pools=pools, m=cfg.decoys, seed=seed).numpy()


# ---------------------------------------------------------------- features and ridge
@torch.no_grad()
def pooled(encoder, normalise, views: np.ndarray, depths=DEPTHS, batch: int = 64) -> dict[int, np.ndarray]:
    """depth -> N x channels globally pooled features of one view (uint8 N x 3 x H x W) after that many blocks."""
    out = {d: [] for d in depths}
    for lo in range(0, len(views), batch):
        h = normalise(torch.from_numpy(np.ascontiguousarray(views[lo : lo + batch])))
        for b, block in enumerate(encoder.features[: max(depths)]):
            h = block(h)
            if b + 1 in out:
                out[b + 1].append(h.mean((2, 3)))
    return {d: torch.cat(v).numpy() for d, v in out.items()}


class FeatureCache:
    """Pooled features per view, kept by the view's pixels (a view the same in every fold is encoded once)."""

    def __init__(self, model):
        self.model, self.store = model, {}

    def __call__(self, views: np.ndarray) -> dict[int, np.ndarray]:
        key = hashlib.sha1(np.ascontiguousarray(views).data).hexdigest()
        if key not in self.store:
            self.store[key] = pooled(self.model.encoders()[0], self.model.normalise, views)
        return self.store[key]


def ridge_rmse(x: np.ndarray, y: np.ndarray, train: np.ndarray, test: np.ndarray) -> float:
    mu, sd = x[train].mean(0), x[train].std(0) + 1e-6
    x = (x - mu) / sd
    model = RidgeCV(alphas=np.logspace(-1, 5, 13)).fit(x[train], y[train])
    return float(np.sqrt(((np.clip(model.predict(x[test]), 1, 5) - y[test]) ** 2).mean()))


def expected_scores(df: pd.DataFrame) -> np.ndarray | None:
    """N x 9 noise-free expected labels of the sidecars (rendered data only), else None."""
    if "scene_path" not in df or df["scene_path"].isna().any():
        return None
    return np.array([[json.loads(Path(p).read_text())["expected"][a] for a in ACTIONS] for p in df["scene_path"]])


# ---------------------------------------------------------------- one run
def probe_fold(cfg, df, parts: dict, views: np.ndarray, fixed: dict, expected, features: FeatureCache
               ) -> dict[str, float]:
    """Row name -> the fold's test RMSE (its ``parts``, its ``views``, one encoder's ``features``), with the
    floor and the ceiling."""
    train, test = np.concatenate([parts["train"], parts["val"]]), parts["test"]
    y = df[list(ACTIONS)].to_numpy(np.float32)
    per_view = [features(views[:, v]) for v in range(views.shape[1])]
    out = {"no-image floor (train mean)": float(np.sqrt(((y[test] - y[train].mean(0)) ** 2).mean()))}
    if expected is not None:
        out["noise-free ceiling (norm model)"] = float(np.sqrt(((expected[test] - y[test]) ** 2).mean()))
    for d in DEPTHS:
        for name, which in VIEW_ROWS[cfg.arch].items():
            out[f"{name}, block {d}"] = ridge_rmse(np.concatenate([per_view[v][d] for v in which], 1), y, train, test)
    for name, x in fixed.items():
        out[name] = ridge_rmse(x, y, train, test)
    return out


def probe_run(run: Path, weights: list[str], folds: list[int] | None, log=print):
    """(the run's config, its images, weights -> one row per fold with each probe row's test RMSE): the run's
    inputs and each fold's views made once, probed with each encoder of ``weights`` on ``folds`` (those the
    run has; default: all of them)."""
    cfg = resolved(run, load_config(run))
    folds = range(cfg.folds) if folds is None else [k for k in folds if k < cfg.folds]
    df, order, _ = load_inputs(cfg)
    features = {}
    for w in weights:
        model, _ = build_model(cfg.arch, "none")
        state = encoder_state(cfg.weights if w == "run" else w)
        for encoder in model.encoders():
            encoder.features.load_state_dict(state)
        features[w] = FeatureCache(model.eval())
    prepared, pkey = prepared_images(cfg, df)
    domains = with_domain(np.zeros((len(df), 0), np.float32), df["domain"], order)
    fixed = {"mask geometry (GT masks)": with_domain(geometry_features(df), df["domain"], order),
             "domain only (no image)": domains}
    expected = expected_scores(df)
    rows = {w: [] for w in weights}
    for k in folds:
        parts = fold_parts(run, df, k)
        views = fold_views(cfg, run, prepared, pkey, parts, k)
        for w in weights:
            rows[w].append({"fold": k, **probe_fold(cfg, df, parts, views, fixed, expected, features[w])})
        log(f"{run}: fold {k} done")
    return cfg, df, {w: pd.DataFrame(r) for w, r in rows.items()}


def mean_sd(values) -> str:
    values = np.asarray(values, float)
    sd = values.std(ddof=1) if len(values) > 1 else float("nan")
    return f"{values.mean():.3f} ({sd:.3f})" if not math.isnan(sd) else f"{values.mean():.3f}"


def encoder_name(weights: str, cfg: RunConfig) -> str:
    """What the probe's encoder is called in the table: the run's weights for ``run``, a file's name without its
    suffix (a pretrain checkpoint's folder), ``sim`` as given."""
    chosen = cfg.weights if weights == "run" else weights
    path = Path(chosen)
    return path.parent.name if path.name == "checkpoint.pt" else path.stem if path.suffix else chosen


def run_rows(name: str, cfg: RunConfig, folds: pd.DataFrame, *, encoder: str) -> list[list[str]]:
    """Table rows of one run: per probe row the RMSE and the gap closed, mean (SD over folds)."""
    floor = folds["no-image floor (train mean)"].to_numpy()
    ceiling = folds.get("noise-free ceiling (norm model)")
    size = f"{cfg.size[1]}x{cfg.size[0]}"
    rows = []
    for column in [c for c in folds.columns if c != "fold"]:
        rmse = folds[column].to_numpy()
        gap = mean_sd((floor - rmse) / (floor - ceiling.to_numpy())) if ceiling is not None else "--"
        rows.append([name, size, f"{cfg.arch} {cfg.strategy}", encoder, column, mean_sd(rmse), gap])
    return rows


# ---------------------------------------------------------------- where the labels' variance comes from
PART_NAMES = ("people & pets", "work radius", "music", "domain terms (on people)", "domain offsets")


def label_parts(df: pd.DataFrame) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The norm model's additive parts of each rendered image's score (name -> N x 9) and its noise-free label.

    Score before clipping = intercept + people & pets (the home ridge's terms on the people, children and
    pets around the robot: every encoded feature but the two below) + work radius (the robot's drawn
    work circle) + music (not in the image) + domain terms (the domain's terms, all readings of the people:
    seated people, people per 10 m2, people near the robot, a meeting) + domain offsets (the room as such:
    the domain's constant shifts). The label is the sidecar's ``expected`` (the score clipped and passed
    through the raters' response model).
    """
    from edd_sim.labels.norm_model import INPUT_COLUMN, SCENE_TYPE, default_model, modifier_shift, raw_inputs
    from edd_sim.scene.spec import Norms, get_spec

    model = default_model()
    group = {"Robot work radius": "work radius", "Music playing?": "music"}
    columns = np.array([group.get(f, "people & pets") for f in model.encoded_features])
    arrow = np.array([SCENE_TYPE[a] == "arrow" for a in ACTIONS])
    parts = {p: np.zeros((len(df), len(ACTIONS))) for p in PART_NAMES}
    expected = np.zeros((len(df), len(ACTIONS)))
    for n, (path, domain) in enumerate(zip(df["scene_path"], df["domain"])):
        scene, norms = json.loads(Path(path).read_text()), get_spec(domain).norms
        x = raw_inputs(scene["features"])
        circle = model.encode_inputs(x)[0]
        x[:, INPUT_COLUMN["Robot work radius"]] = 0.0
        encoded = np.where(arrow[:, None], model.encode_inputs(x)[0][None], circle[None])  # 9 x features
        for p in PART_NAMES[:3]:
            parts[p][n] = (encoded * model.coefs)[:, columns == p].sum(1)
        parts["domain terms (on people)"][n] = modifier_shift(scene["features"], scene["scene_terms"], Norms({}, norms.terms))
        parts["domain offsets"][n] = [norms.offsets.get(a, 0.0) for a in ACTIONS]
        expected[n] = [scene["expected"][a] for a in ACTIONS]
    return parts, expected


def r2(x: np.ndarray, y: np.ndarray) -> float:
    """R2 of the least-squares fit of ``y`` on the columns of ``x`` with an intercept."""
    design = np.column_stack([np.ones(len(y)), x])
    residual = y - design @ np.linalg.lstsq(design, y, rcond=None)[0]
    return 1.0 - residual.var() / y.var() if y.var() > 0 else 0.0


def shapley_r2(parts: list[np.ndarray], y: np.ndarray) -> tuple[list[float], float]:
    """(each part's Shapley share of the R2 of ``y`` on all parts, that R2): the shares sum to the R2."""
    k = len(parts)
    value = {s: r2(np.column_stack([parts[i] for i in s]) if s else np.zeros((len(y), 0)), y)
             for r in range(k + 1) for s in itertools.combinations(range(k), r)}
    shares = []
    for i in range(k):
        share = 0.0
        for s, v in value.items():
            if i not in s:
                with_i = tuple(sorted((*s, i)))
                share += math.factorial(len(s)) * math.factorial(k - len(s) - 1) / math.factorial(k) * (value[with_i] - v)
        shares.append(share)
    return shares, value[tuple(range(k))]


MANNERSDB_RATERS = 14.7  # MannersDB's mean raters per scene (shared/norms/README.md)
MANNERSDB_MUSIC = 0.09  # share of MannersDB scenes with music playing (shared/norms/mannersdb-features.md)


def real_split(action: str) -> list[float]:
    """MannersDB (one living room, real ratings) for one action: the ridge's CV R2 on the scene means, the
    reliable share of the scene means' variance (1 - within-scene variance / (mean raters x variance of the
    means)), the R2 over that share, and music's share (its coefficient's variance at 9 % of scenes, music
    independent of the layout) of the means' variance; then the variance of the scene means."""
    from edd_sim.labels.norm_model import MANNERSDB_ACTIONS, SCENE_TYPE, norms_dir

    name, scene_type = MANNERSDB_ACTIONS[action], SCENE_TYPE[action]
    fitted = json.loads((norms_dir() / "home-ridge-reencoded.json").read_text())
    noise = json.loads((norms_dir() / "home-ridge-normalised.json").read_text())["rater_noise"][name]
    within, between = noise["by_scene_type"][scene_type], noise["sd_of_scene_means"][scene_type]
    reliable = 1.0 - within**2 / (MANNERSDB_RATERS * between**2)
    cv_r2 = fitted["fit"][name]["cv_r2"]
    music = fitted["actions_by_scene_type"][scene_type][name]["coef"]["Music playing?"]
    return [cv_r2, reliable, cv_r2 / reliable, music**2 * MANNERSDB_MUSIC * (1 - MANNERSDB_MUSIC) / between**2,
            between**2]


SPLIT_COLUMNS = ("data", "action", "label SD", "noise-free share of the label's variance",
                 *(f"{p} (Shapley share)" for p in PART_NAMES), "R2 on all parts", "between-domain share",
                 "MannersDB: ridge CV R2", "MannersDB: reliable share", "MannersDB: R2 / reliable share",
                 "MannersDB: music share")


def split_rows(name: str, df: pd.DataFrame) -> list[list[str]]:
    """Per action: the rendered data's label SD, the noise-free label's share of its variance, the parts'
    Shapley shares of the noise-free label's variance, their R2, the between-domain share, and MannersDB's;
    then the nine actions pooled, each weighted by its noise-free variance (MannersDB's by its scene means')."""
    parts, expected = label_parts(df)
    y = df[list(ACTIONS)].to_numpy(float)
    cells, weights = [], []
    for a, action in enumerate(ACTIONS):
        shares, total = shapley_r2([parts[p][:, a] for p in PART_NAMES], expected[:, a])
        means = pd.Series(expected[:, a]).groupby(df["domain"].to_numpy()).transform("mean").to_numpy()
        noise_free = 1.0 - ((y[:, a] - expected[:, a]) ** 2).mean() / y[:, a].var()
        *real, real_var = real_split(action)
        cells.append([y[:, a].var(), noise_free, *shares, total, means.var() / expected[:, a].var(), *real])
        weights.append((expected[:, a].var(), real_var))
    cells, (w, w_real) = np.array(cells), np.array(weights).T
    pooled = [cells[:, 0].mean(), w.sum() / cells[:, 0].sum(), *(w @ cells[:, 2:-4] / w.sum()),
              *(w_real @ cells[:, -4:] / w_real.sum())]
    pooled[-2] = pooled[-4] / pooled[-3]  # the pooled R2 over the pooled reliable share
    rows = [[name, action, f"{math.sqrt(c[0]):.2f}", *(f"{v:.2f}" for v in c[1:])] for action, c in zip(ACTIONS, cells)]
    return rows + [[name, "all nine (weighted)", f"{math.sqrt(pooled[0]):.2f}", *(f"{v:.2f}" for v in pooled[1:])]]


# ---------------------------------------------------------------- the command
PROBE_COLUMNS = ("run", "size", "arch", "encoder", "row", "test RMSE", "gap closed")


def print_table(table: dict) -> None:
    print(" | ".join(table["columns"]))
    for row in table["rows"]:
        print(" | ".join(row))
    print()


def run_name(run: Path) -> str:
    """The run folder's name under its sweep or demo folder (``demo/edd-cl``, ``calibration/paper_edd-cl_s51``)."""
    parts = run.resolve().parts
    return f"{parts[-3]}/{parts[-1]}" if len(parts) >= 3 and parts[-2] == "runs" else str(run)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--weights", default="run", help="run (each run's own), sim, a file or a pretrain checkpoint; "
                        "several comma-separated: each run probed with each")
    parser.add_argument("--folds", default="", help="comma-separated folds (default: every fold of each run)")
    parser.add_argument("--out", type=Path, default=None, help="write the results file here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    recorder = results.start("linear-probe", code=CODE)
    wanted = [int(k) for k in args.folds.split(",")] if args.folds else None
    probe, datasets = [], {}
    for run in args.runs:
        cfg, df, by_weights = probe_run(run, args.weights.split(","), wanted)
        for weights, table in by_weights.items():
            probe += run_rows(run_name(run), cfg, table, encoder=encoder_name(weights, cfg))
        datasets[cfg.data] = df
    folds_text = f"folds {args.folds}" if args.folds else "every fold"
    tables = {"probe": results.table(PROBE_COLUMNS, probe, (
        f"RidgeCV on frozen pooled features ({args.weights} weights), fitted on each fold's training + validation "
        f"images of all domains at once, scored on its test images; {folds_text} of each run (a run with fewer has "
        "its own); mean (SD over folds). Gap closed: (floor - RMSE) / (floor - ceiling) per fold."))}
    split = [row for data, df in datasets.items() if "scene_path" in df and df["scene_path"].notna().all()
             for row in split_rows(Path(data).name, df)]
    tables["label-split"] = results.table(SPLIT_COLUMNS, split, (
        "Shapley split of the R2 of each image's noise-free label (the sidecar's expected score) on the norm model's "
        "additive parts (scripts/linear_probe.py label_parts), over all images of the dataset; the shares sum to the "
        "R2 on all parts (below 1: the clipping and the raters' response model). MannersDB: one living room, so no "
        "room part; its ridge's CV R2 on the real scene means (people, pets, the work radius, music), the reliable "
        "share of those means' variance (14.7 raters per scene on average), and music's share at 9 % of scenes. "
        "All nine: each action weighted by its noise-free label variance (MannersDB: its scene means' variance), so "
        "the shares are of the floor-to-ceiling gap in squared error; the label SD there is the root mean variance."))
    for table in tables.values():
        print_table(table)
    if args.out:
        print(f"wrote {recorder.write(args.out, tables, {})}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
