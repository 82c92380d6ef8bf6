"""Benchmark: EDD training throughput of the full pipeline beside a bare loop, decomposition cost, memory.

    python benchmarks/bench_training.py                     # CPU defaults
    python benchmarks/bench_training.py --size 256x144 --images 512 --epochs 3   # e.g. on a GPU

1. Decomposition: every strategy on ready masks at 144x256 (ms per image; batched).
2. Training: ``learners.train.train_step`` (views indexed from the cached uint8
   tensor, 1:1 replay mixing, warm-up schedule, clipping, early-stopping
   bookkeeping, AMP on CUDA) against a bare forward+backward+Adam loop of the same
   network on in-memory batches, same number of samples, same run. Throughput is
   training samples per second of training time; "with val" also counts the
   per-epoch validation pass.
3. Peak memory: this process's own peak (VmHWM), and CUDA max allocated where used.

Every comparison alternates its sides over ``--rounds`` rounds (``benchmarks/measure.py``);
headlines are medians of per-round ratios with their min and max.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from fixtures import write_fixture_dataset  # noqa: E402
from measure import Timings, alternate, peak_memory_mib, record  # noqa: E402

from edd_sim.constants import ACTIONS  # noqa: E402
from edd_sim.data.dataset import load_dataset  # noqa: E402
from edd_sim.views.decomposition import STRATEGIES, box_pools, decompose, prepare  # noqa: E402
from learners.networks import build_model  # noqa: E402
from learners.replay import ReplayBuffer  # noqa: E402
from learners.train import TrainSettings, train_step  # noqa: E402


def parse_size(text: str) -> tuple[int, int]:
    w, h = (int(v) for v in text.lower().split("x"))
    return h, w


def bench_decomposition(df, rounds: int) -> tuple[dict[str, float], Timings]:
    """ms per image of every strategy on ready masks (batched), strategies alternating over rounds."""
    prepared = prepare(df, size=(144, 256))
    pools = box_pools(prepared, range(len(prepared)))
    t = alternate({name: (lambda name=name: decompose(prepared, name, pools=pools)) for name in STRATEGIES},
                  rounds=rounds)
    return {name: 1000 * t.median(name) / len(prepared) for name in STRATEGIES}, t


def bare_loop(model, views, targets, batch: int, samples: int, device) -> float:
    """Seconds for ``samples`` training samples of forward + MSE + backward + Adam on in-memory batches."""
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    loss_fn = torch.nn.MSELoss()
    batches = [(views[i : i + batch].to(device), targets[i : i + batch].to(device))
               for i in range(0, len(views), batch)]
    model.train()
    done, start = 0, time.perf_counter()
    while done < samples:
        for x, y in batches:
            with torch.autocast("cuda", dtype=torch.float16, enabled=device.type == "cuda"):
                loss = loss_fn(model(x).float(), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            done += len(x)
            if done >= samples:
                break
    if device.type == "cuda":
        torch.cuda.synchronize()
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", type=int, default=64, help="training images of the current domain")
    ap.add_argument("--size", default=None, help="training WIDTHxHEIGHT (default 128x72 on CPU, 256x144 on CUDA)")
    ap.add_argument("--epochs", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=5, help="alternating pipeline / bare / PreciseBN rounds")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--arch", default="dual", choices=("dual", "single"))
    ap.add_argument("--device", default="auto")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device)
    size = parse_size(args.size) if args.size else ((144, 256) if device.type == "cuda" else (72, 128))
    print(f"device {device}, torch threads {torch.get_num_threads()}, training size {size[1]}x{size[0]}, "
          f"{args.arch}-branch, batch {args.batch}")

    with tempfile.TemporaryDirectory() as tmp:
        per_domain = max(16, args.images // 2)
        root = write_fixture_dataset(tmp, ("Home", "BigOffice-2"), per_domain, size=(144, 256), seed=0)
        df = load_dataset(root)
        t = time.perf_counter()
        prepared = prepare(df, size=size)
        prep_ms = 1000 * (time.perf_counter() - t) / len(df)
        dec, dec_t = bench_decomposition(df, args.rounds)
    print(f"\n1. decomposition at 256x144 from ready masks, ms/image (batched, median of {args.rounds} alternating "
          "rounds; paper: ~255 ms with Grounded-SAM):")
    print(dec_t.summary())
    for name, ms in dec.items():
        print(f"   {name:11s} {ms:7.3f} ms")
    print(f"   (reading + resizing PNGs and masks once, for the cache: {prep_ms:.2f} ms/image)")

    # 2. training: a CL step on the current domain with a buffer of the previous one (1:1 mixing)
    strategy = "bbox" if args.arch == "dual" else "nodec"
    pools = box_pools(prepared, range(len(prepared)))
    views = decompose(prepared, strategy, pools=pools)
    n = len(views)
    reps = -(-args.images // n)
    views = views.repeat(reps, 1, 1, 1, 1)[: max(args.images, n)]
    targets = ((torch.from_numpy(np.tile(df[list(ACTIONS)].to_numpy(np.float32), (reps, 1)))[: len(views)]) - 1) / 4
    train_idx = np.arange(args.images // 2, args.images)
    val_idx = np.arange(0, max(4, args.images // 8))
    buffer = ReplayBuffer(60)
    buffer.add_domain("Home", np.arange(0, args.images // 2), np.random.default_rng(0))
    if device.type == "cuda":
        views, targets = views.to(device), targets.to(device)
    torch.manual_seed(0)
    model, _ = build_model(args.arch, "none")
    model.to(device)
    settings = TrainSettings(batch_size=args.batch, epochs=args.epochs, patience=10 ** 6)
    precise = dataclasses.replace(settings, precise_bn=True)
    # warm-up (first-call kernel selection) outside the timings
    bare_loop(model, views[: args.batch], targets[: args.batch], args.batch, args.batch, device)
    bare_views, bare_targets = views[: 2 * len(train_idx)].contiguous(), targets[: 2 * len(train_idx)]
    train_s: dict[str, list[float]] = {"pipeline": [], "PreciseBN": []}  # training time without validation
    samples = [0]

    def pipeline(settings_=settings, key="pipeline"):
        hist = train_step(model, views, targets=targets, train_idx=train_idx, val_idx=val_idx, settings=settings_,
                          seed=0, device=device, replay=buffer)
        samples[0] = sum(h["samples"] for h in hist)
        train_s[key].append(sum(h["train_s"] for h in hist))

    pipeline()  # the number of samples a step trains on (and a warm-up)
    train_s["pipeline"].clear()
    t = alternate({"bare loop": lambda: bare_loop(model, bare_views, bare_targets, args.batch, samples[0], device),
                   "pipeline": pipeline, "PreciseBN": lambda: pipeline(precise, "PreciseBN")},
                  rounds=args.rounds, warmup=False)
    # the bare loop has no validation: compare it with the pipeline's training time of the same round
    trained = Timings({"bare loop": t.seconds["bare loop"], **train_s}, t.load_before, t.load_after)
    n = samples[0]
    print(f"\n2. training throughput, {n} samples per round ({len(train_idx)} current + as many replay per "
          f"epoch, {args.epochs} epochs), {args.rounds} alternating rounds:")
    print(trained.summary("img/s", n))
    print("   pipeline incl. validation: median "
          f"{n / statistics.median(t.seconds['pipeline']):.2f} img/s ({len(val_idx)} val images per epoch)")
    print("   " + trained.ratio("pipeline", "bare loop") + " (training time; 1.0 = as fast as the bare loop)")
    print("   " + trained.ratio("PreciseBN", "bare loop") + " (PreciseBN, the default for random encoders: one "
          "more forward pass per epoch)")

    peak = peak_memory_mib()
    print(f"\n3. peak memory: this process (VmHWM) {peak:.0f} MiB", end="")
    if device.type == "cuda":
        print(f", CUDA max allocated {torch.cuda.max_memory_allocated() / 2 ** 20:.0f} MiB", end="")
    print()
    record("bench_training.py", "`train_step` (cached views, 1:1 replay, schedule, clipping, early-stopping "
               "bookkeeping) vs a bare forward+backward+Adam loop of the same network, same rounds; decomposition "
               "from ready masks",
               f"pipeline / bare loop speed {trained.headline('pipeline', 'bare loop')}, with PreciseBN "
               f"{trained.headline('PreciseBN', 'bare loop')} ({size[1]}×{size[0]}, {torch.get_num_threads()} "
               f"threads); decomposition at 256×144: " + ", ".join(f"{k} {v:.2f} ms" for k, v in dec.items())
               + f" per image; peak {peak / 1024:.1f} GiB; {t.load_text()}")


if __name__ == "__main__":
    main()
