"""``make demo`` / ``edd-sim demo``: the main job on a built-in default.

Steps (each writes under OUT and can be opened on its own):
1. generate a small six-domain rendered sequence (the paper's domains) in the real
   datasets' layout, with a contact sheet and ``edd-sim info``'s summary.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .constants import PAPER_DOMAINS


@dataclass(frozen=True)
class DemoConfig:
    out: Path = Path("out/demo")
    per_domain: int = 24
    seed: int = 0
    workers: int = 2
    data: Path | None = None  # real datasets: train on them instead of the rendered sequence


def run_demo(cfg: DemoConfig, log=print) -> dict[str, Path]:
    from .dataset import load_dataset
    from .generate import generate
    from .info import render_text, summarise
    from .io import atomic_write

    out = Path(cfg.out)
    written: dict[str, Path] = {}
    log(f"[1] generating {cfg.per_domain} scenes in each of {len(PAPER_DOMAINS)} domains -> {out / 'data'}")
    generate(list(PAPER_DOMAINS), cfg.per_domain, cfg.seed, out / "data", workers=cfg.workers)
    table = load_dataset(out / "data")
    written["data"] = out / "data"
    written["summary"] = atomic_write(out / "data-summary.txt", render_text(summarise(table)).encode())
    written["contact_sheet"] = _contact_sheet(table, out / "contact-sheet.png")
    return written


def _contact_sheet(table, path: Path, per_domain: int = 2) -> Path:
    from viz.contact_sheet import contact_sheet

    from .dataset import instance_kinds, read_instance_map
    from .frame import Frame, InstanceInfo
    from .io import read_rgb, write_png

    frames, labels = [], []
    for domain, rows in table.groupby("domain", sort=False):
        for _, row in rows.head(per_domain).iterrows():
            instances = read_instance_map(row["mask_path"])
            kinds = instance_kinds(row["scene_path"])
            table_ = {k: InstanceInfo(kind, k - 1, int((instances == k).sum())) for k, kind in kinds.items()}
            frames.append(Frame(read_rgb(row["image_path"]), instances, table_))
            labels.append(row["image_id"])
    return write_png(path, contact_sheet(frames, labels, columns=4, tile_width=256))
