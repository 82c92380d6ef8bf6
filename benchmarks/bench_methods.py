"""Benchmark: training cost of each continual-learning method relative to ER (EDD's replay), in the same run.

    python benchmarks/bench_methods.py                    # 128x72, sim encoder, 14 frozen blocks (the demo's)
    python benchmarks/bench_methods.py --methods derpp,duca --threads 1

Each side is what ``edd-sim train --method M`` does in a fold for two domains: the method
starts on the fold (``start_fold``: e.g. DUCA's shape views), then for each domain fits it
(the same epochs, no early stop) and stores what it keeps (``end_step``: EWC's Fisher, LwF's
copy, FedLGR's generator). Every side starts from the same model and views; sides alternate
within each round and the headline is the median of the per-round ratios time(ER) / time(M)
(benchmarks/measure.py): below 1 the method is slower than ER. The VLM baseline is not
trained and its weights are not here, so it is not timed.
"""

from __future__ import annotations

import argparse
import copy
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from fixtures import write_fixture_dataset  # noqa: E402
from measure import alternate, record  # noqa: E402

from edd_sim.constants import ACTIONS  # noqa: E402
from edd_sim.data.dataset import load_dataset  # noqa: E402
from edd_sim.views.decomposition import box_pools, decompose, prepare  # noqa: E402
from learners.frozen import Tail, trunk_outputs  # noqa: E402
from learners.methods import FoldContext, build_method  # noqa: E402
from learners.networks import build_model  # noqa: E402
from learners.train import TrainSettings  # noqa: E402

TRAINED = "ft,derpp,ewc,lwf,duca,darepp,fedlgr"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="128x72", help="training WIDTHxHEIGHT")
    ap.add_argument("--images", type=int, default=48, help="images per domain (two domains)")
    ap.add_argument("--weights", default="sim", help="encoder weights (sim: the shipped sim-pretrained encoder)")
    ap.add_argument("--freeze-blocks", type=int, default=14)
    ap.add_argument("--methods", default=TRAINED, help="methods to compare with er")
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.lower().split("x"))
    with tempfile.TemporaryDirectory() as tmp:
        root = write_fixture_dataset(tmp, ("Home", "BigOffice-2"), args.images, size=(144, 256), seed=0)
        df = load_dataset(root)
        prepared = prepare(df, size=(h, w))
    views = decompose(prepared, "bbox", pools=box_pools(prepared, range(len(prepared))))
    targets = (torch.from_numpy(df[list(ACTIONS)].to_numpy(np.float32)) - 1) / 4
    domains = df["domain"].to_numpy()
    steps = []
    for d in ("Home", "BigOffice-2"):
        idx = np.flatnonzero(domains == d)
        steps.append((d, idx[: -len(idx) // 4], idx[-len(idx) // 4 :]))
    torch.manual_seed(0)
    base, _ = build_model("dual", args.weights)
    k = args.freeze_blocks
    settings = TrainSettings(epochs=args.epochs, patience=10 ** 6)

    def side(name):
        def run():
            model = copy.deepcopy(base)
            to_inputs = (lambda v, m: trunk_outputs(m, v, k=k, device="cpu")) if k else (lambda v, m: v)
            ctx = FoldContext(model=model, learner=Tail(model, k) if k else model, inputs=to_inputs(views, model),
                              views=views, targets=targets, rows=df, device=torch.device("cpu"), settings=settings,
                              buffer_size=60, amp=False, wrap=(lambda m: Tail(m, k)) if k else (lambda m: m),
                              to_inputs=to_inputs)
            method = build_method(name)
            method.start_fold(ctx)
            for s, (d, train_idx, val_idx) in enumerate(steps):
                method.fit(train_idx, val_idx, seed=s)
                method.end_step(d, train_idx, np.random.default_rng(s))
        return run

    names = ["er", *[m for m in args.methods.split(",") if m and m != "er"]]
    timings = alternate({m: side(m) for m in names}, rounds=args.rounds)
    print(f"two domains x {args.epochs} epochs at {w}x{h} ({args.images} images per domain, 3/4 train), weights "
          f"{args.weights}, {k} frozen blocks, torch threads {torch.get_num_threads()}")
    print(timings.summary())
    for m in names[1:]:
        print(timings.ratio(m, "er"))
    record("bench_methods.py", "training time of each method relative to ER (speed ratio, > 1 faster)",
               "; ".join(f"{m} {timings.headline(m, 'er')}" for m in names[1:]) + f"; {timings.load_text()}")


if __name__ == "__main__":
    main()
