"""Benchmark: a run that builds its frozen-trunk cache, glibc's default malloc vs :func:`edd_sim.devices.keep_freed_memory`.

    nice -n 10 .venv/bin/python benchmarks/bench_malloc.py            # 60 rendered images per domain (made once)
    .venv/bin/python benchmarks/bench_malloc.py --rounds 7 --threads 2

Each side is one ``edd-sim train`` process with the demo's encoder setting (the shipped sim-pretrained encoder,
19 blocks frozen, 128x72, 2 folds, one epoch per domain) on the same data, each with a fresh cache, so the run
is mostly the cache build (views, then the frozen trunk's outputs); ``EDD_SIM_MALLOC=default`` gives the
baseline (malloc as glibc sets it). Sides alternate (``measure.alternate``); the headline is the median of
per-round wall-time ratios.
Also printed per side: system CPU seconds and minor page faults of the process (``getrusage`` of the finished
child), and whether every run's predictions.csv is the same bytes.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import MIN_ROUNDS, alternate, record  # noqa: E402

SETTING = ["--order", "default", "--folds", "2", "--epochs", "1", "--weights", "sim", "--freeze-blocks", "19",
           "--size", "128x72", "--quiet"]


def run(data: Path, out: Path, threads: int, default_malloc: bool) -> dict:
    shutil.rmtree(out, ignore_errors=True)  # a fresh cache (RUN/cache) every time
    env = {**os.environ, "EDD_SIM_MALLOC": "default" if default_malloc else "project"}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "edd_sim.cli", "train", str(data), "--out", str(out),
                    "--threads", str(threads), *SETTING], check=True, env=env, stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return {"wall": wall, "sys": after.ru_stime - before.ru_stime, "faults": after.ru_minflt - before.ru_minflt,
            "predictions": (out / "predictions.csv").read_bytes()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("out/bench/malloc-data"))
    ap.add_argument("--per-domain", type=int, default=60)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=MIN_ROUNDS)
    args = ap.parse_args()
    if not args.data.exists():
        from edd_sim.constants import PAPER_DOMAINS
        from edd_sim.data.generate import generate

        print(f"rendering {args.per_domain} scenes per paper domain into {args.data} (once) ...", flush=True)
        generate(list(PAPER_DOMAINS), args.per_domain, seed=0, out=args.data, workers=2, progress=False)
    work = args.data.parent / "malloc-runs"
    print(f"torch threads {args.threads}, {args.rounds} rounds")
    sides = {"glibc default": True, "keep_freed_memory": False}
    runs: dict[str, list[dict]] = {name: [] for name in sides}

    def side(name: str):
        return lambda: runs[name].append(run(args.data, work / name.replace(" ", "-"), args.threads, sides[name]))

    timings = alternate({name: side(name) for name in sides}, rounds=args.rounds, warmup=False)
    print(timings.report("keep_freed_memory", "glibc default"))
    for name, rows in runs.items():
        print(f"{name:18} sys {statistics.median(r['sys'] for r in rows):5.1f} s  minor page faults "
              f"{statistics.median(r['faults'] for r in rows) / 1e6:.2f} M")
    same = len({r["predictions"] for rows in runs.values() for r in rows}) == 1
    headline = timings.headline("keep_freed_memory", "glibc default")
    print(f"predictions the same bytes: {same}")
    shutil.rmtree(work, ignore_errors=True)
    record("bench_malloc.py", f"`train` building its frozen-trunk cache ({args.per_domain} images per domain, "
               f"{args.threads} torch thread(s)): glibc's default malloc vs `keep_freed_memory`",
               f"speed {headline}; sys {statistics.median(r['sys'] for r in runs['glibc default']):.1f} → "
               f"{statistics.median(r['sys'] for r in runs['keep_freed_memory']):.1f} s; predictions identical: "
               f"{same}; {timings.load_text()}")


if __name__ == "__main__":
    main()
