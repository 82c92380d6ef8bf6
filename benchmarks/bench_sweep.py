"""A local Ray sweep of minute-long trials against the same runs one after another.

    .venv/bin/python benchmarks/bench_sweep.py [--per-domain 200] [--trials 4] [--rounds 5] [--folds 2]
                                               [--data DATASET] [--sequential-threads N]

The trials are the demo's recipe (``--folds`` folds: 2 as in the demo, 5 as in the claims sweep; up to
30 epochs per domain with patience 10, lr 0.0003, no minimum improvement, a 300-sample buffer, 128x72)
from the shipped sim-pretrained encoder with all 19 blocks frozen, on a small rendered dataset (Home,
BigOffice-2, MeetingRoom; ``--per-domain`` scenes each, seed 11, rendered once before timing, or the
first ``--per-domain`` of ``--data``): CL and FT of EDD (bbox) and of the single branch,
then other seeds, ``--trials`` in all, sharing one cache folder as a sweep's trials do.

- ``ray sweep``: one ``edd-sim sweep`` (:func:`learners.sweep.run_sweep`) on a local Ray of this machine's
  CPUs, one CPU and one torch thread per trial: start Ray, check the trials, run them, write the results
  (with the floor and ceiling) and stop Ray, all timed.
- ``sequential``: the same runs with ``run_experiment`` (what ``edd-sim train`` calls) one after another in
  this process, with torch threads = the cores, as a user would run them on this machine (no imports or
  process start in its time: the stricter side).

Each round starts both sides from an empty cache folder. Sides alternate within each round
(:mod:`measure`); the headline is the median of the per-round speed ratios. The load average is printed:
on a machine shared with other work the ratio is noisy.
"""

from __future__ import annotations

import argparse
import itertools
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from measure import alternate, cores, record  # noqa: E402

DOMAINS = ["Home", "BigOffice-2", "MeetingRoom"]
RECIPE = ("epochs: 30, patience: 10, lr: 0.0003, min_delta: 0.0, buffer: 300, size: 128x72, "
          "weights: sim, freeze_blocks: 19, workers: 1")
MODELS = ("{arch: dual, strategy: bbox}", "{arch: single, strategy: nodec}")


def spec_text(data: Path, per_domain: int, trials: int, cache: str, folds: int = 2) -> str:
    """A spec of ``trials`` trials on the first ``per_domain`` images of each domain: regime x model, then
    again with the next seed, and so on."""
    rows = (f"    - {{label: s{seed}-{regime}-{m}, regime: {regime}, seed: {seed}, {model[1:-1]}}}"
            for seed in itertools.count(42) for regime in ("cl", "ft") for m, model in enumerate(MODELS))
    return (f"name: bench\ndata: {data}\nfixed: {{domains: [{', '.join(DOMAINS)}], per_domain: {per_domain}, folds: {folds}, {RECIPE}, "
            f"cache: {cache}}}\n"
            "grid:\n  run:\n" + "\n".join(itertools.islice(rows, trials)) + "\nresources: {cpu: 1}\nmax_failures: 0\n")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=200)
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--folds", type=int, default=2, help="folds per trial (5: the claims sweep's, longer trials)")
    parser.add_argument("--sequential-threads", type=int, default=cores(),
                        help="torch threads of the sequential runs (default: the cores, as a user runs them; 1: the "
                        "same work per run as a trial, which on a loaded machine is the fairer baseline)")
    parser.add_argument("--data", type=Path, help="a rendered dataset with the three domains, of which the first "
                        "--per-domain images of each are used (default: render them)")
    args = parser.parse_args()

    from edd_sim.data.generate import generate
    from learners.protocol import RunConfig
    from learners.runner import run_experiment
    from learners.sweep import run_sweep
    from learners.sweep_spec import load_sweep

    t0 = time.perf_counter()
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    data = args.data
    if data is None:
        data = tmp / "data"
        generate(DOMAINS, args.per_domain, seed=11, out=data, workers=cores(), progress=False)
    counter = itertools.count()

    def fresh(side: str) -> tuple[Path, Path]:
        out = tmp / f"{side}-{next(counter)}"
        return out, out / "cache"

    def ray_side():
        out, cache = fresh("sweep")
        spec = tmp / "spec.yaml"
        spec.write_text(spec_text(data.resolve(), args.per_domain, args.trials, str(cache), args.folds))
        summary = run_sweep(load_sweep(spec), out, log=lambda *_: None, progress=False)
        assert not summary["failed"], summary["failed"]
        shutil.rmtree(out)

    def sequential():
        out, cache = fresh("sequential")
        spec = tmp / "spec-seq.yaml"
        spec.write_text(spec_text(data.resolve(), args.per_domain, args.trials, str(cache), args.folds))
        for trial in load_sweep(spec).trials:
            cfg = RunConfig.from_dict({**trial.config.to_dict(), "threads": args.sequential_threads})
            run_experiment(cfg, out / trial.name, progress=False, log=lambda *_: None)
        shutil.rmtree(out)

    print(f"sweep: {args.trials} trials of the demo recipe ({args.folds} folds) on {len(DOMAINS)} x {args.per_domain} images "
          f"(sim encoder, 19 frozen blocks), one CPU and torch thread each on a local Ray of {cores()} CPUs, "
          f"vs one after another with {args.sequential_threads} torch thread(s)")
    timings = alternate({"sequential": sequential, "ray sweep": ray_side}, rounds=args.rounds, warmup=False)
    print(timings.report("ray sweep", "sequential", unit="trials/min", work=args.trials * 60))
    print(f"benchmark took {time.perf_counter() - t0:.0f} s")
    shutil.rmtree(tmp, ignore_errors=True)
    record("bench_sweep.py", f"a local Ray sweep of {args.trials} trials (demo recipe, {args.folds} folds, sim encoder, 1 CPU each, "
               f"{args.per_domain} images per domain) vs the same runs one after another "
               f"({args.sequential_threads} torch threads)",
               f"ray / sequential {timings.headline('ray sweep', 'sequential')}; {timings.load_text()}")


if __name__ == "__main__":
    main()
