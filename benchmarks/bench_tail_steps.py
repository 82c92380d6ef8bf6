"""Benchmark: one training step with the first K MobileNetV2 blocks frozen at 144×256, beside the demo recipe's step.

    python benchmarks/bench_tail_steps.py [--blocks 14,17,18] [--rounds 5]

The calibration sweep's paper-like trial is wanted at most 5× a demo-recipe trial (``bench_recipe.py``
measures the two trials). This asks how few trained blocks would bring one *step* within that multiple (a
trial adds its evaluation and bookkeeping to its steps). Each side is what ``learners.train.train_step`` does per batch of the sweep's
``edd-cl`` trial (dual branch, batch 32, Adam, grad-norm clipping, one torch thread as a trial), on cached trunk
outputs (:class:`learners.frozen.Tail`):

- the demo recipe's: ``freeze_blocks: 19`` at 128×72, LayerNorm and the head on the pooled features;
- the paper-like recipe's at 144×256 with the first K blocks frozen, for each K of ``--blocks``: 14 is the
  shipped paper-like recipe (the last 5 blocks), 18 trains only the last 1×1 convolution and its BatchNorm,
  the least fine-tuning of any convolution there is.

Every side runs a fixed number of steps per round (more for the cheap demo step, so that no side is timed
below about a tenth of a second); the sides alternate over ``--rounds`` rounds, and the headline per K is the
median over rounds of its step time over the demo step's time: the cost multiple of one step.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_recipe import ROOT, TARGET, trials  # noqa: E402
from measure import alternate, record  # noqa: E402


def step_of(config, steps: int):
    """``steps`` training steps of ``config``'s tail on random trunk outputs of its size, as a callable."""
    import torch

    from learners.frozen import BLOCKS, Tail
    from learners.networks import build_model

    model, _ = build_model(config.arch, config.weights)
    k, (h, w) = config.freeze_blocks, config.size
    with torch.no_grad():  # at K = 19 the runner pools the trunk at once (learners.frozen)
        shape = (1280, 1, 1) if k == BLOCKS else model.encoders()[0].features[:k](torch.zeros(1, 3, h, w)).shape[1:]
    tail = Tail(model, k).train()
    trunk = torch.randn(config.batch_size, len(model.encoders()), *shape)
    target = torch.rand(config.batch_size, 9)
    optimizer = torch.optim.Adam(tail.parameters(), lr=config.lr)

    def run():
        for _ in range(steps):
            optimizer.zero_grad()
            torch.nn.functional.mse_loss(tail(trunk), target).backward()
            torch.nn.utils.clip_grad_norm_(tail.parameters(), config.clip)
            optimizer.step()
    return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", default="14,17,18", help="comma-separated K: the first K blocks frozen at 144×256")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    import torch

    torch.set_num_threads(1)
    configs = trials(str(ROOT / "out" / "demo" / "data"), "edd-cl", 30)  # the recipes only: no data is read
    steps = {"demo": 100}
    sides = {"demo": step_of(configs["demo"], steps["demo"])}
    for k in (int(v) for v in args.blocks.split(",")):
        steps[f"K={k}"] = 1 if k < 17 else 4
        sides[f"K={k}"] = step_of(dataclasses.replace(configs["paper"], freeze_blocks=k), steps[f"K={k}"])
    timings = alternate(sides, rounds=args.rounds)
    print(timings.summary())
    parts = []
    for name in list(sides)[1:]:
        # per round: (this side's time per step) / (the demo's time per step)
        multiple = [r * steps["demo"] / steps[name] for r in timings.ratios("demo", name)]
        parts.append(f"{name}: {statistics.median(multiple):.1f}× (min {min(multiple):.1f}, max {max(multiple):.1f})")
    per_step = timings.median("demo") / steps["demo"] * 1000
    record("bench_tail_steps.py", "one training step at 144×256 with the first K blocks frozen (14: the paper-like "
           "recipe; 18: the last 1×1 convolution alone) vs the demo recipe's step (the head on pooled features at "
           "128×72); dual branch, batch 32, one thread",
           f"step time over the demo step's: {'; '.join(parts)}, over {args.rounds} rounds (a trial is wanted at "
           f"most {TARGET:g}× a demo-recipe one); the demo step takes {per_step:.1f} ms; {timings.load_text()}")


if __name__ == "__main__":
    main()
