"""The one loader for real and rendered datasets (DESIGN.md, "Dataset on disk").

Layout (the real MannersDB+ / OfficeDB layout; rendered data adds sidecars)::

    ROOT/<COLLECTION>/<Robot>/Images/<Domain>_<ref>.png        (OfficeDB, rendered)
    ROOT/<COLLECTION>/<Robot>/Images/<ref>_<features...>.png   (MannersDB+ home)
    ROOT/<COLLECTION>/<Robot>/Annotations/*.csv                IMAGE_ID, the nine actions, Reason
    ROOT/<COLLECTION>/<Robot>/Masks/<Domain>_<ref>.png         rendered only: uint16 instance map
    ROOT/<COLLECTION>/<Robot>/Scenes/<Domain>_<ref>.json       rendered only: SceneConfig, instance table, ...

``ROOT`` may also be a single collection (``ROOT/<Robot>/Annotations``).

Annotation rows are one per rater; ``IMAGE_ID`` (``Pepper_BigOffice-2_17``) is split
with ``split('_', 2)`` into robot, domain and ref, and scores are averaged per image.

Duplicates: repeated ``IMAGE_ID`` rows are normal (one per rater). It is an error
when (a) an annotation file has a ``Rater`` column and the same (IMAGE_ID, Rater)
pair appears twice, (b) a file without a ``Rater`` column repeats a row verbatim
(every column, the Reason too: a copied line counts one rater twice; raters who
really answered alike are told apart by a ``Rater`` column), or (c) the same
``IMAGE_ID`` is annotated in two different ``<COLLECTION>/<Robot>`` folders (it
would name two different images, and the image id is the key of predictions and
Detections files).

Files and folders whose names start with ``.`` are never read (temporaries live in
``.tmp/``; see :func:`edd_sim.io.atomic_path`). An image ref must be a plain name
(no path separators, no ``..``): it becomes part of the mask and sidecar paths.

Every error is a :class:`DatasetError` naming the file (and the CSV line where
there is one).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS, PAPER_DOMAINS, SCORE_MAX, SCORE_MIN
from edd_sim.errors import EddSimError

DOMAIN_ID = re.compile(r"^[A-Z][A-Za-z0-9]*(-[A-Za-z0-9]+)*$")
REF = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+ -]*$")  # one path component once ".." is excluded
MIN_IMAGE_SIDE = 32  # pixels; smaller images get a warning
REQUIRED_COLUMNS = ("IMAGE_ID", *ACTIONS)
RATER_COLUMN = "Rater"
COLUMNS = ("image_id", "image_path", "robot", "domain", "ref", *ACTIONS, "n_raters", "mask_path", "scene_path",
           "collection")


class DatasetError(EddSimError):
    """Bad dataset input; the message names the file (and CSV line) and what is wrong."""


def known_domains() -> set[str]:
    """The paper's domains plus every domain with a spec in ``scenes/`` (when specs are readable)."""
    known = set(PAPER_DOMAINS)
    try:
        from edd_sim.scene.spec import spec_files

        known |= set(spec_files())
    except Exception:  # no scenes folder yet, or a broken spec: the paper's domains still load
        pass
    return known


def _visible(paths, base: Path):
    """``paths`` without hidden ones below ``base`` (a name starting with ``.``: temporaries, backups)."""
    return [p for p in paths if not any(part.startswith(".") for part in p.relative_to(base).parts)]


def _robot_dirs(root: Path) -> list[Path]:
    """Folders that hold ``Annotations/`` at ROOT/<COLLECTION>/<Robot> or ROOT/<Robot>."""
    dirs = sorted({p.parent.parent for p in _visible(root.glob("*/*/Annotations/*.csv"), root)})
    if not dirs:
        dirs = sorted({p.parent.parent for p in _visible(root.glob("*/Annotations/*.csv"), root)})
    return dirs


def _read_csv(path: Path) -> pd.DataFrame:
    try:
        table = pd.read_csv(path, dtype={"IMAGE_ID": str})
    except UnicodeDecodeError:
        raise DatasetError(_not_utf8(path)) from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise DatasetError(f"{path}: not a readable CSV: {exc}") from None
    if table.empty:
        raise DatasetError(f"{path}: no data rows, only the header; an annotation file holds one row per image "
                           "and rater (remove the file if its domain has no images)")
    table.columns = [str(c).strip() for c in table.columns]
    if "IMAGE_ID" in table.columns:
        table["IMAGE_ID"] = table["IMAGE_ID"].str.strip()
    missing = [c for c in REQUIRED_COLUMNS if c not in table.columns]
    if missing:
        raise DatasetError(f"{path}: missing columns {missing}; expected IMAGE_ID, the nine actions "
                           f"({', '.join(ACTIONS)}) and Reason")
    return table


def _not_utf8(path: Path) -> str:
    """Where a CSV stops being UTF-8: its line and column, and the byte found there."""
    raw = Path(path).read_bytes()
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        column = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        return (f"{path}: line {line}, column {column}: byte 0x{raw[exc.start]:02x} is not UTF-8; save the file as "
                "UTF-8 (for example: iconv -f latin1 -t utf-8)")
    return f"{path}: not a readable CSV (not UTF-8)"


def _check_rows(path: Path, table: pd.DataFrame, known: set[str]) -> pd.DataFrame:
    """Validate one annotation file and add robot/domain/ref columns."""
    line = table.index.to_numpy() + 2  # CSV line numbers (header is line 1)
    ids = table["IMAGE_ID"]
    for i, value in enumerate(ids):
        parts = str(value).split("_", 2) if isinstance(value, str) else []
        if len(parts) != 3 or not all(parts):
            raise DatasetError(f"{path}: line {line[i]}: IMAGE_ID {value!r} is not <Robot>_<Domain>_<ref>")
    parts = ids.str.split("_", n=2, expand=True)
    table = table.assign(robot=parts[0], domain=parts[1], ref=parts[2])
    unsafe = [i for i, ref in enumerate(table["ref"]) if not REF.match(ref) or ".." in ref]
    if unsafe:
        i = unsafe[0]
        raise DatasetError(f"{path}: line {line[i]}: IMAGE_ID {ids.iloc[i]!r}: its ref {table['ref'].iloc[i]!r} "
                           "must be a plain name (letters, digits, . _ + - and spaces; no '/' or '..')")
    for domain in table["domain"].unique():
        first = int(line[np.flatnonzero(table["domain"].to_numpy() == domain)[0]])
        if not DOMAIN_ID.match(domain):
            raise DatasetError(f"{path}: line {first}: domain {domain!r} is not a domain id "
                               "(CamelCase words joined by '-')")
        if domain not in known:
            raise DatasetError(f"{path}: line {first}: unknown domain {domain!r}; known: {', '.join(sorted(known))} "
                               "(add a spec YAML to scenes/ for a new domain)")
    scores = table[list(ACTIONS)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
    bad = ~np.isfinite(scores) | (scores < SCORE_MIN) | (scores > SCORE_MAX)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raw = table[ACTIONS[c]].iloc[r]
        raise DatasetError(f"{path}: line {line[r]}: score {raw!r} for {ACTIONS[c]!r} of {ids.iloc[r]} "
                           f"is not a number in {SCORE_MIN}-{SCORE_MAX}")
    table[list(ACTIONS)] = scores
    if RATER_COLUMN in table.columns:
        dup = table.duplicated(["IMAGE_ID", RATER_COLUMN])
        if dup.any():
            r = int(np.flatnonzero(dup)[0])
            raise DatasetError(f"{path}: line {line[r]}: rater {table[RATER_COLUMN].iloc[r]} rated "
                               f"{ids.iloc[r]} twice")
    else:
        key = pd.util.hash_pandas_object(table.drop(columns=["robot", "domain", "ref"]), index=False)
        dup = key.duplicated(keep=False).to_numpy()
        if dup.any():
            rows = np.flatnonzero(key.to_numpy() == key.iloc[int(np.flatnonzero(dup)[0])])
            raise DatasetError(f"{path}: lines {line[rows[0]]} and {line[rows[1]]} are the same row for "
                               f"{ids.iloc[rows[0]]} (a copied line counts one rater twice); remove the copy, or "
                               f"add a {RATER_COLUMN} column if two raters really answered alike")
    return table


def _image_index(images: Path) -> tuple[set[str], dict[str, list[str]]]:
    """File names in Images/ and, for MannersDB+ home naming, ref -> names ``<ref>_*.png``."""
    names = {p.name for p in images.glob("*.png") if not p.name.startswith(".")} if images.is_dir() else set()
    by_ref: dict[str, list[str]] = {}
    for name in names:
        by_ref.setdefault(name.split("_", 1)[0], []).append(name)
    return names, by_ref


def _find_image(folder: Path, names: set[str], by_ref: dict[str, list[str]], domain: str, ref: str,
                source: Path) -> Path:
    office = f"{domain}_{ref}.png"
    if office in names:
        return folder / "Images" / office
    home = [n for n in by_ref.get(ref, []) if n.startswith(f"{ref}_")]
    if len(home) == 1:
        return folder / "Images" / home[0]
    if len(home) > 1:
        raise DatasetError(f"{source}: image ref {ref!r} matches several files in {folder / 'Images'}: "
                           f"{sorted(home)[:3]}")
    raise DatasetError(f"{source}: no image for {domain}_{ref}: looked for {folder / 'Images' / office} "
                       f"and {folder / 'Images'}/{ref}_*.png")


def _folder_rows(folder: Path, known: set[str], robot: str | None, wanted) -> pd.DataFrame:
    """One row per image annotated in ``folder/Annotations/*.csv`` (raters pooled over its files)."""
    tables = []
    for csv in sorted(_visible((folder / "Annotations").glob("*.csv"), folder)):
        table = _check_rows(csv, _read_csv(csv), known)
        mismatch = table["robot"].str.lower() != folder.name.lower()
        if mismatch.any():
            r = int(np.flatnonzero(mismatch)[0])
            raise DatasetError(f"{csv}: line {r + 2}: IMAGE_ID {table['IMAGE_ID'].iloc[r]} names robot "
                               f"{table['robot'].iloc[r]!r} but the file is in the {folder.name!r} folder")
        tables.append(table.assign(_csv=str(csv)))
    table = pd.concat(tables, ignore_index=True)
    if RATER_COLUMN in table.columns:
        dup = table.duplicated(["IMAGE_ID", RATER_COLUMN]) & table[RATER_COLUMN].notna()
        if dup.any():
            r = int(np.flatnonzero(dup)[0])
            raise DatasetError(f"{table['_csv'].iloc[r]}: rater {table[RATER_COLUMN].iloc[r]} rated "
                               f"{table['IMAGE_ID'].iloc[r]} twice")
    if robot is not None:
        table = table[table["robot"].str.lower() == robot.lower()]
    if wanted is not None:
        table = table[table["domain"].isin(wanted)]
    if table.empty:
        return table
    grouped = table.groupby("IMAGE_ID", sort=False)
    out = grouped[list(ACTIONS)].mean()
    out["n_raters"] = grouped.size()
    first = grouped.first()
    out[["robot", "domain", "ref", "_csv"]] = first[["robot", "domain", "ref", "_csv"]]
    names, by_ref = _image_index(folder / "Images")
    images, masks, scenes = [], [], []
    for image_id, dom, ref, csv in zip(out.index, out["domain"], out["ref"], out["_csv"]):
        images.append(str(_find_image(folder, names, by_ref, dom, ref, Path(csv))))
        mask, scene = folder / "Masks" / f"{dom}_{ref}.png", folder / "Scenes" / f"{dom}_{ref}.json"
        masks.append(str(mask) if mask.exists() else None)
        scenes.append(str(scene) if scene.exists() else None)
    out["image_path"], out["mask_path"], out["scene_path"] = images, masks, scenes
    out["collection"] = folder.parent.name
    return out.rename_axis("image_id").reset_index()


def load_dataset(root: str | Path, robot: str | None = None, domains: str | Sequence[str] | None = None) -> pd.DataFrame:
    """All annotated images under a dataset root as one row per image (raters averaged).

    Real (MannersDB+, OfficeDB) and rendered datasets are read alike.

    Args:
        root: The dataset root (``ROOT/<COLLECTION>/<Robot>/Annotations/*.csv``).
        robot: Keep one embodiment (case-insensitive; the paper uses ``Pepper``); None keeps all.
        domains: A domain id or a list of them to keep; each must have images. None keeps all.

    Returns:
        One row per image, sorted by domain (paper order first), robot and ref. Columns:
        image_id, image_path, robot, domain, ref, the nine actions (mean score 1-5), n_raters,
        mask_path, scene_path (None where absent), collection.

    Raises:
        DatasetError: No such folder, no annotations, or an image id annotated twice.
    """
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: no such dataset folder")
    dirs = _robot_dirs(root)
    if not dirs:
        raise DatasetError(f"{root}: no annotation files: expected ROOT/<COLLECTION>/<Robot>/Annotations/*.csv")
    known = known_domains()
    wanted = None if domains is None else [domains] if isinstance(domains, str) else list(domains)
    frames = [f for f in (_folder_rows(d, known, robot, wanted) for d in dirs) if not f.empty]
    if not frames:
        what = f" for robot {robot!r}" if robot else ""
        raise DatasetError(f"{root}: no annotated images{what}{' in ' + ', '.join(wanted) if wanted else ''}")
    df = pd.concat(frames, ignore_index=True)
    dup = df["image_id"].duplicated(keep=False)
    if dup.any():
        a, b = df[dup].groupby("image_id")["_csv"].agg(list).iloc[0][:2]
        raise DatasetError(f"{b}: IMAGE_ID {df[dup]['image_id'].iloc[0]} is also annotated in {a}: "
                           "one image id must name one image")
    if wanted is not None:
        empty = [d for d in wanted if d not in set(df["domain"])]
        if empty:
            raise DatasetError(f"{root}: no images for domain(s) {empty}; found {sorted(set(df['domain']))}")
    order = {d: i for i, d in enumerate(PAPER_DOMAINS)}
    df["_d"] = df["domain"].map(lambda d: order.get(d, len(order)))
    df["_r"] = df["ref"].map(lambda r: f"0{int(r):012d}" if str(r).isdigit() else f"1{r}")
    df = df.sort_values(["_d", "domain", "robot", "_r"], kind="stable")
    df["n_raters"] = df["n_raters"].astype(int)
    df[list(ACTIONS)] = df[list(ACTIONS)].astype(float)
    df = df[list(COLUMNS)].reset_index(drop=True)
    for column in ("mask_path", "scene_path"):
        df[column] = df[column].astype(object).where(df[column].notna(), None)
    return df


PNG_COLOURS = {0: "greyscale", 2: "RGB", 3: "palette", 4: "greyscale+alpha", 6: "RGBA"}


def image_format(path: str) -> tuple[str | None, int, int]:
    """(what it is if not 8-bit RGB, else None; width; height) from the file's header."""
    with open(path, "rb") as f:
        head = f.read(26)
    if head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR":  # PNG: IHDR has the bit depth
        depth, colour = head[24], head[25]
        w, h = int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
        odd = None if (depth, colour) == (8, 2) else f"{depth}-bit {PNG_COLOURS.get(colour, colour)}"
        return odd, w, h
    from PIL import Image

    with Image.open(path) as image:
        return (None if image.mode == "RGB" else f"mode {image.mode}"), *image.size


def image_warnings(df: pd.DataFrame, min_side: int = MIN_IMAGE_SIDE) -> list[str]:
    """Warnings (one line each, with the count) for images that are not 8-bit RGB or are tiny.

    Reads only the image headers. Both still load (converted to 8-bit RGB, resized to
    the training size), but the results may not mean what they seem. A file that is not
    a readable image is a DatasetError naming it.
    """
    from PIL import UnidentifiedImageError

    odd, small = [], []
    for path in df["image_path"]:
        try:
            what, w, h = image_format(path)
        except (OSError, UnidentifiedImageError) as exc:
            raise DatasetError(f"{path}: not a readable image ({exc})") from None
        if what:
            odd.append(f"{Path(path).name}: {what}")
        if min(w, h) < min_side:
            small.append(f"{Path(path).name}: {w}x{h}")
    out = []
    if odd:
        out.append(f"{len(odd)} of {len(df)} images are not 8-bit RGB and are converted to it (e.g. {odd[0]})")
    if small:
        out.append(f"{len(small)} of {len(df)} images are smaller than {min_side} px on a side (e.g. {small[0]})")
    return out


# ---------------------------------------------------------------- rendered sidecars
def read_scene(scene_path: str | Path) -> dict:
    """A rendered scene's sidecar ``Scenes/<Domain>_<ref>.json``, parsed."""
    path = Path(scene_path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise DatasetError(f"{path}: cannot read scene file: {exc}") from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object")
    return data


def instance_kinds(scene_path: str | Path, scene: dict | None = None) -> dict[int, str]:
    """The instance table of a rendered scene: instance id -> agent kind.

    Reads ``Scenes/<Domain>_<ref>.json``'s ``"instances"`` entry (or that of ``scene``,
    the file already read by :func:`read_scene`), a mapping from the instance id (as a
    string) to ``{"kind": "adult"|"child"|"dog"|"cat"|"robot", ...}`` (or directly to
    the kind string).
    """
    path = Path(scene_path)
    data = read_scene(path) if scene is None else scene
    table = data.get("instances")
    if not isinstance(table, dict):
        raise DatasetError(f"{path}: field 'instances': expected a mapping instance id -> {{'kind': ...}}")
    kinds = {}
    for key, value in table.items():
        kind = value.get("kind") if isinstance(value, dict) else value
        if not str(key).isdigit() or not isinstance(kind, str):
            raise DatasetError(f"{path}: field 'instances.{key}': expected an integer id with a 'kind'")
        kinds[int(key)] = kind
    return kinds


class SidecarBoxes(NamedTuple):
    """The visible agents as the generator recorded them in a scene sidecar."""

    ids: list[int]  # ascending instance ids with pixels in the map (= frame.present_ids of the map)
    boxes: np.ndarray  # float32 K x 4 xyxy image pixels, one per id (the ground-truth Detections' boxes)
    shape: tuple[int, int]  # the image size (H, W)


def sidecar_boxes(scene: dict) -> SidecarBoxes | None:
    """The visible agents' ids and boxes as the generator records them, without reading the mask; None
    where the sidecar does not record them (datasets written before it did)."""
    table, size = scene.get("instances"), scene.get("image_size")
    if not isinstance(table, dict) or not isinstance(size, list) or len(size) != 2:
        return None
    ids, boxes = [], []
    for key in sorted(table, key=lambda k: int(k) if str(k).isdigit() else -1):
        info = table[key]
        if not isinstance(info, dict) or not isinstance(info.get("pixels"), int):
            return None
        if int(key) > 0 and info["pixels"] > 0:
            if not isinstance(info.get("box"), list) or len(info["box"]) != 4:
                return None
            ids.append(int(key))
            boxes.append(info["box"])
    return SidecarBoxes(ids, np.asarray(boxes, np.float32).reshape(-1, 4), (int(size[0]), int(size[1])))


def read_instance_map(mask_path: str | Path, dtype=np.int32) -> np.ndarray:
    """A rendered ``Masks/*.png`` uint16 instance map as ``dtype`` HxW (0 = environment; ``np.uint16``
    keeps the file's values without a conversion)."""
    import cv2

    image = cv2.imread(str(mask_path), cv2.IMREAD_UNCHANGED)
    if image is None or image.ndim != 2:
        raise DatasetError(f"{mask_path}: not a single-channel instance map PNG")
    return image if image.dtype == dtype else image.astype(dtype)


def gt_detections(row) -> "Detections":  # noqa: F821
    """Ground-truth Detections of a rendered image from its mask and scene sidecars."""
    from edd_sim.scene.frame import Detections

    if not row["mask_path"] or not row["scene_path"]:
        raise DatasetError(f"{row['image_path']}: no Masks/ or Scenes/ sidecar for ground-truth detections "
                           "(real data needs a --detections file)")
    return Detections.from_instances(read_instance_map(row["mask_path"]), instance_kinds(row["scene_path"]))


# ---------------------------------------------------------------- writer
# The writer for rendered samples (write_sample) lives here too; added by the dataset issue.
