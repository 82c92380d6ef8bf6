"""The paper's evaluation protocol: k-fold domain-stratified CV over a domain order.

For each fold: split every domain 80:20 into train and test (5 folds), hold out 25 %
of each domain's training part for validation, decompose all images once (the bbox
pool from the fold's training images of each domain), then train with the run's
continual-learning method (:mod:`learners.methods`; ``--method``, or the regime):

- ``cl`` = method ``er``: the domains in order, with the replay buffer (60 samples, 1:1 mixing);
- ``ft`` = method ``ft``: the domains in order, no replay;
- ``joint`` = method ``joint``: all domains at once (one step);
- any other method (DER++, EWC, LwF, DUCA, DARE++, FedLGR, a VLM) the same way.

After every step the model predicts every test image of every domain of the order.
Each step ends with an atomic checkpoint (model, the method's state, history, RNG states); a run
started again with the same ``--out`` resumes after the last completed step and
gives the same predictions as an uninterrupted run.

Run folder::

    config.yaml                 resolved config (+ weights status, dataset summary, versions)
    splits.csv                  fold, image_id, domain, part (train | val | test)
    folds/fold<k>/checkpoint.pt latest completed step (model, method state, history, RNG state)
    folds/fold<k>/predictions-step<s>.csv, history.csv, R.csv, pools.npz (bbox)
    cache/prepared-<key>.npz    images + reduced detections at the training size
    cache/views-<strategy>-fold<k>.npy  the fold's views (uint8 N x V x 3 x H x W) + .json key; one file
                                        (no -fold<k>) for strategies without a decoy pool
    cache/trunk-k<K>-<key>.npy                    frozen-trunk outputs of one view (--freeze-blocks K) + .json key

Rows stay in the dataset's order whatever the training order, so runs that differ only in their order
(or method, regime, recipe) have the same folds and can share one ``--cache`` folder: every file there is
reused only while its key matches.
    predictions.csv history.csv metrics.json metrics.csv

This module holds the run's config, the folds and the checks; the loop is in
:mod:`learners.runner` (``run_experiment``), finished runs in :mod:`learners.evaluation`; both import this
module, never the other way round.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import DOMAIN_ID, known_domains, load_dataset
from edd_sim.guard import check_robot
from edd_sim.devices import device
from edd_sim.io import write_with

from . import metrics as M
from .frozen import BLOCKS
from .train import TrainSettings
from edd_sim.errors import EddSimError

REGIMES = ("cl", "ft", "joint")


class ProtocolError(EddSimError):
    """Bad run input, raised before any training starts."""


@dataclass(frozen=True)
class RunConfig:
    """Everything a training run depends on (``edd-sim train``'s options); frozen, saved as config.yaml.

    Attributes:
        data: The dataset root (real or rendered; :func:`edd_sim.load_dataset`).
        regime: ``cl`` (replay), ``ft`` (no replay) or ``joint`` (all domains at once).
        arch: ``dual`` (EDD's two branches) or ``single``.
        strategy: The decomposition: ``bbox``, ``silhouette``, ``closeup`` or ``nodec``.
        order: A named domain order of ``scenes/sequences.yaml`` (ignored when ``domains`` is given).
        domains: An explicit domain order.
        folds: Cross-validation folds.
        epochs: Maximum epochs per domain.
        weights: The encoders' start: ``imagenet``, ``none``, ``sim`` (the shipped sim-pretrained
            encoder) or the path of an encoder file.
        detections: A Detections file to decompose with; None uses the ground-truth masks of
            rendered data.
        robot: Keep one robot's images (the paper: ``Pepper``); None keeps all.
        batch_size: Batch size.
        lr: Adam learning rate.
        warmup: Fraction of each domain's steps spent warming the learning rate up.
        clip: Gradient-norm clip.
        patience: Early-stopping patience (epochs).
        min_delta: The least drop of the validation loss (on the [0, 1] scale) that counts.
        amp: Mixed precision on CUDA.
        buffer: Replay buffer size (``cl``).
        decoys: Decoy boxes per image (``bbox``).
        val_fraction: Fraction of each training domain held out for early stopping.
        size: Training resolution (height, width).
        seed: Seed of the splits, the initialisation and the decoys.
        device: ``auto``, ``cpu`` or ``cuda[:N]``.
        workers: Threads reading images.
        threads: torch CPU threads (0: torch's default).
        cache: Folder for prepared images and views (None: ``RUN/cache``).
        mode: PCC/CCC computed per ``image`` (across actions) or per ``action``.
        precise_bn: Recompute BatchNorm statistics before each validation: ``auto`` (when the
            encoders start from random weights), ``on`` or ``off``.
        per_domain: Train on the first N images of each domain (0: all).
        freeze_blocks: MobileNetV2 blocks kept at their initial weights (0: none, as the paper).
        method: A continual-learning method (``edd-sim methods``); None takes the regime's
            (``cl``: er, ``ft``: ft, ``joint``: joint). A method sets the regime it belongs to.
        method_options: The method's options (``--opt KEY=VALUE``).
    """

    data: str
    regime: str = "cl"
    arch: str = "dual"
    strategy: str = "bbox"
    order: str | None = "default"  # a name in scenes/sequences.yaml, ignored when domains is given
    domains: tuple[str, ...] = ()  # explicit order
    folds: int = 5
    epochs: int = 60
    weights: str = "imagenet"  # imagenet | none | sim (shipped, sim-pretrained) | PATH
    detections: str | None = None  # a Detections file; None = ground-truth masks of rendered data
    robot: str | None = None
    batch_size: int = 32
    lr: float = 0.003
    warmup: float = 0.05
    clip: float = 1.0
    patience: int = 15
    min_delta: float = 0.003
    amp: bool = True
    buffer: int = 60
    decoys: int = 10
    val_fraction: float = 0.25
    size: tuple[int, int] = (144, 256)  # H, W
    seed: int = 42
    device: str = "auto"
    workers: int = 2
    threads: int = 0  # torch CPU threads; 0 = torch's default
    cache: str | None = None  # default: RUN/cache
    mode: str = "image"  # PCC/CCC mode: image | action
    precise_bn: str = "auto"  # auto (on when the encoders start from random weights) | on | off
    per_domain: int = 0  # train on the first N images of each domain (by reference number); 0 = all
    freeze_blocks: int = 0  # MobileNetV2 blocks kept at their initial weights (learners.frozen); 0 = the paper
    method: str | None = None  # a learners.methods name; None: the regime's (cl: er, ft: ft, joint: joint)
    method_options: dict = dataclasses.field(default_factory=dict)  # --opt KEY=VALUE of the method

    def __post_init__(self):
        from .methods import METHODS, REGIME_METHOD

        if self.method is None and self.regime in REGIME_METHOD:
            object.__setattr__(self, "method", REGIME_METHOD[self.regime])
        elif self.method in METHODS:  # the regime follows the method
            object.__setattr__(self, "regime", METHODS.get(self.method).regime)

    def method_class(self):
        from .methods import METHODS, MethodError

        try:
            return METHODS.get(self.method)
        except MethodError as exc:
            raise ProtocolError(f"--method: {exc}") from None

    def build_method(self):
        from .methods import MethodError, build_method

        try:
            return build_method(self.method, self.method_options)
        except MethodError as exc:
            raise ProtocolError(str(exc)) from None

    def settings(self, random_encoders: bool = False) -> TrainSettings:
        precise = self.precise_bn == "on" or (self.precise_bn == "auto" and random_encoders)
        return TrainSettings(self.lr, self.batch_size, self.epochs, self.warmup, self.clip, self.patience,
                             self.min_delta, self.amp, precise)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["domains"], d["size"] = list(self.domains), list(self.size)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RunConfig":
        d = dict(d)
        d["domains"], d["size"] = tuple(d.get("domains") or ()), tuple(d.get("size") or (144, 256))
        d["method_options"] = dict(d.get("method_options") or {})
        return cls(**d)




CONSTANT_PREDICTION = 1e-4  # SD over test images (0-1 scale) below which a model is said to ignore its input


def seed_of(*parts) -> int:
    """A 32-bit seed derived from the run seed and stage names (adding a stage changes no other)."""
    return zlib.crc32(json.dumps([str(p) for p in parts]).encode())


# ---------------------------------------------------------------- folds
def split_sizes(n: int, folds: int, val_fraction: float) -> tuple[int, int, int]:
    """Smallest (train, val, test) sizes over the folds for a domain of n images."""
    rest = n - math.ceil(n / folds)  # the smallest training part (largest test chunk)
    val = max(1, math.floor(val_fraction * rest + 0.5)) if rest else 0
    return rest - val, val, n // folds


def make_folds(domains, *, folds: int = 5, val_fraction: float = 0.25, seed: int = 42) -> list[dict[str, np.ndarray]]:
    """Per fold ``{"train", "val", "test"}`` row positions, stratified by domain.

    The test chunks are scikit-learn's ``StratifiedKFold`` (shuffled, ``random_state=seed``)
    with the domain as the stratum, so every domain is split ``folds`` ways; in fold k,
    ``val_fraction`` of each domain's remaining images (rounded half up, at least one) is
    held out for validation by ``train_test_split`` with a seed of its own per fold and domain.
    """
    from sklearn.model_selection import StratifiedKFold, train_test_split

    domains = np.asarray(domains)
    out = []
    for k, (rest, test) in enumerate(StratifiedKFold(folds, shuffle=True, random_state=seed)
                                     .split(np.zeros(len(domains)), domains)):
        train, val = [], []
        for domain in dict.fromkeys(domains):
            members = rest[domains[rest] == domain]
            n_val = max(1, math.floor(val_fraction * len(members) + 0.5))
            fit, held = train_test_split(members, test_size=n_val, random_state=seed_of(seed, "val", k, domain))
            train.append(fit)
            val.append(held)
        out.append({"train": np.sort(np.concatenate(train)), "val": np.sort(np.concatenate(val)), "test": np.sort(test)})
    return [{part: idx.astype(np.int64) for part, idx in f.items()} for f in out]


# ---------------------------------------------------------------- checks
def resolve_order(cfg: RunConfig) -> list[str]:
    if cfg.domains:
        order, where = list(cfg.domains), "--domains"
    else:
        from edd_sim.scene.spec import load_sequences

        try:
            orders = load_sequences()
        except FileNotFoundError as exc:
            raise ProtocolError(f"no domain orders: {exc.filename} is missing; pass --domains A,B,C") from None
        if cfg.order not in orders:
            raise ProtocolError(f"unknown order {cfg.order!r}; scenes/sequences.yaml has: {', '.join(orders)}")
        order, where = list(orders[cfg.order]), f"order {cfg.order!r}"
    if len(set(order)) != len(order):
        raise ProtocolError(f"{where} repeats a domain: {order}")
    known = known_domains()
    for d in order:
        if not DOMAIN_ID.match(d) or d not in known:
            raise ProtocolError(f"{where} names unknown domain {d!r}; known: {', '.join(sorted(known))}")
    return order


MODES = ("image", "action")


def check_settings(cfg: RunConfig) -> None:
    """The numeric and named settings, before the dataset is read: one ProtocolError naming the option."""
    def integer(name, value, low):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ProtocolError(f"{name} must be an integer of at least {low}, got {value!r}")

    def number(name, value, ok, allowed):
        if not isinstance(value, (int, float)) or not math.isfinite(value) or not ok(value):
            raise ProtocolError(f"{name} must be {allowed}, got {value!r}")

    integer("--epochs", cfg.epochs, 1)
    integer("--batch-size", cfg.batch_size, 2)  # BatchNorm needs two samples per batch
    integer("--patience", cfg.patience, 0)
    check_method(cfg)
    integer("--buffer", cfg.buffer, 1 if cfg.method_class().buffer else 0)
    integer("--decoys", cfg.decoys, 0)
    integer("--per-domain", cfg.per_domain, 0)
    integer("--freeze-blocks", cfg.freeze_blocks, 0)
    if cfg.freeze_blocks > BLOCKS:
        raise ProtocolError(f"--freeze-blocks must be at most {BLOCKS} (MobileNetV2 has {BLOCKS} feature blocks), "
                            f"got {cfg.freeze_blocks}")
    integer("--workers", cfg.workers, 1)
    integer("--threads", cfg.threads, 0)
    number("--lr", cfg.lr, lambda v: v > 0, "a positive finite number (the paper: 0.003)")
    number("warmup", cfg.warmup, lambda v: 0 <= v < 1, "in [0, 1)")
    number("clip", cfg.clip, lambda v: v > 0, "a positive finite number")
    number("--min-delta", cfg.min_delta, lambda v: v >= 0, "a finite number >= 0")
    if len(cfg.size) != 2 or not (16 <= cfg.size[1] <= 3840 and 16 <= cfg.size[0] <= 2160):
        raise ProtocolError(f"--size {'x'.join(map(str, cfg.size[::-1]))}: width must be 16-3840 and height "
                            "16-2160 pixels")
    if cfg.mode not in MODES:
        raise ProtocolError(f"--mode {cfg.mode!r}: expected {' or '.join(MODES)}")
    if cfg.robot is not None:
        try:
            check_robot(cfg.robot)
        except ValueError as exc:
            raise ProtocolError(str(exc)) from None
    device(cfg.device)


def check_method(cfg: RunConfig) -> None:
    """The method exists, its options are its own and valid, and it can do this run."""
    from .methods import MethodError

    if cfg.method is None:
        raise ProtocolError(f"unknown regime {cfg.regime!r}; allowed: {', '.join(REGIMES)} (or pass --method)")
    cls = cfg.method_class()
    try:
        cfg.build_method()
        cls.check(cfg)
    except MethodError as exc:
        raise ProtocolError(str(exc)) from None


def check_inputs(cfg: RunConfig, df: pd.DataFrame, order: list[str]) -> None:
    """Every bad input the issue lists, before any training."""
    from edd_sim.views.decomposition import STRATEGIES
    from .networks import ARCHS

    if cfg.regime not in REGIMES:
        raise ProtocolError(f"unknown regime {cfg.regime!r}; allowed: {', '.join(REGIMES)}")
    if cfg.arch not in ARCHS:
        raise ProtocolError(f"unknown architecture {cfg.arch!r}; allowed: {', '.join(ARCHS)}")
    try:
        strategy = STRATEGIES.get(cfg.strategy)
    except ValueError as exc:
        raise ProtocolError(str(exc)) from None
    if strategy.n_views != ARCHS[cfg.arch].n_views:
        raise ProtocolError(f"strategy {cfg.strategy!r} makes {strategy.n_views} view(s) but the {cfg.arch}-branch "
                            f"network takes {ARCHS[cfg.arch].n_views} (single-branch goes with --strategy nodec)")
    if cfg.folds < 2:
        raise ProtocolError(f"--folds must be at least 2, got {cfg.folds}")
    if cfg.precise_bn not in ("auto", "on", "off"):
        raise ProtocolError(f"--precise-bn {cfg.precise_bn!r}: expected auto, on or off")
    if not 0 < cfg.val_fraction < 1:
        raise ProtocolError(f"val_fraction must be in (0, 1), got {cfg.val_fraction}")
    counts = df["domain"].value_counts()
    for d in order:
        n = int(counts.get(d, 0))
        if n == 0:
            raise ProtocolError(f"domain {d!r} has no images in {cfg.data}"
                                f"{' for robot ' + repr(cfg.robot) if cfg.robot else ''}")
        train, val, test = split_sizes(n, cfg.folds, cfg.val_fraction)
        if min(train, val, test) < 1:
            raise ProtocolError(f"domain {d!r} has {n} images: too few for {cfg.folds} folds with a "
                                f"{cfg.val_fraction:.0%} validation hold-out (train {train}, val {val}, test {test})")
    scores = df[list(ACTIONS)].to_numpy(float)
    if not np.isfinite(scores).all():
        raise ProtocolError(f"{df['image_id'][~np.isfinite(scores).all(1)].iloc[0]}: NaN score")


def load_inputs(cfg: RunConfig):
    """(dataset rows of the order's domains, order, detections mapping or None), all checked."""
    from edd_sim.views.decomposition import DecompositionError, check_detections
    from edd_sim.data.detections_io import load_detections

    from .weights import WeightsError, check_weights

    check_settings(cfg)
    order = resolve_order(cfg)
    df = load_dataset(cfg.data, robot=cfg.robot)
    if cfg.per_domain:
        df = df.groupby("domain", sort=False).head(cfg.per_domain).reset_index(drop=True)
    check_inputs(cfg, df, order)
    # The dataset's row order, not the training order's: the folds (and with them views and trunk outputs)
    # are then the same for every order, so an order comparison is paired image for image.
    df = df[df["domain"].isin(order)].reset_index(drop=True)
    try:  # the file, its architecture and its pretraining card against this data
        check_weights(cfg.weights, df, order)
    except WeightsError as exc:
        raise ProtocolError(str(exc)) from None
    detections = None
    if cfg.detections:
        try:
            detections = load_detections(cfg.detections)
        except (OSError, ValueError) as exc:
            raise ProtocolError(f"--detections {exc}") from None
    try:
        check_detections(df, detections)
    except DecompositionError as exc:
        raise ProtocolError(str(exc)) from None
    return df, order, detections


# ---------------------------------------------------------------- files
def write_csv(path: Path, df: pd.DataFrame) -> None:
    write_with(Path(path), lambda tmp: df.to_csv(tmp, index=False))


def write_text(path: Path, text: str) -> None:
    write_with(Path(path), lambda tmp: Path(tmp).write_text(text))


def read_run_yaml(run: str | Path) -> dict:
    """A run's ``config.yaml`` as written by ``train`` (``config``, ``resolved``, ``fingerprint``), checked."""
    path = Path(run) / "config.yaml"
    if not path.exists():
        raise ProtocolError(f"{run}: not a run folder (no config.yaml)")
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        raise ProtocolError(f"{path}: not readable YAML ({where}{getattr(exc, 'problem', None) or exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("config"), dict) \
            or not isinstance(data.get("resolved"), dict) or not isinstance(data["resolved"].get("order"), list):
        raise ProtocolError(f"{path}: not a run's config.yaml (expected 'config' and 'resolved' with the order, "
                            "as `edd-sim train` writes them)")
    return data


def load_config(run: str | Path) -> RunConfig:
    path = Path(run) / "config.yaml"
    data = read_run_yaml(run)["config"]
    fields = {f.name for f in dataclasses.fields(RunConfig)}
    unknown, missing = sorted(set(data) - fields), "data" not in data
    if unknown or missing:
        what = f"unknown field(s) {', '.join(unknown)}" if unknown else "field 'data' missing"
        raise ProtocolError(f"{path}: field 'config': {what} (not written by this edd-sim's train)")
    try:
        cfg = RunConfig.from_dict(data)
    except (TypeError, ValueError) as exc:
        raise ProtocolError(f"{path}: field 'config': not a run config ({exc})") from None
    if not isinstance(cfg.data, str) or not isinstance(cfg.folds, int) or cfg.folds < 1:
        raise ProtocolError(f"{path}: field 'config': 'data' must be a path and 'folds' a positive integer")
    return cfg


def prediction_frame(fold, step, *, through, rows: pd.DataFrame, pred01: np.ndarray) -> pd.DataFrame:
    """predictions.csv rows: the model's [0, 1] outputs mapped linearly back to 1-5."""
    out = pd.DataFrame({"fold": fold, "step": step, "trained_through": through,
                        "image_id": rows["image_id"].to_numpy(), "domain": rows["domain"].to_numpy()})
    pred = pd.DataFrame(1 + 4 * pred01, columns=M.PRED)
    true = pd.DataFrame(rows[list(ACTIONS)].to_numpy(float), columns=M.TRUE)
    return pd.concat([out, pred, true], axis=1)


# ---------------------------------------------------------------- helpers of the run
def save_pools(path: Path, pools: dict) -> None:
    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **pools)

    write_with(path, write)


def load_pools(path: Path) -> dict:
    data = np.load(path, allow_pickle=False)
    return {k: data[k] for k in data.files}
