"""Benchmark: training EDD with its first K MobileNetV2 blocks frozen (learners.frozen) against full fine-tuning.

    python benchmarks/bench_frozen.py                      # 128x72, K = 14 and 19
    python benchmarks/bench_frozen.py --size 256x144 --blocks 7,14

Each side is what one CL step of ``edd-sim train`` does for a domain: "fine-tune all"
is ``train_step`` on the views; "freeze K" computes the frozen trunk's outputs for the
fold's images once (``trunk_outputs``, counted in its time) and runs ``train_step`` on
the tail. Same images, epochs, replay and seed; sides alternate within each round and
the headline is the median of the per-round speed ratios (benchmarks/measure.py).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from fixtures import write_fixture_dataset  # noqa: E402
from measure import alternate, peak_memory_mib, record  # noqa: E402

from edd_sim.constants import ACTIONS  # noqa: E402
from edd_sim.data.dataset import load_dataset  # noqa: E402
from edd_sim.views.decomposition import box_pools, decompose, prepare  # noqa: E402
from learners.frozen import Tail, trunk_outputs  # noqa: E402
from learners.networks import build_model  # noqa: E402
from learners.replay import ReplayBuffer  # noqa: E402
from learners.train import TrainSettings, train_step  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="128x72", help="training WIDTHxHEIGHT")
    ap.add_argument("--images", type=int, default=96, help="images of the fold (half current domain, half replay)")
    ap.add_argument("--blocks", default="14,19", help="K values to compare with full fine-tuning")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        root = write_fixture_dataset(tmp, ("Home", "BigOffice-2"), args.images // 2, size=(144, 256), seed=0)
        df = load_dataset(root)
        prepared = prepare(df, size=(h, w))
    views = decompose(prepared, "bbox", pools=box_pools(prepared, range(len(prepared))))
    targets = (torch.from_numpy(df[list(ACTIONS)].to_numpy(np.float32)) - 1) / 4
    n = len(views)
    train_idx, val_idx = np.arange(n // 2, n - n // 8), np.arange(n - n // 8, n)
    buffer = ReplayBuffer(60)
    buffer.add_domain("Home", np.arange(0, n // 2), np.random.default_rng(0))
    settings = TrainSettings(epochs=args.epochs, patience=10 ** 6)
    torch.manual_seed(0)
    full, _ = build_model("dual", "none")

    def fine_tune_all():
        train_step(full, views, targets=targets, train_idx=train_idx, val_idx=val_idx, settings=settings, seed=0,
                   device="cpu", replay=buffer)

    sides = {"fine-tune all (paper)": fine_tune_all}
    for k in (int(v) for v in args.blocks.split(",")):
        model, _ = build_model("dual", "none")

        def frozen(model=model, k=k):
            trunk = trunk_outputs(model, views, k=k, device="cpu")
            train_step(Tail(model, k), trunk, targets=targets, train_idx=train_idx, val_idx=val_idx, settings=settings,
                       seed=0, device="cpu",
                       replay=buffer)

        sides[f"freeze {k} blocks"] = frozen
    timings = alternate(sides, rounds=args.rounds)
    samples = args.epochs * 2 * len(train_idx)
    print(f"one CL step at {w}x{h}: {len(train_idx)} current + as many replay images x {args.epochs} epochs "
          f"({samples} training samples, {len(val_idx)} validation images), torch threads {torch.get_num_threads()}")
    print(timings.summary(unit="img/s", work=samples))
    for side in list(sides)[1:]:
        print(timings.ratio(side, "fine-tune all (paper)"))
    record("bench_frozen.py", "one CL step with the first K blocks frozen (their outputs computed once, counted "
               "in the time) vs fine-tuning everything",
               ", ".join(f"K = {side.split()[1]}: {timings.headline(side, 'fine-tune all (paper)', 1)}"
                         for side in list(sides)[1:])
               + f" at {w}×{h}, {args.epochs} epoch(s) per step, {torch.get_num_threads()} thread(s); "
               f"peak {peak_memory_mib() / 1024:.1f} GiB; {timings.load_text()}")


if __name__ == "__main__":
    main()
