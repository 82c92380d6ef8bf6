"""``edd-sim realism``: image statistics of rendered frames beside those of real ones, per domain.

Every statistic is computed on the image resized (area-averaged) to ``width`` pixels wide
(default 256, the learners' width), so real frames of any resolution compare with
rendered ones:

- ``texture``: mean |Laplacian| (3x3, 4-neighbour, grey levels 0-255) over the pixels
  away from strong edges (Sobel gradient above ``EDGE_THRESHOLD`` grey levels per pixel,
  dilated by one pixel): the fine texture inside surfaces, 0 on flat shading;
- ``saturation``: mean HSV saturation (0-255, OpenCV's);
- ``colour_match``: histogram intersection (0-1, 1 = the same colours) of the domain's mean
  8x8x8 RGB histogram with that of all the real frames;
- ``spectrum_slope``: slope of log power against log spatial frequency of the grey image
  (Hann-windowed, radially averaged, 4 to 64 cycles per image width); about -2 for
  natural images, steeper for smooth ones;
- ``agent_height``: mean and median height of the agents' boxes as a share of the frame's
  height, and their count; rendered frames take the boxes from their masks, real ones from
  a boxes CSV (``--real-boxes``), where given;
- ``found_<detector>``: share of the people (adults and children) whose box a detector
  that runs here (``hog``, ``mediapipe``) matches one-to-one with box IoU >= ``FOUND_IOU``
  (HOG's boxes carry a margin around the body, so the bar is below COCO's 0.5), on
  the images at their own resolution. Needs boxes: masks for rendered, the CSV for real;
- ``mean_R`` ... ``sd_B``: each channel's mean and SD over all the pixels of the group's frames
  (0-1), beside those of a numeric target (``--target``: ``custom-norm``, the real datasets'
  own statistics, with which the paper's code normalises their images; or six numbers) and,
  where given, of the real frames: ``realism-channels.csv`` and the markdown's second table.

Without real frames (``edd-sim realism DATA``) the rendered frames are measured alone against
the target.

The real folder is either a dataset in the real layout (``ROOT/<COLLECTION>/<Robot>/
Images``; its domains are kept) or any folder of ``.png`` / ``.jpg`` frames (its
sub-folders become the domains, images directly in it the domain ``real``).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import cv2
import numpy as np
import pandas as pd
from edd_sim.errors import EddSimError

EDGE_THRESHOLD = 12.0  # grey levels per pixel (Sobel magnitude / 8) that make an edge strong
FOUND_IOU = 0.3
HIST_BINS = 8
SLOPE_BAND = (4, 64)  # cycles per image width
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DETECTORS = ("hog", "mediapipe")
PEOPLE = ("adult", "child")
BOX_COLUMNS = ("image", "x1", "y1", "x2", "y2")
BOX_KINDS = ("adult", "child", "dog", "cat", "robot")
CHANNELS = "RGB"
# Per-channel pixel mean and SD (0-1) of MannersDB+/OfficeDB, as the paper's released code normalises them
# (socialsense, data_processing/data_utils.py, CUSTOM_NORM).
TARGETS = {"custom-norm": ((0.640, 0.516, 0.387), (0.237, 0.244, 0.240))}


class RealismError(EddSimError):
    """Bad input to ``edd-sim realism``: the message names the file or option and what is allowed."""


# ---------------------------------------------------------------- statistics of one image
def resize_width(rgb: np.ndarray, width: int) -> np.ndarray:
    h, w = rgb.shape[:2]
    if w == width:
        return rgb
    height = max(1, round(h * width / w))
    return cv2.resize(rgb, (width, height), interpolation=cv2.INTER_AREA if width < w else cv2.INTER_LINEAR)


def texture_energy(grey: np.ndarray) -> float:
    """Mean |Laplacian| of a grey image (float, 0-255) away from strong edges."""
    lap = np.abs(cv2.Laplacian(grey, cv2.CV_32F, ksize=1))
    gx, gy = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    strong = cv2.dilate((np.hypot(gx, gy) / 8 > EDGE_THRESHOLD).astype(np.uint8), np.ones((3, 3), np.uint8))
    inside = strong[1:-1, 1:-1] == 0  # the border's Laplacian sees the padding
    return float(lap[1:-1, 1:-1][inside].mean()) if inside.any() else 0.0


def spectrum_slope(grey: np.ndarray, band: tuple[int, int] = SLOPE_BAND) -> float:
    """Slope of log radially averaged power against log frequency (cycles per image width)."""
    h, w = grey.shape
    window = np.outer(np.hanning(h), np.hanning(w))
    power = np.abs(np.fft.fftshift(np.fft.fft2((grey - grey.mean()) * window))) ** 2
    fy, fx = np.meshgrid((np.arange(h) - h // 2) * w / h, np.arange(w) - w // 2, indexing="ij")
    radius = np.hypot(fx, fy).round().astype(int)
    lo, hi = band[0], min(band[1], w // 2 - 1)
    sums = np.bincount(radius.ravel(), power.ravel())
    counts = np.bincount(radius.ravel())
    f = np.arange(lo, hi + 1)
    mean = sums[f] / np.maximum(counts[f], 1)
    keep = mean > 0
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(f[keep]), np.log(mean[keep]), 1)[0])


def colour_histogram(rgb: np.ndarray, bins: int = HIST_BINS) -> np.ndarray:
    hist = cv2.calcHist([np.ascontiguousarray(rgb)], [0, 1, 2], None, [bins] * 3, [0, 256] * 3).ravel()
    return hist / max(hist.sum(), 1.0)


def image_stats(rgb: np.ndarray, width: int = 256) -> dict:
    """The per-image statistics of the module docstring (and the colour histogram) of an RGB uint8 image."""
    small = resize_width(rgb, width)
    grey = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float32)
    return {
        "texture": texture_energy(grey),
        "saturation": float(cv2.cvtColor(small, cv2.COLOR_RGB2HSV)[..., 1].mean()),
        "spectrum_slope": spectrum_slope(grey),
        "hist": colour_histogram(small),
        **channel_moments(small),
    }


def channel_moments(rgb: np.ndarray) -> dict:
    """Each channel's mean and mean square (0-1) of an RGB uint8 image, and its pixel count: what pooling
    the channel statistics of many images needs."""
    x = rgb.reshape(-1, 3).astype(np.float64) / 255.0
    return {"pixels": len(x), **{f"m1_{c}": float(v) for c, v in zip(CHANNELS, x.mean(0))},
            **{f"m2_{c}": float(v) for c, v in zip(CHANNELS, (x * x).mean(0))}}


def parse_target(text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """``custom-norm`` or six numbers 'mR,mG,mB,sR,sG,sB' (0-1) -> (means, SDs)."""
    if text in TARGETS:
        return TARGETS[text]
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not all(0 <= v <= 1 for v in values) or not all(v > 0 for v in values[3:]):
        raise RealismError(f"--target {text!r}: expected {' or '.join(TARGETS)} or six numbers from 0 to 1, the "
                           "mean and SD of R, G, B: mR,mG,mB,sR,sG,sB (SDs above 0)")
    return tuple(values[:3]), tuple(values[3:])


def channel_table(per_image: pd.DataFrame, target: tuple, target_name: str = "target") -> pd.DataFrame:
    """One row for the target, then per (source, domain), as :func:`summarise` groups them: each channel's
    mean and SD over all the group's pixels, its mean's difference from the target's and its SD as a share
    of the target's."""
    means, sds = target
    rows = [{"source": "target", "domain": target_name,
             **{f"mean_{c}": m for c, m in zip(CHANNELS, means)}, **{f"sd_{c}": v for c, v in zip(CHANNELS, sds)}}]
    for (source, domain), g in _groups(per_image):
        w = g["pixels"].to_numpy(float)
        row = {"source": source, "domain": domain}
        for c, m_t, s_t in zip(CHANNELS, means, sds):
            m1 = float(np.average(g[f"m1_{c}"], weights=w))
            sd = math.sqrt(max(float(np.average(g[f"m2_{c}"], weights=w)) - m1 * m1, 0.0))
            row.update({f"mean_{c}": m1, f"sd_{c}": sd, f"mean_{c}_minus_target": m1 - m_t,
                        f"sd_{c}_of_target": sd / s_t})
        rows.append(row)
    return pd.DataFrame(rows)


def histogram_intersection(p: np.ndarray, q: np.ndarray) -> float:
    return float(np.minimum(p, q).sum())


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, float).reshape(-1, 4), np.asarray(b, float).reshape(-1, 4)
    x1, y1 = np.maximum(a[:, None, 0], b[None, :, 0]), np.maximum(a[:, None, 1], b[None, :, 1])
    x2, y2 = np.minimum(a[:, None, 2], b[None, :, 2]), np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = lambda r: (r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1])  # noqa: E731
    union = area(a)[:, None] + area(b)[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def found(gt_boxes: np.ndarray, det_boxes: np.ndarray, iou: float = FOUND_IOU) -> int:
    """How many ground-truth boxes a one-to-one greedy matching (best IoU first, IoU >= ``iou``) finds."""
    if not len(gt_boxes) or not len(det_boxes):
        return 0
    m = box_iou(gt_boxes, det_boxes)
    used_g, used_d, n = set(), set(), 0
    for flat in np.argsort(-m, axis=None, kind="stable"):
        g, d = np.unravel_index(flat, m.shape)
        if m[g, d] < iou:
            break
        if g not in used_g and d not in used_d:
            used_g.add(g)
            used_d.add(d)
            n += 1
    return n


# ---------------------------------------------------------------- inputs
@dataclass
class Frame:
    """One image to measure: where it is, its domain and, where known, its agents' boxes and kinds."""

    path: Path
    domain: str
    source: str  # real | rendered
    boxes: np.ndarray | None = None  # K x 4 xyxy pixels of the image, None where unknown
    kinds: list[str] = field(default_factory=list)


def _images_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()
                  and not any(part.startswith(".") for part in p.relative_to(folder).parts))


def real_frames(real_dir: Path, boxes_csv: Path | None = None) -> list[Frame]:
    """The real frames of a dataset in the real layout, or of any folder of images (sub-folders = domains)."""
    from edd_sim.data.dataset import DatasetError, load_dataset

    real_dir = Path(real_dir)
    if not real_dir.is_dir():
        raise RealismError(f"REAL_DIR {real_dir}: no such folder; expected a folder of real frames (.png/.jpg)")
    try:
        rows = load_dataset(real_dir)
        frames = [Frame(Path(p), d, "real") for p, d in zip(rows["image_path"], rows["domain"])]
    except DatasetError:
        images = _images_in(real_dir)
        frames = [Frame(p, p.parent.relative_to(real_dir).as_posix() if p.parent != real_dir else "real", "real")
                  for p in images]
    if not frames:
        raise RealismError(f"REAL_DIR {real_dir}: no images (.png, .jpg, .jpeg) found in it or its sub-folders")
    if boxes_csv is not None:
        _attach_boxes(frames, Path(boxes_csv))
    return frames


def _attach_boxes(frames: list[Frame], path: Path) -> None:
    """Boxes CSV: one row per agent, columns image (file name or path relative to REAL_DIR), x1, y1, x2, y2
    (pixels of that image), optional kind (adult, child, dog, cat, robot; default adult)."""
    try:
        table = pd.read_csv(path, dtype={"image": str})
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise RealismError(f"--real-boxes {path}: not a readable CSV ({exc})") from None
    missing = [c for c in BOX_COLUMNS if c not in table.columns]
    if missing:
        raise RealismError(f"--real-boxes {path}: missing columns {missing}; expected {', '.join(BOX_COLUMNS)} "
                           f"and optionally kind ({', '.join(BOX_KINDS)})")
    kinds = table["kind"].fillna("adult").astype(str) if "kind" in table.columns else pd.Series(["adult"] * len(table))
    bad = [k for k in kinds if k not in BOX_KINDS]
    if bad:
        raise RealismError(f"--real-boxes {path}: column kind: unknown {bad[0]!r}; allowed: {', '.join(BOX_KINDS)}")
    try:
        xyxy = table[list(BOX_COLUMNS[1:])].astype(float).to_numpy()
    except ValueError:
        raise RealismError(f"--real-boxes {path}: columns x1, y1, x2, y2 must be numbers (pixels)") from None
    by_name: dict[str, Frame] = {}
    for frame in frames:
        by_name.setdefault(frame.path.name, frame)
        frame.boxes, frame.kinds = np.zeros((0, 4)), []  # a frame the CSV lists no agent for has none
    for line, (name, box, kind) in enumerate(zip(table["image"], xyxy, kinds), start=2):
        frame = by_name.get(Path(str(name)).name)
        if frame is None:
            raise RealismError(f"--real-boxes {path}: line {line}: image {name!r} is not in REAL_DIR")
        frame.boxes = np.vstack([frame.boxes, box[None]])
        frame.kinds.append(kind)


def rendered_frames(data: Path) -> list[Frame]:
    """A rendered dataset's frames with their agents' boxes from the masks (sidecar boxes where recorded)."""
    from edd_sim.data.dataset import DatasetError, instance_kinds, load_dataset, read_instance_map, read_scene, sidecar_boxes
    from edd_sim.scene.frame import Detections, present_ids

    try:
        rows = load_dataset(data)
    except DatasetError as exc:
        raise RealismError(f"DATA {exc}") from None
    frames = []
    for row in rows.itertuples():
        if not row.mask_path or not row.scene_path:
            raise RealismError(f"DATA {data}: {row.image_path} has no Masks/ or Scenes/ sidecar; expected a "
                               "dataset made by `edd-sim generate`")
        try:
            scene = read_scene(row.scene_path)
            kinds = instance_kinds(row.scene_path, scene)
            boxes = sidecar_boxes(scene)
            if boxes is None:  # datasets written before the sidecar recorded boxes: from the mask
                instances = read_instance_map(row.mask_path)
                box_ids = present_ids(instances, kinds)
                boxes_xyxy = Detections.from_instances(instances, kinds, ids=box_ids).boxes
            else:
                boxes_xyxy, box_ids = boxes.boxes, boxes.ids
        except DatasetError as exc:
            raise RealismError(f"DATA {exc}") from None
        frames.append(Frame(Path(row.image_path), row.domain, "rendered", np.asarray(boxes_xyxy, float).reshape(-1, 4),
                            [kinds[k] for k in box_ids]))
    return frames


def parse_detectors(text: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if names == ("none",):
        return ()
    bad = [n for n in names if n not in DETECTORS]
    if bad or not names:
        raise RealismError(f"--detectors {text!r}: unknown {bad[0] if bad else 'empty list'}; allowed: "
                           f"{', '.join(DETECTORS)} (comma-separated) or none")
    return names


# ---------------------------------------------------------------- the table
def _read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise RealismError(f"{path}: not a readable image")
    return np.ascontiguousarray(image[..., ::-1])


def measure(frames: Iterable[Frame], width: int = 256, detectors: dict[str, Callable] | None = None) -> pd.DataFrame:
    """One row per frame: its statistics, agent box heights and, per detector, people found of people boxed."""
    rows = []
    for frame in frames:
        rgb = _read_rgb(frame.path)
        stats = image_stats(rgb, width)
        row = {"source": frame.source, "domain": frame.domain, "image": str(frame.path), **stats}
        known = frame.boxes is not None
        heights = (frame.boxes[:, 3] - frame.boxes[:, 1]) / rgb.shape[0] if known else np.zeros(0)
        row["box_heights"] = heights.tolist() if known else None
        people = frame.boxes[[k in PEOPLE for k in frame.kinds]] if known and len(frame.kinds) else np.zeros((0, 4))
        row["people"] = len(people) if known else None
        for name, detect in (detectors or {}).items():
            row[f"found_{name}"] = found(people, detect(rgb).boxes) if known and len(people) else (0 if known else None)
        rows.append(row)
    return pd.DataFrame(rows)


def _groups(per_image: pd.DataFrame) -> list:
    groups = [((s, d), g) for (s, d), g in per_image.groupby(["source", "domain"], sort=False)]
    return groups + [((s, "all"), g) for s, g in per_image.groupby("source", sort=False) if g["domain"].nunique() > 1]


def summarise(per_image: pd.DataFrame, detectors: Iterable[str] = ()) -> pd.DataFrame:
    """One row per (source, domain) plus one per source over all its domains."""
    real = per_image[per_image["source"] == "real"]
    reference = np.mean(np.stack(real["hist"].to_list()), axis=0) if len(real) else None
    out = []
    for (source, domain), g in _groups(per_image):
        heights = [h for hs in g["box_heights"] if hs is not None for h in hs]
        boxed = g["people"].dropna()
        row = {"source": source, "domain": domain, "images": len(g), "texture": g["texture"].mean(),
               "saturation": g["saturation"].mean(), "spectrum_slope": g["spectrum_slope"].mean(),
               "colour_match": (histogram_intersection(np.mean(np.stack(g["hist"].to_list()), axis=0), reference)
                                if reference is not None else math.nan),
               "agents": len(heights) if g["box_heights"].notna().any() else math.nan,
               "agent_height_mean": float(np.mean(heights)) if heights else math.nan,
               "agent_height_median": float(np.median(heights)) if heights else math.nan,
               "people": float(boxed.sum()) if len(boxed) else math.nan}
        for name in detectors:
            hits = g[f"found_{name}"].dropna()
            row[f"found_{name}"] = float(hits.sum() / boxed.sum()) if len(boxed) and boxed.sum() else math.nan
        out.append(row)
    return pd.DataFrame(out)


COUNTS = ("images", "agents", "people")


def _fmt(value, digits: int = 2) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{value:.{digits}f}"


def markdown(table: pd.DataFrame, detectors: Iterable[str] = ()) -> str:
    columns = [("source", "source"), ("domain", "domain"), ("images", "images"), ("texture", "texture"),
               ("saturation", "saturation"), ("colour_match", "colour match"), ("spectrum_slope", "spectrum slope"),
               ("agents", "agents"), ("agent_height_mean", "agent height (mean)"),
               ("agent_height_median", "agent height (median)"), ("people", "people boxed"),
               *[(f"found_{d}", f"found by {d}") for d in detectors]]
    lines = ["| " + " | ".join(title for _, title in columns) + " |", "|" + "---|" * len(columns)]
    for row in table.to_dict("records"):
        cells = [row[key] if isinstance(row[key], str) else _fmt(row[key], 0 if key in COUNTS else 1 if key == "saturation" else 2)
                 for key, _ in columns]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def channels_markdown(channels: pd.DataFrame) -> str:
    """The channel table: mean and SD per channel; under each group, its difference from the target."""
    lines = ["| source | domain | mean R, G, B | SD R, G, B | mean - target | SD / target |", "|---|---|---|---|---|---|"]
    for row in channels.to_dict("records"):
        cells = [row["source"], row["domain"], " ".join(f"{row[f'mean_{c}']:.3f}" for c in CHANNELS),
                 " ".join(f"{row[f'sd_{c}']:.3f}" for c in CHANNELS)]
        if row["source"] == "target":
            cells += ["", ""]
        else:
            cells += [" ".join(f"{row[f'mean_{c}_minus_target']:+.3f}" for c in CHANNELS),
                      " ".join(f"{row[f'sd_{c}_of_target']:.2f}" for c in CHANNELS)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def make_detectors(names: Iterable[str]) -> dict[str, Callable]:
    from edd_sim.segmentation import make_source

    out = {}
    for name in names:
        try:
            out[name] = make_source(name)
        except ImportError as exc:
            raise RealismError(f"--detectors {name}: cannot run here ({exc})") from None
    return out


def compare(real_dir: Path | None, data: Path, *, out: Path, width: int = 256, detectors: Iterable[str] = DETECTORS,
            real_boxes: Path | None = None, log: Callable[[str], None] = lambda _: None,
            target: str = "custom-norm") -> dict[str, Path]:
    """Measure both folders (``real_dir`` None: the rendered frames alone) and write ``realism.csv`` (per
    domain), ``realism-channels.csv`` (channel statistics against ``target``, :func:`parse_target`),
    ``realism-images.csv`` and ``realism.md``."""
    if not 32 <= width <= 4096:
        raise RealismError(f"--width {width}: expected 32-4096 pixels")
    target_values = parse_target(target)
    if real_dir is None and real_boxes is not None:
        raise RealismError("--real-boxes needs REAL_DIR: give the real frames before DATA")
    real = real_frames(Path(real_dir), real_boxes) if real_dir is not None else []
    rendered = rendered_frames(Path(data))
    detectors = tuple(detectors)
    runners = make_detectors(detectors)
    log(f"measuring {len(real)} real and {len(rendered)} rendered frames at {width} px wide"
        + (f"; detectors: {', '.join(detectors)}" if detectors else ""))
    per_image = measure([*real, *rendered], width, runners)
    table = summarise(per_image, detectors)
    channels = channel_table(per_image, target_values, target if target in TARGETS else "given")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"table": out / "realism.csv", "images": out / "realism-images.csv", "markdown": out / "realism.md",
             "channels": out / "realism-channels.csv"}
    table.to_csv(paths["table"], index=False, float_format="%.4f")
    channels.to_csv(paths["channels"], index=False, float_format="%.4f")
    moments = [c for c in per_image.columns if c == "pixels" or c[:3] in ("m1_", "m2_")]
    per_image.drop(columns=["hist", *moments]).to_csv(paths["images"], index=False, float_format="%.4f",
                                                      quoting=csv.QUOTE_MINIMAL)
    title = f"{real_dir} (real) vs {data} (rendered)" if real_dir is not None else f"{data} (rendered)"
    paths["markdown"].write_text(f"# Realism: {title}\n\nStatistics at {width} px wide; definitions in "
                                 "docs/realism.md.\n\n" + markdown(table, detectors)
                                 + f"\nPixel mean and SD per channel (0-1) against the target ({target}):\n\n"
                                 + channels_markdown(channels))
    return paths
