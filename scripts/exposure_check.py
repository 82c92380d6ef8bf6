"""Per-channel pixel mean and SD of the six paper domains' frames against the real datasets' (docs/look.md).

    nice -n 10 python scripts/exposure_check.py [--per-domain 10] [--seed 7] [--size 256x144]
        [--exposure 0] [--out docs/results/exposure.json]

Generates ``--per-domain`` scenes of each paper domain into a temporary folder with the code as it is
(one worker), runs ``edd-sim realism DATA --target custom-norm`` on them (no real frames: nothing here
reads them) and writes the channel table, per domain and over the six, to the results file ``--out``
(:mod:`edd_sim.results`), rendered in docs/look.md by ``python scripts/figures.py render``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from edd_sim import results  # noqa: E402
from edd_sim.constants import PAPER_DOMAINS  # noqa: E402

CODE = ["edd_sim/scene", "edd_sim/probe/realism.py", "assets/palettes.yaml", "scenes", "scripts/exposure_check.py"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=10)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--size", default="256x144")
    parser.add_argument("--exposure", type=float, default=0.0)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "results" / "exposure.json")
    args = parser.parse_args(argv)

    import pandas as pd

    from edd_sim.data.generate import generate
    from edd_sim.probe.realism import CHANNELS, compare
    from edd_sim.scene.render import parse_size

    recorder = results.start("exposure", code=CODE)
    height, width = parse_size(args.size)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        generate(list(PAPER_DOMAINS), args.per_domain, seed=args.seed, out=data, width=width, height=height,
                 progress=False,
                 exposure=args.exposure)
        paths = compare(None, data, out=Path(tmp) / "realism", detectors=(), target="custom-norm")
        channels = pd.read_csv(paths["channels"])
        print(paths["markdown"].read_text().split("\n\n")[-1])

    def three(row, key: str, fmt: str) -> str:
        return " ".join(format(row[key.format(c)], fmt) for c in CHANNELS)

    rows = []
    for row in channels.to_dict("records"):
        target = row["source"] == "target"
        rows.append([row["domain"] if not target else "datasets (CUSTOM_NORM)", three(row, "mean_{}", ".3f"),
                     "" if target else three(row, "mean_{}_minus_target", "+.3f"), three(row, "sd_{}", ".3f"),
                     "" if target else three(row, "sd_{}_of_target", ".2f")])
    every = channels[channels["domain"] == "all"].iloc[0]
    values = {"max_mean_gap": f"{max(abs(every[f'mean_{c}_minus_target']) for c in CHANNELS):.3f}",
              "min_sd_share": f"{min(every[f'sd_{c}_of_target'] for c in CHANNELS):.2f}",
              "images": str(args.per_domain * len(PAPER_DOMAINS))}
    table = results.table(["frames", "mean R G B", "mean - datasets'", "SD R G B", "SD / datasets'"], rows,
                          note=f"{args.per_domain} scenes per paper domain, seed {args.seed}, {args.size}, "
                               f"exposure {args.exposure:g}")
    print(f"wrote {recorder.write(args.out, {'channels': table}, values)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
