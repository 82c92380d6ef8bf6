"""``edd-sim pretrain``: a MobileNetV2 encoder pretrained on rendered scenes, in ImageNet's place.

The paper starts both encoders from ImageNet weights, which cannot be had here. The
simulator offers supervision no photo collection has: every pixel's class (floor,
wall, the work circle, each furniture kind, adult, child, robot, dog, cat) and its
depth. Pretraining teaches the encoder to parse rooms and the agents in them from
exactly the kinds of picture the two branches see -- the full image, the social view
(silhouettes on mu) and the environmental view (agents' and decoy boxes filled with mu)
-- and never sees the norm model's scores or its input features, so it leaks no labels.

The corpus comes from domains outside the paper's sequence (by default the six extra
domains) and from a seed no evaluation set uses; the weights' card records both, and
``edd-sim train`` refuses weights whose corpus overlaps its data
(:func:`learners.weights.check_card`).

Output folder::

    corpus/<Domain>-<chunk>.npz   rendered samples at the training size (resumable)
    checkpoint.pt                 encoder + decoder + optimiser after the last epoch (resumable)
    encoder.pt                    torchvision-compatible state_dict of mobilenet_v2().features
    encoder.json                  the card: corpus, targets, steps, losses, wall time, versions, sha256

Network: MobileNetV2 features with a light FPN decoder (taps at strides 4, 8, 16 and
32, 64 channels) whose outputs are upsampled to the input size: class logits (cross
entropy, classes weighted by inverse square-root frequency) and log depth (L1). Pixels
that show exactly mu carry no target (hidden regions of the views).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edd_sim.constants import MU_RGB, PAPER_DOMAINS
from edd_sim.scene.surfaces import DEFAULT_STYLE, STYLES, tone_version

from .layout import NAMES as LAYOUT_NAMES
from edd_sim.errors import EddSimError

EXTRA_DOMAINS = ("Kitchen", "Cafe", "Classroom", "Library", "HospitalWard", "Lobby")
CHUNK = 100  # scenes per corpus file
TAPS = (3, 6, 13, 18)  # MobileNetV2 feature indices at strides 4, 8, 16, 32
IGNORE = 255
CARD_VERSION = 1


class PretrainError(EddSimError):
    """Bad pretraining input, raised before any work."""


@dataclass(frozen=True)
class PretrainConfig:
    domains: tuple[str, ...] = EXTRA_DOMAINS
    per_domain: int = 500
    seed: int = 1000  # corpus seed: scene i of domain d uses scene_seed(seed, d, i)
    size: tuple[int, int] = (72, 128)  # training resolution (H, W)
    render_size: tuple[int, int] = (144, 256)  # rendered as the datasets are, then reduced like them
    style: str = DEFAULT_STYLE  # the look the corpus is drawn in (edd_sim.scene.surfaces.STYLES; generate --style)
    epochs: int = 10
    batch_size: int = 32
    lr: float = 0.002
    depth_weight: float = 1.0
    layout_weight: float = 1.0  # scene-layout targets on the pooled features (learners.layout); 0: none
    decoys: int = 10
    workers: int = 2
    threads: int = 0

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d.update(domains=list(self.domains), size=list(self.size), render_size=list(self.render_size))
        return d


def check_config(cfg: PretrainConfig) -> None:
    from edd_sim.data.dataset import known_domains

    known = known_domains()
    for d in cfg.domains:
        if d not in known:
            raise PretrainError(f"--domains: unknown domain {d!r}; known: {', '.join(sorted(known))}")
    if not cfg.domains:
        raise PretrainError("--domains: give at least one domain")
    for name, value, low in (("--per-domain", cfg.per_domain, 1), ("--epochs", cfg.epochs, 1),
                             ("--batch-size", cfg.batch_size, 2), ("--workers", cfg.workers, 1)):
        if value < low:
            raise PretrainError(f"{name} must be at least {low}, got {value}")
    if not (math.isfinite(cfg.lr) and cfg.lr > 0):
        raise PretrainError(f"--lr must be a positive number, got {cfg.lr}")
    if not (math.isfinite(cfg.layout_weight) and cfg.layout_weight >= 0):
        raise PretrainError(f"--layout-weight must be a number >= 0, got {cfg.layout_weight}")
    if cfg.style not in STYLES:
        raise PretrainError(f"--style must be one of {', '.join(STYLES)}, got {cfg.style!r}")
    if min(cfg.size) < 32:
        raise PretrainError(f"--size must be at least 32 pixels on each side, got {cfg.size[1]}x{cfg.size[0]}")


# ---------------------------------------------------------------- the corpus
def _render_chunk(spec, seed: int, indices: list[int], render_size, size,
                  style: str = DEFAULT_STYLE) -> dict[str, np.ndarray]:
    """Render scenes ``indices`` of the domain of ``spec`` (its DomainSpec, resolved by the process that asks; in a
    worker) and reduce them to the training size."""
    import cv2

    from edd_sim.views.decomposition import resize_detections, resize_image
    from edd_sim.scene.frame import Detections
    from edd_sim.data.scene_jobs import shared_renderer
    from edd_sim.scene.sampling import sample_scene, scene_seed

    domain = spec.domain
    renderer = shared_renderer(render_size[1], render_size[0], style=style)
    out = {k: [] for k in ("images", "semantic", "depth", "silhouettes", "boxes", "counts", "seeds")}
    for i in indices:
        s = scene_seed(seed, domain, i)
        config = sample_scene(spec, s)
        frame = renderer.draw(config, renderer.build(config), dense=True)
        det = Detections.from_instances(frame.instances, {k: v.kind for k, v in frame.table.items()})
        sil, boxes, _ = resize_detections(det, size)
        out["images"].append(resize_image(frame.rgb, size).transpose(2, 0, 1))
        out["semantic"].append(cv2.resize(frame.semantic, size[::-1], interpolation=cv2.INTER_NEAREST))
        out["depth"].append(cv2.resize(frame.depth, size[::-1], interpolation=cv2.INTER_AREA).astype(np.float16))
        out["silhouettes"].append(sil)
        out["boxes"].append(boxes)
        out["counts"].append(len(boxes))
        out["seeds"].append(s)
    arrays = {k: np.stack(v) for k, v in out.items() if k not in ("boxes", "counts", "seeds")}
    arrays["boxes"] = np.concatenate(out["boxes"]).reshape(-1, 4).astype(np.float32)
    arrays["counts"] = np.asarray(out["counts"], np.int64)
    arrays["seeds"] = np.asarray(out["seeds"], np.int64)
    return arrays


def _chunks(cfg: PretrainConfig) -> list[tuple[str, int, list[int]]]:
    return [(d, lo // CHUNK, list(range(lo, min(lo + CHUNK, cfg.per_domain))))
            for d in cfg.domains for lo in range(0, cfg.per_domain, CHUNK)]


def build_corpus(cfg: PretrainConfig, out: Path, progress: bool = True) -> list[Path]:
    """Render the corpus into ``out/corpus`` (chunks already there are kept): the files, in order."""
    from concurrent.futures import as_completed

    from tqdm import tqdm

    from edd_sim.data.scene_jobs import worker_pool
    from edd_sim.io import atomic_path
    from edd_sim.scene.spec import get_spec

    specs = {d: get_spec(d) for d in cfg.domains}  # resolved here once: the workers get them as data
    folder = out / "corpus"
    folder.mkdir(parents=True, exist_ok=True)
    paths = {(d, c): folder / f"{d}-{c:03d}.npz" for d, c, _ in _chunks(cfg)}
    todo = [(d, c, idx) for d, c, idx in _chunks(cfg) if not paths[d, c].exists()]
    bar = tqdm(total=sum(len(i) for *_, i in todo), desc="rendering corpus", unit="scene", disable=not progress)

    def save(d, c, arrays):
        with atomic_path(paths[d, c], ".npz") as tmp:
            np.savez(tmp, **arrays)

    if cfg.workers <= 1:
        for d, c, idx in todo:
            save(d, c, _render_chunk(specs[d], cfg.seed, idx, cfg.render_size, cfg.size, cfg.style))
            bar.update(len(idx))
    elif todo:
        with worker_pool(cfg.workers) as pool:
            futures = {pool.submit(_render_chunk, specs[d], cfg.seed, idx, cfg.render_size, cfg.size, cfg.style):
                       (d, c, idx) for d, c, idx in todo}
            for future in as_completed(futures):
                d, c, idx = futures[future]
                save(d, c, future.result())
                bar.update(len(idx))
    bar.close()
    return [paths[d, c] for d, c, _ in _chunks(cfg)]


@dataclass
class Corpus:
    views: np.ndarray  # uint8 S x 3 x H x W: each scene's full image, social view and environmental view
    semantic: np.ndarray  # uint8 S x H x W, IGNORE where the view shows mu
    depth: np.ndarray  # float16 S x H x W (metres)
    seeds: np.ndarray  # int64 scene seeds (one per scene)
    layout: np.ndarray  # float32 scenes x len(learners.layout.NAMES), from each scene's full image


def load_corpus(paths: list[Path], cfg: PretrainConfig) -> Corpus:
    """The corpus files as training samples: three views per scene with their targets."""
    from edd_sim.views.decomposition import Prepared, box_pools, decompose
    from edd_sim.scene.render import semantic_classes

    from .layout import layout_matrix

    parts = [dict(np.load(p, allow_pickle=False)) for p in paths]
    domains = np.concatenate([[p.name.rsplit("-", 1)[0]] * len(a["images"]) for p, a in zip(paths, parts)])
    counts = np.concatenate([a["counts"] for a in parts])
    seeds = np.concatenate([a["seeds"] for a in parts])
    prepared = Prepared(image_ids=seeds.astype(str), domains=domains,
                        images=np.concatenate([a["images"] for a in parts]),
                        silhouettes=np.concatenate([a["silhouettes"] for a in parts]),
                        boxes=np.concatenate([a["boxes"] for a in parts]),
                        first=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                        robot=np.full((len(seeds), 4), np.nan, np.float32))
    pools = box_pools(prepared, np.arange(len(prepared)))
    social_env = decompose(prepared, "bbox", pools=pools, m=cfg.decoys, seed=cfg.seed).numpy()  # N x 2 x 3 x H x W
    views = np.concatenate([prepared.images[:, None], social_env], 1).reshape(-1, *prepared.images.shape[1:])
    scene_semantic = np.concatenate([a["semantic"] for a in parts])
    scene_depth = np.concatenate([a["depth"] for a in parts])
    layout = (layout_matrix(scene_semantic, scene_depth, semantic_classes()) if cfg.layout_weight > 0
              else np.zeros((len(scene_semantic), 0), np.float32))
    semantic = np.repeat(scene_semantic, 3, axis=0)
    depth = np.repeat(scene_depth, 3, axis=0)
    semantic[(views == np.asarray(MU_RGB, np.uint8)[None, :, None, None]).all(1)] = IGNORE
    return Corpus(views, semantic, depth, seeds, layout)


# ---------------------------------------------------------------- the network
def dense_net(n_classes: int, n_layout: int = 0):
    """MobileNetV2 features + a light FPN decoder: (class logits, log depth) at the input size, and
    ``n_layout`` scene-layout outputs from the globally pooled last features (None when 0)."""
    import torch
    from torch import nn
    from torch.nn import functional as F
    from torchvision.models import mobilenet_v2

    from .networks import Normalise

    class DenseNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.normalise = Normalise()
            self.features = mobilenet_v2(weights=None).features
            widths = [self.features[i].out_channels if hasattr(self.features[i], "out_channels")
                      else self.features[i][0].out_channels for i in TAPS]
            self.lateral = nn.ModuleList(nn.Conv2d(c, 64, 1) for c in widths)
            self.out = nn.Sequential(nn.Conv2d(64, 64, 3, padding=1, bias=False), nn.BatchNorm2d(64), nn.ReLU(),
                                     nn.Conv2d(64, n_classes + 1, 1))
            last = self.features[-1][0].out_channels
            self.layout = nn.Sequential(nn.Linear(last, 256), nn.ReLU(), nn.Linear(256, n_layout)) if n_layout else None

        def forward(self, x: torch.Tensor):
            size = x.shape[-2:]
            x = self.normalise(x)
            taps = []
            for i, layer in enumerate(self.features):
                x = layer(x)
                if i in TAPS:
                    taps.append(x)
            y = self.lateral[-1](taps[-1])
            for tap, lateral in zip(reversed(taps[:-1]), reversed(list(self.lateral)[:-1])):
                y = F.interpolate(y, size=tap.shape[-2:], mode="bilinear", align_corners=False) + lateral(tap)
            y = F.interpolate(self.out(y), size=size, mode="bilinear", align_corners=False)
            layout = self.layout(taps[-1].mean((2, 3))) if self.layout is not None else None
            return y[:, :-1], y[:, -1], layout

    return DenseNet()


def class_weights(semantic: np.ndarray, n_classes: int) -> np.ndarray:
    """Inverse square-root frequency per class (mean 1 over the classes present); 0 for absent ones."""
    counts = np.bincount(semantic[semantic != IGNORE].ravel(), minlength=n_classes)[:n_classes].astype(float)
    w = np.where(counts > 0, 1 / np.sqrt(np.maximum(counts, 1)), 0.0)
    return w / w[counts > 0].mean()


def dense_loss(logits, log_depth, *, semantic, depth, weights, depth_weight: float):
    """(total, cross entropy, depth L1) over the pixels that carry a target."""
    import torch
    from torch.nn import functional as F

    ce = F.cross_entropy(logits, semantic.long(), weight=weights, ignore_index=IGNORE)
    valid = semantic != IGNORE
    l1 = (log_depth - torch.log(depth.float().clamp(min=0.05)))[valid].abs().mean() if valid.any() \
        else log_depth.sum() * 0
    return ce + depth_weight * l1, ce, l1


def layout_loss(predicted, target, seen):
    """MSE of the standardised layout targets over the views that show the agents (``seen``)."""
    if predicted is None or not seen.any():
        return target.sum() * 0
    return ((predicted[seen] - target[seen]) ** 2).mean()


# ---------------------------------------------------------------- training
def pretrain(cfg: PretrainConfig, out: str | Path, *, progress: bool = True, log=print) -> Path:
    """Render the corpus, train, and write ``encoder.pt`` + ``encoder.json``; resumes what ``out`` holds
    (holding its output lock)."""
    from edd_sim.guard import output_lock

    check_config(cfg)
    out = Path(out)
    with output_lock(out, "edd-sim pretrain"):
        return _pretrain(cfg, out, progress, log)


def _pretrain(cfg: PretrainConfig, out: Path, progress: bool, log) -> Path:
    import torch
    from tqdm import tqdm

    from edd_sim.io import atomic_write, write_json
    from edd_sim.scene.render import semantic_classes

    from edd_sim.devices import torch_threads

    settings_path = out / "settings.json"
    if settings_path.exists():
        old = json.loads(settings_path.read_text())
        diff = [k for k, v in cfg.to_dict().items() if k not in ("workers", "threads") and old.get(k) != v]
        if diff:
            raise PretrainError(f"{out} holds a pretraining run with other settings ({', '.join(diff)}); "
                                "use another --out")
    write_json(settings_path, cfg.to_dict())
    t0 = time.perf_counter()
    paths = build_corpus(cfg, out, progress)
    render_s = time.perf_counter() - t0
    corpus = load_corpus(paths, cfg)
    classes = semantic_classes()
    log(f"corpus: {len(corpus.seeds)} scenes of {', '.join(cfg.domains)} -> {len(corpus.views)} views at "
        f"{cfg.size[1]}x{cfg.size[0]} ({render_s:.0f} s)")
    with torch_threads(cfg.threads):
        history, train_s = _train(cfg, corpus, len(classes), out, progress, log)
        model_state = torch.load(out / "checkpoint.pt", map_location="cpu", weights_only=True)["model"]
    features = {k[len("features."):]: v for k, v in model_state.items() if k.startswith("features.")}
    weights = out / "encoder.pt"
    buffer = io.BytesIO()  # through memory: torch.save names the archive after its file, and the bytes must not vary
    torch.save(features, buffer)
    atomic_write(weights, buffer.getvalue())
    write_json(out / "encoder.json",
               card(cfg, corpus, classes=classes, history=history, render_s=render_s, train_s=train_s, weights=weights))
    log(f"wrote {weights} and {out / 'encoder.json'} (use: edd-sim train ... --weights {weights})")
    return weights


def _train(cfg: PretrainConfig, corpus: Corpus, n_classes: int, out: Path, progress, log):
    import torch
    from tqdm import tqdm

    from edd_sim.io import atomic_path

    from .protocol import seed_of

    ckpt = out / "checkpoint.pt"
    with torch.random.fork_rng():
        torch.manual_seed(seed_of(cfg.seed, "pretrain-init"))
        model = dense_net(n_classes, len(corpus.layout[0]) if cfg.layout_weight > 0 else 0)
    steps_per_epoch = math.ceil(len(corpus.views) / cfg.batch_size)
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, cfg.lr, total_steps=cfg.epochs * steps_per_epoch,
                                                   pct_start=0.05)
    history, start, train_s = [], 0, 0.0
    if ckpt.exists():
        state = torch.load(ckpt, map_location="cpu", weights_only=True)
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        schedule.load_state_dict(state["schedule"])
        history, start, train_s = state["history"], state["epoch"], state["train_s"]
        log(f"resuming pretraining after epoch {start}")
    weights = torch.as_tensor(class_weights(corpus.semantic, n_classes), dtype=torch.float32)
    views, semantic, depth = (torch.from_numpy(a) for a in (corpus.views, corpus.semantic, corpus.depth))
    mean, std = corpus.layout.mean(0), corpus.layout.std(0) + 1e-6
    layout = torch.from_numpy((corpus.layout - mean) / std).float()
    for epoch in range(start, cfg.epochs):
        rng = np.random.default_rng(seed_of(cfg.seed, "pretrain-epoch", epoch))
        order = torch.from_numpy(rng.permutation(len(views)))
        bar = tqdm(total=steps_per_epoch, desc=f"pretrain epoch {epoch + 1}/{cfg.epochs}", unit="batch",
                   disable=not progress, leave=False)
        t0, sums, seen = time.perf_counter(), np.zeros(4), 0
        model.train()
        with torch.random.fork_rng():
            torch.manual_seed(seed_of(cfg.seed, "pretrain-torch", epoch))
            for lo in range(0, len(order), cfg.batch_size):
                sel = order[lo : lo + cfg.batch_size]
                logits, log_depth, predicted = model(views[sel])
                loss, ce, l1 = dense_loss(logits, log_depth, semantic=semantic[sel], depth=depth[sel], weights=weights,
                                          depth_weight=cfg.depth_weight)
                # views come three per scene (full, social, environmental); the last hides the agents
                lay = layout_loss(predicted, layout[sel // 3], sel % 3 != 2)
                loss = loss + cfg.layout_weight * lay
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
                optimizer.step()
                schedule.step()
                sums += np.array([loss.item(), ce.item(), l1.item(), lay.item()]) * len(sel)
                seen += len(sel)
                bar.update()
                bar.set_postfix(loss=f"{sums[0] / seen:.3f}")
                if not progress and (lo // cfg.batch_size) % 50 == 49:
                    log(f"  epoch {epoch + 1}: {seen}/{len(order)} views, loss {sums[0] / seen:.4f}, "
                        f"{seen / (time.perf_counter() - t0):.0f} views/s")
        bar.close()
        train_s += time.perf_counter() - t0
        row = {"epoch": epoch + 1, "loss": float(sums[0] / seen), "cross_entropy": float(sums[1] / seen),
               "depth_l1": float(sums[2] / seen), "layout_mse": float(sums[3] / seen),
               "seconds": round(time.perf_counter() - t0, 2)}
        history.append(row)
        log(f"pretrain epoch {epoch + 1}/{cfg.epochs}: loss {row['loss']:.4f} (cross entropy "
            f"{row['cross_entropy']:.4f}, log-depth L1 {row['depth_l1']:.4f}, layout MSE {row['layout_mse']:.4f}), "
            f"{row['seconds']:.0f} s")
        state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(), "schedule": schedule.state_dict(),
                 "history": history, "epoch": epoch + 1, "train_s": train_s}
        with atomic_path(ckpt) as tmp:
            torch.save(state, tmp)
    return history, train_s


def card(cfg: PretrainConfig, corpus: Corpus, *, classes, history, render_s: float, train_s: float,
         weights: Path) -> dict:
    """What the weights were made from: everything ``train`` needs to refuse an overlap."""
    import platform

    import torch

    from edd_sim import __version__

    return {
        "card_version": CARD_VERSION,
        "architecture": "torchvision mobilenet_v2().features",
        "corpus": {"domains": list(cfg.domains), "per_domain": cfg.per_domain, "seed": cfg.seed,
                   "scene_seeds": "scene_seed(seed, domain, i) for i < per_domain (edd_sim.scene.sampling)",
                   "n_scenes": int(len(corpus.seeds)), "views": ["full", "social", "environmental"],
                   "render_size": list(cfg.render_size), "size": list(cfg.size), "style": cfg.style,
                   "exposure": 0.0, "tone": tone_version(cfg.style)},
        "targets": {"semantic_classes": list(classes), "depth": "log depth (L1)",
                    "layout": ({"names": list(LAYOUT_NAMES), "weight": cfg.layout_weight,
                                "on": "globally pooled last features of the full and social views (MSE, standardised)"}
                               if cfg.layout_weight > 0 else None),
                    "never": "norm-model scores or the MannersDB features"},
        "settings": cfg.to_dict(),
        "steps": int(len(history) * math.ceil(len(corpus.views) / cfg.batch_size)),
        "history": history,
        "wall_time_s": {"render": round(render_s, 1), "train": round(train_s, 1)},
        "code_version": f"edd-sim {__version__}",
        "versions": {"python": platform.python_version(), "torch": str(torch.__version__)},
        "sha256": hashlib.sha256(weights.read_bytes()).hexdigest(),
        "paper_domains_in_corpus": sorted(set(cfg.domains) & set(PAPER_DOMAINS)),
    }
