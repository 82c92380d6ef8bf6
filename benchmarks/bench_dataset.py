"""Benchmark: reading a sequence through EddDataset and DataLoader(num_workers=2) vs the learners' own images.

    python benchmarks/bench_dataset.py --data out/demo/data      # the demo's sequence
    python benchmarks/bench_dataset.py --data ROOT --rounds 5

Both sides turn the same images into the same views (``--strategy``, at ``--size``, fold 0's decoy pools):

- ``dataloader``: every image of :class:`learners.torch_data.EddDataset` through
  ``torch.utils.data.DataLoader(batch_size=32, num_workers=2)``, one image decoded, reduced and decomposed
  per sample in the worker processes;
- ``learners``: what ``edd-sim train`` does before its first epoch without a cache: read and reduce every
  image (:func:`edd_sim.views.decomposition.prepare`, 2 threads) and decompose them in batches.

The sides alternate over ``--rounds`` rounds (``benchmarks/measure.py``); the headline is the median of the
per-round speed ratios (dataloader / learners; above 1: the DataLoader is faster).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, peak_memory_mib, record  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, required=True, help="A rendered dataset root (edd-sim generate's --out).")
    p.add_argument("--strategy", default="bbox")
    p.add_argument("--size", default="256x144", help="WIDTHxHEIGHT of the views.")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--folds", type=int, default=5, help="The folds of the decoy pools (fold 0's training part).")
    a = p.parse_args()

    import numpy as np
    import torch
    from torch.utils.data import DataLoader

    from edd_sim.views.decomposition import box_pools, decompose, prepare
    from learners.protocol import make_folds, seed_of
    from learners.torch_data import EddDataset

    w, h = (int(v) for v in a.size.split("x"))
    size = (h, w)
    ds = EddDataset(a.data, views=a.strategy, size=size, fold=0, folds=a.folds)
    n = len(ds)
    train = make_folds(ds.frame["domain"].to_numpy(), folds=a.folds)[0]["train"]

    def dataloader():
        for batch in DataLoader(ds, batch_size=a.batch, num_workers=2):
            batch["views"].sum()

    def learners():
        prepared = prepare(ds.frame, size=size, workers=2)
        pools = box_pools(prepared, train)
        for lo in range(0, n, a.batch):
            decompose(prepared, a.strategy, pools=pools, seed=seed_of(42, "decoys"),
                      indices=np.arange(lo, min(n, lo + a.batch))).sum()

    timings = alternate({"dataloader": dataloader, "learners": learners}, rounds=a.rounds)
    print(f"\n{n} images, views {a.strategy} at {w}x{h}")
    print(timings.report("dataloader", "learners", "img/s", n))
    print(f"peak memory {peak_memory_mib():.0f} MiB")
    record("bench_dataset.py", f"EddDataset + DataLoader(num_workers=2) vs the learners' image reading, {n} images",
               f"{timings.headline('dataloader', 'learners')} ({n / timings.median('dataloader'):.0f} vs "
               f"{n / timings.median('learners'):.0f} img/s); {timings.load_text()}")


if __name__ == "__main__":
    main()
