"""Benchmark: what one calibration-sweep trial costs under the paper-like recipe beside the demo's recipe.

    python benchmarks/bench_recipe.py [--data out/demo/data] [--per-domain 30] [--run edd-cl] [--rounds 5]

Both trials are read from ``scenes/sweeps/calibration.yaml`` (``demo_<run>`` and ``paper_<run>``: the
recipes exactly as the sweep runs them, 5 folds, one worker, the shipped sim-pretrained encoder) and run
in this process with :func:`learners.runner.run_experiment`, on the first ``--per-domain`` images of each
domain of ``--data`` (the sweep's trials use all 200; both recipes' costs grow with the images). Each
recipe has a view cache of its own, shared by its trials as a sweep's trials share theirs: the first trial
of each builds it (timed once, "cold"), the rounds after reuse it ("warm", the sweep's steady state).
The sides alternate over ``--rounds`` rounds; the headline is the median of the per-round ratios of trial
time (paper-like / demo), which the sweep's target wants at most 5.

A second row says how much faster the paper-like trial could get without changing its recipe: one training
step of its trainable tail (blocks K..18 of both encoders and the head, on a batch of cached block outputs at
144×256, one torch thread as the trial) beside a float32 matrix product of the same floating-point work on
the same thread, alternating. Their speed ratio is the share of the core's attainable matmul rate the tail
reaches; below 1, its inverse bounds what any layout or kernel change could gain. The forward work is
:class:`torch.utils.flop_counter.FlopCounterMode`'s count (2 × the multiply-adds of every convolution and
matrix product); a training step is taken as 3 × forward.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, peak_memory_mib, record  # noqa: E402

TARGET = 5.0  # the bound on paper-like / demo trial cost


def trials(data: str, run: str, per_domain: int) -> dict:
    """The two recipes' RunConfigs of the calibration sweep's ``run``, on ``data``."""
    from learners.sweep_spec import load_sweep

    sweep = load_sweep(ROOT / "scenes" / "sweeps" / "calibration.yaml", data=data)
    found = {t.name: t.config for t in sweep.trials}
    return {recipe: dataclasses.replace(found[f"{recipe}_{run}"], per_domain=per_domain)
            for recipe in ("demo", "paper")}


def tail_step(config):
    """One training step of ``config``'s trainable tail on random block outputs: (step, forward FLOPs)."""
    import torch
    from torch.utils.flop_counter import FlopCounterMode

    from learners.frozen import Tail
    from learners.networks import build_model

    model, _ = build_model(config.arch, config.weights)
    k, (h, w) = config.freeze_blocks, config.size
    with torch.no_grad():
        shape = model.encoders()[0].features[:k](torch.zeros(1, 3, h, w)).shape[1:]
    tail = Tail(model, k).train()
    trunk = torch.randn(config.batch_size, len(model.encoders()), *shape)
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        tail(trunk)
    optimizer = torch.optim.Adam(tail.parameters(), lr=config.lr)

    def step():
        optimizer.zero_grad()
        torch.nn.functional.mse_loss(tail(trunk), torch.zeros(len(trunk), 9)).backward()
        optimizer.step()
    return step, counter.get_total_flops()


def compute_bound(config, rounds: int) -> str:
    """The tail step's share of a same-work float32 matmul's speed, one thread (see the module's docstring)."""
    import torch

    torch.set_num_threads(config.threads or 1)
    step, forward = tail_step(config)
    n = 512
    a, b = torch.randn(n, n), torch.randn(n, n)
    repeats = max(1, round(3 * forward / (2 * n**3)))

    def matmul():
        for _ in range(repeats):
            torch.mm(a, b)
    timings = alternate({"tail step": step, "same-work matmul": matmul}, rounds=max(rounds, 10))
    print(timings.report("tail step", "same-work matmul"))
    share = statistics.median(timings.ratios("tail step", "same-work matmul"))
    rate = 3 * forward / timings.median("tail step") / 1e9
    headroom = ("it already runs at least as fast as the matmul, so no layout or kernel change has a matmul's "
                "rate left to gain" if share >= 1 else
                f"layout or kernels could make it at most {1 / share:.1f}× faster")
    return (f"the paper-like tail's training step (blocks {config.freeze_blocks}..18 of {config.arch}, batch "
            f"{config.batch_size}, {3 * forward / 1e9:.1f} GFLOP) runs at {rate:.0f} GFLOP/s, "
            f"{timings.headline('tail step', 'same-work matmul')} the speed of a float32 matmul of the same work "
            f"on the same {torch.get_num_threads()} thread: {headroom}; {timings.load_text()}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT / "out" / "demo" / "data"), help="a rendered dataset at 256x144")
    ap.add_argument("--per-domain", type=int, default=30, help="images of each domain a trial trains on")
    ap.add_argument("--run", default="edd-cl", help="the sweep's run label (edd-cl, single-cl, ...)")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    if not Path(args.data).is_dir():
        sys.exit(f"--data {args.data}: not a dataset folder (run `make demo` or `edd-sim generate` first)")

    from learners.runner import run_experiment

    configs = trials(args.data, args.run, args.per_domain)
    with tempfile.TemporaryDirectory() as tmp:
        count = {name: 0 for name in configs}

        def side(name):
            def go():
                count[name] += 1
                cfg = dataclasses.replace(configs[name], cache=f"{tmp}/cache-{name}")
                run_experiment(cfg, Path(tmp) / f"{name}-{count[name]}", progress=False, log=lambda *_: None)
            return go

        sides = {"paper-like trial": side("paper"), "demo-recipe trial": side("demo")}
        cold = {}
        for name, go in sides.items():  # the first trial of each recipe builds its cache
            t0 = time.perf_counter()
            go()
            cold[name] = time.perf_counter() - t0
        timings = alternate(sides, rounds=args.rounds, warmup=False)
    # a ratio of speeds demo/paper is paper's time over demo's: the cost multiple the target bounds
    cost = timings.ratios("demo-recipe trial", "paper-like trial")
    median = statistics.median(cost)
    print(timings.summary())
    print(f"cold (cache built): paper-like {cold['paper-like trial']:.1f} s, demo {cold['demo-recipe trial']:.1f} s, "
          f"ratio {cold['paper-like trial'] / cold['demo-recipe trial']:.1f}")
    verdict = "met" if median <= TARGET else "not met"
    line = (f"paper-like trial costs {median:.1f}× a demo-recipe trial (min {min(cost):.1f}, max {max(cost):.1f}, "
            f"{len(cost)} rounds; target ≤ {TARGET:g}×: {verdict}); cold, cache built: "
            f"{cold['paper-like trial'] / cold['demo-recipe trial']:.1f}×; medians "
            f"{timings.median('paper-like trial'):.0f} s vs {timings.median('demo-recipe trial'):.0f} s for "
            f"{args.run}, 5 folds, {args.per_domain} images per domain; peak {peak_memory_mib() / 1024:.1f} GiB; "
            f"{timings.load_text()}")
    record("bench_recipe.py", "one calibration-sweep trial, paper-like recipe (144×256, last 5 blocks trained, "
           "60 epochs) vs the demo's (128×72, frozen trunk)", line)
    record("bench_recipe.py (compute)", "the paper-like trial's training step vs a same-work float32 matmul, one "
           "thread: how far from the core's attainable rate it runs", compute_bound(configs["paper"], args.rounds))


if __name__ == "__main__":
    main()
