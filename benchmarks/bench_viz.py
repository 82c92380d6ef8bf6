"""Benchmark: logging a dataset to Rerun vs rendering it, measured in the same run.

    python benchmarks/bench_viz.py                    # 100 images, generated once into out/bench/viz-data
    python benchmarks/bench_viz.py --data ROOT --n 100

Rendering: :class:`edd_sim.render.Renderer` over the same SceneConfigs (from the
sidecars), at the dataset's resolution; the first frame (shader compile) is timed
apart. Logging: :func:`viz.rerun_log.log_dataset` into an .rrd file (RGB, instance
map + boxes, bbox views + decoys, scores, scene text per image), flushed to disk;
the first image (torch import, first decomposition) is timed apart too.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

DOMAINS = ("Home", "BigOffice-2", "BigOffice-3", "Hallway", "MeetingRoom", "SmallOffice")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("out/bench/viz-data"),
                   help="A rendered dataset; generated there (6 domains, seed 0) when missing.")
    p.add_argument("--n", type=int, default=100, help="Images.")
    p.add_argument("--strategy", default="bbox")
    a = p.parse_args()

    from edd_sim.dataset import load_dataset

    data = a.data
    if not data.exists():
        from edd_sim.generate import generate

        per = -(-a.n // len(DOMAINS))
        print(f"generating {per * len(DOMAINS)} images into {data} (once; reused afterwards) ...", flush=True)
        generate(list(DOMAINS), per, 0, data, progress=False)
    table = load_dataset(data)
    table = table[table["scene_path"].notna()].head(a.n).reset_index(drop=True)
    n = len(table)
    if n == 0:
        raise SystemExit(f"{data}: no rendered images (Scenes/ sidecars) to render again")

    # ---- render the same scenes
    from edd_sim.io import read_rgb
    from edd_sim.render import Renderer
    from edd_sim.scene_config import SceneConfig

    configs = [SceneConfig.from_dict(json.loads(Path(s).read_text())["config"]) for s in table["scene_path"]]
    h, w = read_rgb(table["image_path"].iloc[0]).shape[:2]
    t = time.perf_counter()
    renderer = Renderer(w, h)
    renderer.render(configs[0])
    render_first = time.perf_counter() - t
    t = time.perf_counter()
    for config in configs:
        renderer.render(config)
    render = time.perf_counter() - t

    # ---- log them
    from viz.rerun_log import dataset_blueprint, log_dataset, new_recording

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rrd"
        t = time.perf_counter()
        rec = new_recording()
        rec.save(path, default_blueprint=dataset_blueprint(a.strategy))
        log_dataset(table.head(1), rec, a.strategy)
        log_first = time.perf_counter() - t
        t = time.perf_counter()
        log_dataset(table, rec, a.strategy, start=1)
        rec.flush()
        log = time.perf_counter() - t
        rec.disconnect()
        size = path.stat().st_size

    print(f"\n{n} images at {w}x{h} (strategy {a.strategy}); times in seconds")
    print(f"{'':28}{'total':>9}{'per image':>12}{'first (cold)':>15}")
    print(f"{'render (SAPIEN Renderer)':28}{render:9.2f}{render / n * 1e3:10.1f}ms{render_first:14.2f}s")
    print(f"{'log to Rerun (.rrd)':28}{log:9.2f}{log / n * 1e3:10.1f}ms{log_first:14.2f}s")
    print(f"recording: {size / 1e6:.1f} MB ({size / n / 1e3:.0f} KB/image)")
    print(f"logging / rendering = {log / render:.2f} (steady state); "
          f"with first-call costs {(log + log_first) / (render + render_first):.2f}")


if __name__ == "__main__":
    main()
