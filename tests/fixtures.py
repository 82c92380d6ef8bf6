"""Small synthetic datasets in the real datasets' layout, written by code (never copied files).

``write_fixture_dataset`` paints coloured rectangles ("agents": people and one robot)
on a per-domain background with a little "furniture", writes the uint16 instance
map and the scene sidecar of rendered data, and an annotation CSV with ``raters``
rows per image whose scores depend on the domain and the number of people.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import cv2
import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS


def _colour(rng: np.random.Generator) -> np.ndarray:
    return rng.integers(20, 236, 3).astype(np.uint8)


def paint_scene(rng: np.random.Generator, domain: str, size: tuple[int, int]):
    """(rgb HxWx3 uint8, instances HxW uint16, kinds {id: kind}) for one synthetic scene of ``size`` (H, W)."""
    h, w = size
    drng = np.random.default_rng(zlib.crc32(domain.encode()))
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[:] = drng.integers(30, 226, 3)
    rgb[h // 2 :] = drng.integers(30, 226, 3)  # floor
    for _ in range(2):  # furniture: fixed per domain
        x0, y0 = drng.integers(0, w * 3 // 4), drng.integers(h // 3, h * 3 // 4)
        rgb[y0 : y0 + h // 5, x0 : x0 + w // 4] = drng.integers(30, 226, 3)
    instances = np.zeros((h, w), np.uint16)
    n_people = int(rng.integers(1, 4))
    kinds = {}
    for k in range(1, n_people + 2):
        kind = "robot" if k == n_people + 1 else ("child" if rng.random() < 0.3 else "adult")
        bh = int(rng.integers(max(2, h // 4), max(3, h // 2)))
        bw = int(rng.integers(max(2, w // 12), max(3, w // 6)))
        x0, y0 = int(rng.integers(0, w - bw)), int(rng.integers(0, h - bh))
        rgb[y0 : y0 + bh, x0 : x0 + bw] = _colour(rng)
        instances[y0 : y0 + bh, x0 : x0 + bw] = k
        kinds[k] = kind
    return rgb, instances, kinds


def write_fixture_dataset(root, domains=("Home", "BigOffice-2"), per_domain: int = 8, size=(72, 128),
                          naming: str = "office", seed: int = 0, robot: str = "Pepper",
                          collection: str = "FixtureDB", raters: int = 3, sidecars: bool = True) -> Path:
    """Write a dataset under ``root/collection/robot``; returns ``root``.

    ``size`` is (H, W). ``naming`` "office" names images ``<Domain>_<ref>.png``;
    "home" names the Home domain's images ``<ref>_<features>.png`` as MannersDB+
    does (other domains keep the OfficeDB naming, as in the real merged data). ``sidecars``
    writes ``Masks/`` and ``Scenes/`` as rendered data does (real data has none).
    """
    if naming not in ("office", "home"):
        raise ValueError(f"naming must be 'office' or 'home', got {naming!r}")
    root = Path(root)
    base = root / collection / robot
    for sub in ("Images", "Annotations") + (("Masks", "Scenes") if sidecars else ()):
        (base / sub).mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    rows = []
    for di, domain in enumerate(domains):
        offset = np.linspace(-1, 1, len(ACTIONS)) * (di % 3 - 1) * 0.8
        for ref in range(per_domain):
            rgb, instances, kinds = paint_scene(rng, domain, size)
            people = sum(kind != "robot" for kind in kinds.values())
            home = naming == "home" and domain == "Home"
            name = f"{ref}_{people}people_0music.png" if home else f"{domain}_{ref}.png"
            cv2.imwrite(str(base / "Images" / name), rgb[..., ::-1])
            if sidecars:
                cv2.imwrite(str(base / "Masks" / f"{domain}_{ref}.png"), instances)
                table = {str(k): {"kind": v, "agent": k - 1} for k, v in kinds.items()}
                scene = {"domain": domain, "instances": table}
                (base / "Scenes" / f"{domain}_{ref}.json").write_text(json.dumps(scene))
            mean = np.clip(3.6 - 0.5 * people + offset, 1, 5)
            for _ in range(raters):
                scores = np.clip(np.rint(mean + rng.normal(0, 0.7, len(ACTIONS))), 1, 5).astype(int)
                rows.append({"IMAGE_ID": f"{robot}_{domain}_{ref}", **dict(zip(ACTIONS, scores)), "Reason": ""})
    pd.DataFrame(rows).to_csv(base / "Annotations" / "annotations.csv", index=False)
    return root


def tiny_run_config(data, **kw):
    """The RunConfig of the tests' tiny runs: two domains, 2 folds, random weights, 32x18, one thread
    (``kw`` overrides any field)."""
    from learners.protocol import RunConfig

    base = dict(data=str(data), domains=("Home", "BigOffice-2"), folds=2, epochs=1, weights="none", size=(18, 32),
                workers=1, threads=1)
    return RunConfig(**{**base, **kw})


def tiny_net():
    """A one-view linear model on 4x4 uint8 views (N x 1 x 3 x 4 x 4) to nine outputs: training-loop tests."""
    from torch import nn

    class Tiny(nn.Module):
        n_views = 1

        def __init__(self):
            super().__init__()
            self.fc = nn.Linear(3 * 4 * 4, 9)

        def forward(self, x):
            return self.fc(x.float().flatten(1) / 255)

    return Tiny()


def cli_error(runner, app, args) -> str:
    """Run the CLI; it must fail with exit code 2 and one ``error:`` line, no traceback. Returns the line."""
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output + repr(res.exception)
    lines = [line for line in res.output.splitlines() if line.startswith("error: ")]
    assert len(lines) == 1, res.output
    return lines[0]
