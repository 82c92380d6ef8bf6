"""Benchmark: sim pretraining throughput against a bare forward+backward loop of the same encoder.

    python benchmarks/bench_pretrain.py                  # 128x72
    python benchmarks/bench_pretrain.py --size 256x144   # the paper's training size

"pretrain" is one pass of ``learners.pretrain``'s training step (MobileNetV2 features +
the FPN decoder, class and depth losses, clipping, Adam, one-cycle schedule) over views
of a real rendered corpus; "bare" is MobileNetV2 features -> mean -> backward -> Adam on
the same number of in-memory uint8 images. Both sides alternate within each round;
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
from measure import alternate, peak_memory_mib, record  # noqa: E402

from edd_sim.scene.render import semantic_classes  # noqa: E402
from learners.pretrain import PretrainConfig, build_corpus, class_weights, dense_loss, dense_net, load_corpus  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="128x72", help="WIDTHxHEIGHT")
    ap.add_argument("--scenes", type=int, default=16, help="rendered scenes per domain (2 domains, 3 views each)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    w, h = (int(v) for v in args.size.lower().split("x"))
    cfg = PretrainConfig(domains=("Kitchen", "Lobby"), per_domain=args.scenes, size=(h, w), workers=1)
    with tempfile.TemporaryDirectory() as tmp:
        corpus = load_corpus(build_corpus(cfg, Path(tmp), progress=False), cfg)
    n_classes = len(semantic_classes())
    views, semantic, depth = (torch.from_numpy(a) for a in (corpus.views, corpus.semantic, corpus.depth))
    weights = torch.as_tensor(class_weights(corpus.semantic, n_classes), dtype=torch.float32)
    torch.manual_seed(0)
    net = dense_net(n_classes)
    bare = dense_net(n_classes)  # the same encoder, trained without decoder, losses or schedule
    opt_net, opt_bare = torch.optim.Adam(net.parameters(), 1e-3), torch.optim.Adam(bare.features.parameters(), 1e-3)
    schedule = torch.optim.lr_scheduler.OneCycleLR(opt_net, 1e-3, total_steps=10_000)
    batch = cfg.batch_size

    def pretrain_pass():
        net.train()
        for lo in range(0, len(views), batch):
            sel = slice(lo, lo + batch)
            loss, _, _ = dense_loss(*net(views[sel])[:2], semantic=semantic[sel], depth=depth[sel], weights=weights,
                                    depth_weight=1.0)
            opt_net.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt_net.step()
            schedule.step()

    def bare_pass():
        bare.train()
        for lo in range(0, len(views), batch):
            out = bare.features(bare.normalise(views[lo : lo + batch]))
            opt_bare.zero_grad(set_to_none=True)
            out.mean().backward()
            opt_bare.step()

    timings = alternate({"bare encoder loop": bare_pass, "pretraining step": pretrain_pass}, rounds=args.rounds)
    print(f"sim pretraining at {w}x{h}: {len(views)} views per pass, batch {batch}, {torch.get_num_threads()} "
          f"torch threads")
    print(timings.report("pretraining step", "bare encoder loop", unit="views/s", work=len(views)))
    rate = {k: len(views) / timings.median(k) for k in timings.seconds}
    record("bench_pretrain.py", "one pass of sim pretraining (encoder + FPN decoder, class and depth losses, "
               "clipping, one-cycle schedule) vs a bare forward+backward+Adam loop of the same encoder on the same views",
               f"{timings.headline('pretraining step', 'bare encoder loop')} the bare loop's speed "
               f"({rate['pretraining step']:.1f} vs {rate['bare encoder loop']:.1f} views/s at {w}×{h}, "
               f"{torch.get_num_threads()} torch thread(s)); peak {peak_memory_mib() / 1024:.1f} GiB; "
               f"{timings.load_text()}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
