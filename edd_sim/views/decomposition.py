"""Semantic context decomposition: an image and its Detections -> the views a learner sees.

Two stages, both cached so training reads tensors, not PNGs:

1. :func:`prepare` reads every image once, resizes it to the training resolution
   (144x256 by default, aspect ratio kept, padded with mu where it differs) and
   reduces its Detections to what the strategies need at that resolution: the union
   of agent silhouettes ``M^A``, the agent boxes ``M^B`` and the robot's box.
2. :func:`decompose` turns a :class:`Prepared` batch into views with one of the
   registered strategies (vectorised in torch):

   - ``bbox`` (EDD): social view = silhouettes on mu; environmental view = agent boxes
     plus ``m`` decoy boxes drawn from the domain's pool (training split only), filled
     with mu. The decoy draw is seeded per image (seed, image id).
   - ``silhouette``: social view as bbox; environmental view hides the silhouettes only.
   - ``closeup``: a robot-centred crop (local view) and the full image (global view).
   - ``nodec``: the full image, one view.

Views are uint8 ``N x V x 3 x H x W``; view 0 feeds the social (or local) branch and
view 1 the environmental (or global) branch. Normalisation happens in the network.
"""

from __future__ import annotations

import hashlib
import json
import os
import zlib
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edd_sim.views.area import any_area, resize_area
from edd_sim.io import atomic_path
from edd_sim.constants import MU_RGB
from edd_sim.scene.frame import Detections
from edd_sim.errors import EddSimError
from edd_sim.registry import Registry

SIZE = (144, 256)  # training resolution (H, W)
DECOYS = 10


class DecompositionError(EddSimError):
    """Missing or unusable detections; the message names the image."""


# ---------------------------------------------------------------- resizing
def fit(src_hw: tuple[int, int], size: tuple[int, int] = SIZE) -> tuple[float, int, int, int, int]:
    """(scale, new_h, new_w, pad_top, pad_left) to fit ``src_hw`` inside ``size`` keeping aspect ratio."""
    h, w = src_hw
    scale = min(size[0] / h, size[1] / w)
    nh, nw = min(size[0], round(h * scale)), min(size[1], round(w * scale))
    return scale, nh, nw, (size[0] - nh) // 2, (size[1] - nw) // 2


def resize_image(rgb: np.ndarray, size: tuple[int, int] = SIZE) -> np.ndarray:
    """uint8 HxWx3 -> ``size`` with area interpolation, letterboxed with mu.

    The pixels of ``cv2.INTER_AREA``, computed in integers where that is exact
    (:mod:`edd_sim.views.area`: 1080x1920 -> 144x256 among them) and by OpenCV otherwise.
    """
    if rgb.shape[:2] == tuple(size):
        return rgb.copy(order="C")
    scale, nh, nw, top, left = fit(rgb.shape[:2], size)
    out = np.empty((*size, 3), np.uint8)
    out[:] = MU_RGB
    if (nh, nw) == rgb.shape[:2]:
        out[top : top + nh, left : left + nw] = rgb
    elif rgb.strides[-1] < 0:  # a channel-reversed view (BGR decoded, RGB wanted): resize the contiguous data
        out[top : top + nh, left : left + nw] = resize_area(rgb[..., ::-1], (nh, nw))[..., ::-1]
    else:
        out[top : top + nh, left : left + nw] = resize_area(rgb, (nh, nw))
    return out


def resize_detections(det: Detections, size: tuple[int, int] = SIZE):
    """(union silhouette bool HxW, boxes float32 Kx4, robot box float32 4 or NaN) at ``size``.

    A training-resolution pixel counts as an agent pixel when any of the source
    pixels it covers is one (area downscaling, then > 0), so hidden regions never
    leak agent colour.
    """
    sil = resize_mask(det.union_mask(), size) if len(det) else np.zeros(size, bool)
    boxes = resize_boxes(det.boxes, det.shape, size)
    robot = np.full(4, np.nan, np.float32)
    robots = [i for i, c in enumerate(det.classes) if c == "robot"]
    if robots:
        robot = boxes[max(robots, key=lambda i: det.scores[i])]
    return sil, boxes.reshape(-1, 4), robot


def resize_boxes(boxes: np.ndarray, shape: tuple[int, int], size: tuple[int, int] = SIZE) -> np.ndarray:
    """xyxy boxes K x 4 in an image of ``shape`` (H, W) -> float32 at ``size``, letterboxed as the image."""
    scale, _, _, top, left = fit(shape, size)
    return (np.asarray(boxes, np.float32) * scale + np.array([left, top, left, top], np.float32)).reshape(-1, 4)


def resize_mask(mask: np.ndarray, size: tuple[int, int] = SIZE) -> np.ndarray:
    """A bool H x W mask at ``size``, letterboxed as the image: a pixel is set when any source pixel it
    covers is (area downscaling, then > 0; nearest when enlarging)."""
    scale, nh, nw, top, left = fit(mask.shape, size)
    if (nh, nw) != mask.shape:
        mask = any_area(mask, (nh, nw)) if scale < 1 else _nearest(mask, (nh, nw))
    out = np.zeros(size, bool)
    out[top : top + nh, left : left + nw] = mask
    return out


def _nearest(mask: np.ndarray, hw: tuple[int, int]) -> np.ndarray:
    import cv2

    return cv2.resize(mask.astype(np.float32), (hw[1], hw[0]), interpolation=cv2.INTER_NEAREST) > 0


# ---------------------------------------------------------------- prepared data
@dataclass
class Prepared:
    """Images and reduced detections of a dataset at the training resolution."""

    image_ids: np.ndarray  # <U [N]
    domains: np.ndarray  # <U [N]
    images: np.ndarray  # uint8 N x 3 x H x W (channels first, as the views)
    silhouettes: np.ndarray  # bool N x H x W
    boxes: np.ndarray  # float32 M x 4, agent boxes (xyxy) of all images
    first: np.ndarray  # int64 N+1: image i owns boxes[first[i]:first[i+1]]
    robot: np.ndarray  # float32 N x 4, NaN where no robot was detected

    def __len__(self) -> int:
        return len(self.image_ids)

    def save(self, path: str | Path) -> None:
        _atomic_savez(Path(path), **vars(self))

    @classmethod
    def load(cls, path: str | Path) -> "Prepared":
        data = np.load(path, allow_pickle=False)
        return cls(**{k: data[k] for k in data.files})


def _atomic_savez(path: Path, **arrays) -> None:
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, **arrays)


def _read_rgb(path: str) -> np.ndarray:
    import cv2

    image = cv2.imread(path, cv2.IMREAD_COLOR)
    if image is None:
        raise DecompositionError(f"{path}: cannot read image")
    return image[..., ::-1]


def check_detections(df, detections: Mapping[str, Detections] | None) -> None:
    """Fail before any work when an image has neither a Detections entry nor GT sidecars."""
    if detections is not None:
        missing = [i for i in df["image_id"] if i not in detections]
        what = "the Detections file"
    else:
        missing = [i for i, m, s in zip(df["image_id"], df["mask_path"], df["scene_path"]) if not m or not s]
        what = "Masks/ + Scenes/ sidecars (real data needs --detections)"
    if missing:
        raise DecompositionError(f"{len(missing)} image(s) have no entry in {what}: {', '.join(missing[:5])}"
                                 f"{' ...' if len(missing) > 5 else ''}")


def reduce_image(row, detections: Mapping[str, Detections] | None = None, size: tuple[int, int] = SIZE):
    """One dataset row's (image uint8 H x W x 3, silhouette union, boxes, robot box) at ``size``, and its
    Detections: what :func:`prepare` keeps of every image (``detections`` as there)."""
    from edd_sim.data.dataset import gt_detections

    rgb = _read_rgb(row["image_path"])
    det = detections[row["image_id"]] if detections is not None else gt_detections(row)
    if det.shape != rgb.shape[:2]:
        if not np.isclose(det.shape[0] / det.shape[1], rgb.shape[0] / rgb.shape[1], rtol=0.02):
            raise DecompositionError(f"{row['image_path']}: detections are {det.shape[0]}x{det.shape[1]} "
                                     f"but the image is {rgb.shape[0]}x{rgb.shape[1]}")
    return resize_image(rgb, size), *resize_detections(det, size), det


def prepare(df, *, detections: Mapping[str, Detections] | None = None, size: tuple[int, int] = SIZE,
            workers: int = 2, progress: Callable[[int], None] | None = None) -> Prepared:
    """Read and reduce every image of ``df`` (rows of :func:`edd_sim.data.dataset.load_dataset`).

    ``detections`` maps image_id -> Detections (a segmentation source's file); None
    uses the ground-truth masks of rendered data.
    """
    check_detections(df, detections)
    rows = df.to_dict("records")

    def one(row):
        out = reduce_image(row, detections, size)[:4]
        if progress:
            progress(1)
        return out

    with ThreadPoolExecutor(max(1, workers)) as pool:
        results = list(pool.map(one, rows))
    n = len(rows)
    counts = [len(r[2]) for r in results]
    return Prepared(
        image_ids=np.array([r["image_id"] for r in rows], dtype=str),
        domains=np.array([r["domain"] for r in rows], dtype=str),
        images=np.stack([r[0].transpose(2, 0, 1) for r in results]) if n else np.zeros((0, 3, *size), np.uint8),
        silhouettes=np.stack([r[1] for r in results]) if n else np.zeros((0, *size), bool),
        boxes=np.concatenate([r[2] for r in results]) if n else np.zeros((0, 4), np.float32),
        first=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        robot=np.stack([r[3] for r in results]) if n else np.zeros((0, 4), np.float32),
    )


def dataset_key(df, detections_id: str, size: tuple[int, int]) -> str:
    """A hash of the images (path, size, mtime), the detections' identity and the size."""
    h = hashlib.sha256(json.dumps([detections_id, list(size)]).encode())
    for path in df["image_path"]:
        st = os.stat(path)
        h.update(f"{path}:{st.st_size}:{st.st_mtime_ns};".encode())
    for path in df["mask_path"]:
        if path:
            st = os.stat(path)
            h.update(f"{path}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:16]


def prepare_cached(df, cache: str | Path, *, detections: Mapping[str, Detections] | None = None,
                   detections_id: str = "gt", size: tuple[int, int] = SIZE, workers: int = 2,
                   progress=None) -> Prepared:
    """:func:`prepare`, stored in ``cache/prepared-<key>.npz`` and reused while the inputs are unchanged."""
    path = Path(cache) / f"prepared-{dataset_key(df, detections_id, size)}.npz"
    if path.exists():
        prepared = Prepared.load(path)
        if list(prepared.image_ids) == list(df["image_id"]):
            return prepared
    prepared = prepare(df, detections=detections, size=size, workers=workers, progress=progress)
    prepared.save(path)
    return prepared


# ---------------------------------------------------------------- pools and decoys
def box_pools(prepared: Prepared, indices) -> dict[str, np.ndarray]:
    """Per domain, the agent boxes of the images at ``indices`` (a domain's training split)."""
    pools: dict[str, list] = {}
    for i in np.asarray(indices, int):
        pools.setdefault(str(prepared.domains[i]), []).append(prepared.boxes[prepared.first[i] : prepared.first[i + 1]])
    return {d: np.concatenate(v).astype(np.float32) for d, v in pools.items()}


def draw_decoys(image_ids, domains, *, pools: Mapping[str, np.ndarray], m: int = DECOYS, seed: int = 42) -> np.ndarray:
    """B x m x 4 decoy boxes, each image's drawn from its domain's pool with rng(seed, image id).

    Without replacement when the pool is large enough; all-zero (empty) boxes where a
    domain has no pool.
    """
    out = np.zeros((len(image_ids), m, 4), np.float32)
    for b, (image_id, domain) in enumerate(zip(image_ids, domains)):
        pool = pools.get(str(domain))
        if pool is None or not len(pool) or m == 0:
            continue
        rng = np.random.default_rng([seed, zlib.crc32(str(image_id).encode())])
        out[b] = pool[rng.choice(len(pool), m, replace=len(pool) < m)]
    return out


# ---------------------------------------------------------------- strategies
@dataclass
class ViewBatch:
    """Torch tensors of one batch at the training resolution."""

    images: "torch.Tensor"  # noqa: F821  uint8 B x 3 x H x W
    silhouettes: "torch.Tensor"  # noqa: F821  bool B x H x W
    boxes: "torch.Tensor"  # noqa: F821  float B x K x 4 (zero-padded)
    robot: "torch.Tensor"  # noqa: F821  float B x 4 (NaN = none)
    decoys: "torch.Tensor"  # noqa: F821  float B x m x 4


@dataclass(frozen=True)
class Strategy:
    name: str
    n_views: int
    uses_pool: bool
    fn: Callable[[ViewBatch, "torch.Tensor"], None]  # noqa: F821  fills uint8 out B x V x 3 x H x W


STRATEGIES: Registry[Strategy] = Registry("decomposition strategy", DecompositionError)
"""The decomposition strategies by name (``STRATEGIES.get(name)``, ``STRATEGIES.names()``)."""


def register_strategy(name: str, n_views: int, uses_pool: bool = False):
    """Function decorator: ``fn(batch: ViewBatch, out: uint8 B x n_views x 3 x H x W)``, which fills ``out``,
    becomes strategy ``name`` (``STRATEGIES.register(name, Strategy(...))``)."""
    def wrap(fn):
        STRATEGIES.register(name, Strategy(name, n_views, uses_pool, fn))
        return fn

    return wrap


def box_mask(boxes, height: int, width: int):
    """Union of xyxy boxes B x K x 4 as bool B x H x W (pixels floor(x1) <= x < ceil(x2))."""
    import torch

    ys = torch.arange(height, dtype=boxes.dtype, device=boxes.device)
    xs = torch.arange(width, dtype=boxes.dtype, device=boxes.device)
    x1, y1 = boxes[..., 0:1].floor(), boxes[..., 1:2].floor()
    x2, y2 = boxes[..., 2:3].ceil(), boxes[..., 3:4].ceil()
    rows = ((ys >= y1) & (ys < y2)).to(boxes.dtype)  # B x K x H
    cols = ((xs >= x1) & (xs < x2)).to(boxes.dtype)  # B x K x W
    return torch.bmm(rows.transpose(1, 2), cols) > 0


def _mu(images):
    import torch

    return torch.tensor(MU_RGB, dtype=torch.uint8, device=images.device).view(1, 3, 1, 1)


def hide(images, mask, out=None):
    """Replace masked pixels (bool B x H x W) with mu."""
    import torch

    return torch.where(mask[:, None], _mu(images), images, out=out)


def keep(images, mask, out=None):
    """Keep masked pixels, mu elsewhere."""
    import torch

    return torch.where(mask[:, None], images, _mu(images), out=out)


@register_strategy("bbox", n_views=2, uses_pool=True)
def _bbox(b: ViewBatch, out) -> None:
    import torch

    h, w = b.images.shape[-2:]
    env_mask = box_mask(torch.cat([b.boxes, b.decoys], 1), h, w) | b.silhouettes
    keep(b.images, b.silhouettes, out=out[:, 0])
    hide(b.images, env_mask, out=out[:, 1])


@register_strategy("silhouette", n_views=2)
def _silhouette(b: ViewBatch, out) -> None:
    keep(b.images, b.silhouettes, out=out[:, 0])
    hide(b.images, b.silhouettes, out=out[:, 1])


def closeup_windows(robot, height: int, *, width: int, factor: float = 2.0):
    """Crop windows (xyxy, float B x 4) centred on the robot box, with the image's aspect ratio.

    Height = ``factor`` x the robot box height, clamped to [H/3, H], shifted inside
    the image; a centred half-size window where no robot was detected.
    """
    import torch

    found = ~torch.isnan(robot).any(1)
    r = torch.where(found[:, None], robot, torch.tensor([width / 4, height / 4, width * 3 / 4, height * 3 / 4],
                                                        dtype=robot.dtype, device=robot.device))
    cx, cy = (r[:, 0] + r[:, 2]) / 2, (r[:, 1] + r[:, 3]) / 2
    ch = torch.where(found, (factor * (r[:, 3] - r[:, 1])).clamp(height / 3, height), torch.full_like(cx, height / 2))
    cw = ch * width / height
    x0 = (cx - cw / 2).clamp(min=0)
    x0 = torch.minimum(x0, width - cw)
    y0 = (cy - ch / 2).clamp(min=0)
    y0 = torch.minimum(y0, height - ch)
    return torch.stack([x0, y0, x0 + cw, y0 + ch], 1)


@register_strategy("closeup", n_views=2)
def _closeup(b: ViewBatch, out) -> None:
    """View 0: the robot-centred window resized (bilinear) to the full size; view 1: the image."""
    import torch.nn.functional as F

    h, w = b.images.shape[-2:]
    windows = closeup_windows(b.robot.float(), h, width=w).round().int().tolist()
    for i, (x0, y0, x1, y1) in enumerate(windows):  # one small resize per image (crop sizes differ)
        crop = b.images[i : i + 1, :, y0 : max(y1, y0 + 1), x0 : max(x1, x0 + 1)]
        out[i, 0] = F.interpolate(crop, size=(h, w), mode="bilinear", align_corners=False)[0]
    out[:, 1] = b.images


@register_strategy("nodec", n_views=1)
def _nodec(b: ViewBatch, out) -> None:
    out[:, 0] = b.images


@contextmanager
def single_threaded():
    """Run torch on one CPU thread inside the block (restored after).

    The strategies are small element-wise tensor ops on uint8 batches. On an idle
    machine a second thread speeds a batch up, but on a loaded one every op waits for
    a core that other work holds, and more threads are slower than one. One thread is never the slow case
    (``benchmarks/bench_decompose_fullres.py`` measures both). The views are the same
    with any number of threads (exact integer work).
    """
    import torch

    before = torch.get_num_threads()
    if before != 1:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        if before != 1:
            torch.set_num_threads(before)


def decompose(prepared: Prepared, strategy: str, *, pools: Mapping[str, np.ndarray] | None = None,
              m: int = DECOYS, seed: int = 42, indices=None, batch: int = 256, decoys: np.ndarray | None = None):
    """Views (uint8 torch tensor N x V x 3 x H x W) of the images at ``indices`` (default all), on one thread.

    ``decoys``: the decoy boxes of every image of ``prepared`` (N x m x 4), instead of drawing them
    from ``pools`` (:func:`draw_decoys`).
    """
    with single_threaded():
        return _decompose(prepared, strategy, pools, m, seed, indices, batch, decoys)


def _decompose(prepared: Prepared, strategy: str, pools, m: int, seed: int, indices, batch: int, given=None):
    import torch

    strat = STRATEGIES.get(strategy)
    if strat.uses_pool and pools is None and given is None:
        raise DecompositionError(f"strategy {strategy!r} needs the domains' box pools (training split)")
    idx = np.arange(len(prepared)) if indices is None else np.asarray(indices, int)
    h, w = prepared.images.shape[2:4]
    out = torch.empty((len(idx), strat.n_views, 3, h, w), dtype=torch.uint8)
    counts = np.diff(prepared.first)
    for lo in range(0, len(idx), batch):
        sel = idx[lo : lo + batch]
        k = max(1, int(counts[sel].max()) if len(sel) else 1)
        boxes = np.zeros((len(sel), k, 4), np.float32)
        for j, i in enumerate(sel):
            boxes[j, : counts[i]] = prepared.boxes[prepared.first[i] : prepared.first[i + 1]]
        if not strat.uses_pool:
            decoys = np.zeros((len(sel), 0, 4), np.float32)
        else:
            decoys = given[sel] if given is not None else draw_decoys(prepared.image_ids[sel], prepared.domains[sel],
                                                                      pools=pools, m=m, seed=seed)
        vb = ViewBatch(images=torch.from_numpy(prepared.images[sel]),
                       silhouettes=torch.from_numpy(prepared.silhouettes[sel]), boxes=torch.from_numpy(boxes),
                       robot=torch.from_numpy(prepared.robot[sel]), decoys=torch.from_numpy(decoys))
        strat.fn(vb, out[lo : lo + len(sel)])
    return out


def decompose_image(rgb: np.ndarray, det: Detections, *, strategy: str, pool: np.ndarray | None = None,
                    domain: str = "", image_id: str = "", size: tuple[int, int] = SIZE, m: int = DECOYS,
                    seed: int = 42, decoys: np.ndarray | None = None):
    """One image's views as uint8 V x H x W x 3 numpy arrays (for viewers and notebooks).

    ``decoys``: the decoy boxes (m x 4 at ``size``) to use instead of drawing them from
    ``pool`` (a viewer that also shows them draws them once, with :func:`draw_decoys`).
    The built-in strategies with a numpy form (:mod:`edd_sim.views.single_views`) run
    without torch; the others through :func:`decompose`.
    """
    from . import single_views

    sil, boxes, robot = resize_detections(det, size)
    pools = {domain: pool if pool is not None else np.zeros((0, 4), np.float32)}
    if strategy in single_views.NUMPY_STRATEGIES:
        strat = STRATEGIES.get(strategy)
        if decoys is None:
            decoys = draw_decoys([image_id], [domain], pools=pools, m=m,
                                 seed=seed)[0] if strat.uses_pool else np.zeros((0, 4))
        return single_views.views(strategy, resize_image(rgb, size), sil=sil, boxes=boxes, decoys=decoys,
                                  n_views=strat.n_views)
    image = resize_image(rgb, size).transpose(2, 0, 1)[None]
    prepared = Prepared(np.array([image_id]), np.array([domain]), image, sil[None],
                        boxes, np.array([0, len(boxes)]), robot[None])
    given = None if decoys is None else np.asarray(decoys, np.float32).reshape(1, -1, 4)
    return decompose(prepared, strategy, pools=pools, m=m, seed=seed, decoys=given)[0].permute(0, 2, 3, 1).numpy()


# ---------------------------------------------------------------- view cache
def views_key(prepared: Prepared, strategy: str, *, pools=None, m: int = DECOYS, seed: int = 42, key: str = "") -> str:
    """What :func:`cached_views` keys its file by: the prepared data (``key``, image ids), the strategy, m,
    the seed and the pools."""
    h = hashlib.sha256(f"{key}|{strategy}|{m}|{seed}|{len(prepared)}".encode())
    h.update(prepared.image_ids.tobytes())
    for d in sorted(pools or {}):
        h.update(d.encode() + np.ascontiguousarray(pools[d]).tobytes())
    return h.hexdigest()[:16]


def cached_views(prepared: Prepared, strategy: str, *, path: str | Path, pools=None, m: int = DECOYS,
                 seed: int = 42, key: str = ""):
    """:func:`decompose` all images, stored as ``path`` (.npy) + ``path.json`` (its key,
    :func:`views_key`) and reused while the key matches. Returns (views, key)."""
    import torch

    from edd_sim.io import cached_npy

    digest = views_key(prepared, strategy, pools=pools, m=m, seed=seed, key=key)
    views = cached_npy(path, digest, lambda: decompose(prepared, strategy, pools=pools, m=m, seed=seed).numpy(),
                       strategy=strategy, m=m, seed=seed, n=len(prepared))
    return torch.from_numpy(views), digest
