"""``edd-sim export``: a dataset root as Hugging Face Parquet shards or WebDataset tar shards, with a card.

One record per image, the same in both formats (:func:`records`):

- ``image``: the PNG file as written (Hugging Face: an ``Image`` feature; WebDataset: ``<key>.png``);
- ``image_id``, ``domain``, ``robot``, ``ref``, ``collection``;
- ``scores``: the raters' mean of the nine actions (1-5, in ``actions`` order, the card lists it),
  ``n_raters``, ``raters`` (names) and ``rater_scores`` (R x 9, each rater's answers);
- ``expected``: the noise-free expected scores of a rendered image (null for real data);
- ``height``, ``width``; ``classes`` (human, robot, dog, cat), ``boxes`` (xyxy pixels, x2/y2 exclusive) and
  ``masks`` of the visible agents: COCO compressed RLE, ``{"size": [H, W], "counts": str}``, the encoding
  of edd-sim's Detections files (:mod:`edd_sim.data.detections_io`); ``pycocotools.mask.decode`` (or
  :func:`edd_sim.data.detections_io.decode_masks`, ``counts`` as bytes) gives the H x W masks back.

WebDataset shards put everything but the image in ``<key>.json`` (key: the image id with ``.`` replaced
by ``_``, which WebDataset reads as the start of an extension). A shard closes once it would pass
``shard_mb`` megabytes (one image may make it larger). The dataset card ``README.md`` records the source,
the generating specs' digests, seeds, the edd-sim version, the licence and how the labels were made.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import yaml

from edd_sim import __version__
from edd_sim.errors import EddSimError
from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import gt_detections, load_dataset
from edd_sim.data.detections_io import encode_masks
from edd_sim.data.samples import expected_scores, rater_answers

FORMATS = {"hf": ("hf", "datasets"), "webdataset": ("webdataset", "webdataset")}  # format -> (extra, module)


class ExportError(EddSimError):
    """Bad export input, or a missing extra; the message names the option and what is allowed."""


def require(fmt: str):
    """The library ``--format fmt`` writes with; ExportError naming the extra when it is not installed."""
    import importlib

    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    extra, module = FORMATS[fmt]
    try:
        return importlib.import_module(module)
    except ImportError:
        raise ExportError(f"--format {fmt} needs the {extra} extra: pip install 'edd-sim[{extra}]' "
                          f"(the {module} package)") from None


def records(df) -> Iterator[dict]:
    """The export record of every row of ``df`` (rows of :func:`load_dataset`); see the module."""
    answers = rater_answers(df)
    for row in df.to_dict("records"):
        record = {"image": Path(row["image_path"]).read_bytes(), "image_id": row["image_id"],
                  "domain": row["domain"], "robot": row["robot"], "ref": str(row["ref"]),
                  "collection": row["collection"], "scores": [float(row[a]) for a in ACTIONS],
                  "n_raters": int(row["n_raters"]), "raters": answers[row["image_id"]].raters,
                  "rater_scores": answers[row["image_id"]].scores.tolist()}
        expected = expected_scores(row)
        record["expected"] = None if expected is None else expected.tolist()
        classes, boxes, masks, shape = [], [], [], None
        if row["mask_path"] and row["scene_path"]:
            det = gt_detections(row)
            shape = det.shape
            classes, boxes = list(det.classes), det.boxes.tolist()
            masks = [{"size": [int(shape[0]), int(shape[1])], "counts": c.decode("ascii")}
                     for c in encode_masks(det.masks)]
        record.update(height=None if shape is None else int(shape[0]), width=None if shape is None else int(shape[1]),
                      classes=classes, boxes=boxes, masks=masks)
        yield record


def _shards(df, shard_mb: float) -> list[list[int]]:
    """Row positions per shard: consecutive rows until their image files would pass ``shard_mb``."""
    limit, shards, size = shard_mb * 1e6, [[]], 0
    for i, path in enumerate(df["image_path"]):
        n = os.stat(path).st_size
        if shards[-1] and size + n > limit:
            shards.append([])
            size = 0
        shards[-1].append(i)
        size += n
    return shards


def hf_features():
    """The Hugging Face ``Features`` of an exported record."""
    from datasets import Features, Image, List, Value

    return Features({
        "image": Image(), "image_id": Value("string"), "domain": Value("string"), "robot": Value("string"),
        "ref": Value("string"), "collection": Value("string"), "scores": List(Value("float32"), length=9),
        "n_raters": Value("int32"), "raters": List(Value("string")), "rater_scores": List(List(Value("float32"), length=9)),
        "expected": List(Value("float32"), length=9), "height": Value("int32"), "width": Value("int32"),
        "classes": List(Value("string")), "boxes": List(List(Value("float32"), length=4)),
        "masks": List({"size": List(Value("int32"), length=2), "counts": Value("string")}),
    })


def _check_out(out: Path, overwrite: bool) -> None:
    if out.exists() and not out.is_dir():
        raise ExportError(f"{out}: OUT exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ExportError(f"{out}: OUT is not empty; give another folder or add --overwrite (it empties it)")
        shutil.rmtree(out)


def export(data: str | Path, out: str | Path, *, fmt: str = "hf", shard_mb: float = 256.0, robot: str | None = None,
           license: str | None = None, overwrite: bool = False) -> list[Path]:
    """Write the images of ``data`` to ``out`` as ``fmt`` shards plus the card ``README.md``.

    Args:
        data: A dataset folder (``edd-sim generate``'s, or real data in the same layout).
        out: The folder to write; it must not exist or be empty, unless ``overwrite``.
        fmt: ``hf`` (Parquet shards for Hugging Face ``datasets``) or ``webdataset`` (tar shards).
        shard_mb: The most megabytes per shard (an image larger than that gets a shard of its own).
        robot: Keep only the images of this robot (all when None).
        license: The card's licence id (default: ``mit`` for data ``generate`` wrote, the licence of edd-sim
            that made every pixel and label; ``other`` for real data, whose own licence applies).
        overwrite: Replace what ``out`` holds.

    Returns:
        The shard files written, in order.
    """
    library = require(fmt)
    if not (isinstance(shard_mb, (int, float)) and shard_mb > 0):
        raise ExportError(f"--shard-mb must be a positive number of megabytes, got {shard_mb!r}")
    df = load_dataset(data, robot=robot)
    out = Path(out)
    _check_out(out, overwrite)
    shards = _shards(df, shard_mb)
    rows = records(df)
    written = []
    if fmt == "hf":
        features = hf_features()
        (out / "data").mkdir(parents=True, exist_ok=True)
        quiet = library.are_progress_bars_disabled()
        library.disable_progress_bars()  # a bar per shard ("Creating parquet from Arrow format")
        try:
            for k, shard in enumerate(shards):
                path = out / "data" / f"train-{k:05d}-of-{len(shards):05d}.parquet"
                part = [next(rows) for _ in shard]
                for r in part:
                    r["image"] = {"bytes": r["image"], "path": f"{r['image_id']}.png"}
                library.Dataset.from_list(part, features=features).to_parquet(str(path))
                written.append(path)
        finally:
            if not quiet:
                library.enable_progress_bars()
    else:
        out.mkdir(parents=True, exist_ok=True)
        writer = library.ShardWriter(str(out / "shard-%06d.tar"), maxsize=int(shard_mb * 1e6), verbose=0)
        with writer:
            for r in rows:
                writer.write({"__key__": r["image_id"].replace(".", "_"), "png": r.pop("image"), "json": r})
        written = sorted(out.glob("shard-*.tar"))
    (out / "README.md").write_text(card(data, df, fmt=fmt, shards=written, license=license))
    return written


def _manifests(df) -> dict[str, dict]:
    """collection name -> its manifest.json (data ``generate`` wrote), for the collections of ``df``."""
    found = {}
    for path in sorted({str(Path(p).parent.parent.parent / "manifest.json") for p in df["image_path"]}):
        if Path(path).exists():
            found[Path(path).parent.name] = json.loads(Path(path).read_text())
    return found


def card(data, df, *, fmt: str, shards: list[Path], license: str | None = None) -> str:
    """The dataset card: YAML metadata (licence, configs, the generating specs' digests, seeds, versions)
    and what the data is."""
    manifests = _manifests(df)
    rendered = bool(manifests) and len(manifests) == df["collection"].nunique()
    license = license or ("mit" if rendered else "other")
    meta = {"license": license, "pretty_name": f"edd-sim export of {Path(data).name}",
            "tags": ["edd-sim", "social-robotics", "continual-learning"] + (["synthetic"] if rendered else []),
            "size_categories": [_size_category(len(df))]}
    if fmt == "hf":
        meta["configs"] = [{"config_name": "default", "data_files": [{"split": "train", "path": "data/train-*.parquet"}]}]
    meta["edd_sim"] = {
        "exported_by": f"edd-sim {__version__}", "format": fmt, "source": str(Path(data).resolve()),
        "images": len(df), "domains": {d: int(n) for d, n in df["domain"].value_counts(sort=False).items()},
        "actions": list(ACTIONS), "shards": [str(p.relative_to(p.parent.parent if fmt == "hf" else p.parent))
                                             for p in shards],
        "generated": {name: {"generator": m.get("generator"), "seed": m.get("seed"), "size": m.get("size"),
                             "style": m.get("style"), "exposure": m.get("exposure", 0.0), "tone": m.get("tone", 1),
                             "raters": m.get("raters"), "n_raters": m.get("n_raters"),
                             "specs": {d: s.get("sha256") for d, s in (m.get("specs") or {}).items()}}
                      for name, m in manifests.items()},
    }
    head = yaml.safe_dump(meta, sort_keys=False, allow_unicode=True)
    read = ("```python\nfrom datasets import load_dataset\nds = load_dataset(\"parquet\", data_files=\"data/*.parquet\", "
            "split=\"train\")\n```" if fmt == "hf" else
            "```python\nimport webdataset as wds\nds = wds.WebDataset(\"shard-{000000..%06d}.tar\", shardshuffle=False)"
            ".decode()\n```" % (len(shards) - 1))
    labels = (
        "Every image was rendered by edd-sim from the domain specs whose SHA-256 digests are listed above, with "
        "the seeds above; the meshes, textures and light are made by edd-sim's own code. The labels are **not "
        "human judgements of these images**. Each scene's appropriateness scores come from edd-sim's norm model: "
        "a ridge regression of scene features (people, distances, groups, the robot's place) fitted to "
        "MannersDB's human ratings of home scenes, plus the hand-set norm terms and offsets of each domain's "
        "spec. Each rater row is a simulated rater (an ordinal-probit model of rater noise, `raters` above) "
        "answering on the 1-5 scale; `scores` is their mean and `expected` the exact expectation of one "
        "rater's answer (the mean of infinitely many raters). They say what the norm model encodes: the "
        "domains' norms are not fitted to people in such rooms, and no one has rated these images."
        if rendered else
        "These images and labels come from a real dataset (MannersDB+ / OfficeDB layout): its own licence "
        "applies, and it usually forbids redistribution. Do not upload this export.")
    return f"""---
{head}---

# {meta['pretty_name']}

{len(df)} images of {df['domain'].nunique()} domain(s) ({', '.join(dict.fromkeys(df['domain']))}), exported by
`edd-sim export --format {fmt}` from `{Path(data).name}`.

## How the labels are made

{labels}

## Fields

One record per image: `image` (PNG), `image_id`, `domain`, `robot`, `ref`, `collection`; `scores` (the mean of
the raters, 1-5, in the order of `edd_sim.actions` above), `n_raters`, `raters`, `rater_scores` (one row of nine
per rater); `expected` (rendered data); `height`, `width`, and the visible agents' `classes`, `boxes` (xyxy
pixels, x2/y2 exclusive) and `masks` as COCO compressed RLE `{{"size": [H, W], "counts": str}}` (decode with
`pycocotools.mask.decode`; see docs/interop.md of edd-sim).

## Reading it

{read}

## Sharing it

Nothing was uploaded. To publish, create a dataset repository and upload this folder, e.g.
`hf upload YOUR/NAME . --repo-type dataset` from inside it (the `hf` command of `huggingface_hub`) (licence: `{license}`).
"""


def _size_category(n: int) -> str:
    return "n<1K" if n < 1000 else "1K<n<10K" if n < 10_000 else "10K<n<100K" if n < 100_000 else "100K<n<1M"
