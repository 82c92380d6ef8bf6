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


if __name__ == "__main__":
    main()
