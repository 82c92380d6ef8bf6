"""Whole generation pipeline vs render-only, 1 and 2 workers, in alternating rounds.

    nice -n 10 .venv/bin/python benchmarks/bench_generate.py [--per-domain 6] [--rounds 5]

Pipeline = sample + build + render + features + norm model + raters + PNG/JSON
writes, per scene (``edd_sim.data.scene_jobs.run_job``). Render-only = build + render of the
same SceneConfigs in a warm renderer of this process. The three sides (render-only,
pipeline in this process, pipeline on 2 spawned workers) run once per round in an
order that alternates (``benchmarks/measure.py``); the workers are started and warmed
(shader compile) before the first round, and each round writes to a fresh folder.
Memory is each process's own peak (VmHWM), read by the worker itself. Aims:
pipeline >= 50 % of render-only at 256x144; 2 workers >= 1.7x one; < 1.5 GB/worker.

Why 2 workers are not 2x one, measured beside it: one spawned worker held to one core
(``LP_NUM_THREADS=1``, as each of the 2 workers is; a lone ``--workers 1`` process lets Mesa's
llvmpipe rasterise on every core), the renderer alone (sample, build, render; no labels or
files) on that worker vs on the 2 workers, and the machine's own ceiling: a fixed
pure-Python loop run twice in this process vs once on each of the 2 workers.
"""

from __future__ import annotations

import argparse
import itertools
import os
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, peak_memory_mib, record  # noqa: E402

from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from multiprocessing import get_context  # noqa: E402

from edd_sim.data.scene_jobs import Job, init_worker, run_job, worker_pool  # noqa: E402
from edd_sim.scene.render import Renderer  # noqa: E402
from edd_sim.scene.sampling import sample_scene, scene_seed  # noqa: E402
from edd_sim.scene.spec import get_spec, spec_files  # noqa: E402


def _job_with_peak(job: Job) -> tuple[int, float]:
    run_job(job)
    return os.getpid(), peak_memory_mib()


_RENDERER = None


def _render_only(job: Job) -> None:
    """Sample, build and render one scene in a worker (no labels, no files)."""
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = Renderer(job.width, job.height)
    _RENDERER.render(sample_scene(get_spec(job.domain), scene_seed(job.seed, job.domain, job.index)))


def _cpu_loop(n: int = 2_000_000) -> int:
    total = 0
    for i in range(n):
        total += i * i
    return total


def _warm(folder: str) -> tuple[int, float]:
    run_job(Job("Home", 10_000 + os.getpid() % 1000, 0, folder, "Pepper", 256, 144))
    return os.getpid(), peak_memory_mib()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=6)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    domains = list(spec_files())
    configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in domains for i in range(args.per_domain)]
    n = len(configs)
    counter = itertools.count()
    one_core = ProcessPoolExecutor(1, mp_context=get_context("spawn"), initializer=init_worker,
                                   initargs=(os.cpu_count() or 1, os.getpid()))  # LP_NUM_THREADS=1
    with tempfile.TemporaryDirectory() as tmp, worker_pool(2) as pool, one_core:
        def jobs() -> list[Job]:
            folder = f"{tmp}/run{next(counter)}"
            return [Job(d, i, 0, folder, "Pepper", 256, 144) for d in domains for i in range(args.per_domain)]

        renderer = Renderer(256, 144)
        for c in configs[:3]:
            renderer.render(c)
        _warm(f"{tmp}/warm")  # this process's pipeline renderer
        list(pool.map(_warm, [f"{tmp}/warm"] * 4))  # both workers started and warm
        list(one_core.map(_warm, [f"{tmp}/warm"] * 2))
        list(pool.map(_render_only, jobs()[:4])), list(one_core.map(_render_only, jobs()[:2]))
        peaks: dict[int, float] = {}

        def render_only():
            for c in configs:
                renderer.render(c)

        def one_worker():
            for job in jobs():
                run_job(job)

        def two_workers():
            for pid, peak in pool.map(_job_with_peak, jobs()):
                peaks[pid] = max(peak, peaks.get(pid, 0.0))

        def one_core_worker():
            list(one_core.map(run_job, jobs()))

        def render_only_1():
            list(one_core.map(_render_only, jobs()))

        def render_only_2():
            list(pool.map(_render_only, jobs()))

        def cpu_loop_1():
            _cpu_loop(), _cpu_loop()

        def cpu_loop_2():
            list(pool.map(_cpu_loop, [2_000_000] * 2))

        t = alternate({"render-only": render_only, "pipeline, 1 worker": one_worker,
                       "pipeline, 1 worker on 1 core": one_core_worker,
                       "pipeline, 2 workers": two_workers, "render-only, 1 worker on 1 core": render_only_1,
                       "render-only, 2 workers": render_only_2, "CPU loop, 1 process": cpu_loop_1,
                       "CPU loop, 2 processes": cpu_loop_2}, rounds=args.rounds, warmup=False)
    main_peak = peak_memory_mib()
    print(f"scenes: {n} per side per round at 256x144 over {len(domains)} domains")
    print(t.summary("scenes/s", n))
    share = t.ratios("render-only", "pipeline, 1 worker")  # time(pipeline) / time(render) = speed share inverted
    share = [1 / r for r in share]
    print(f"pipeline (1 worker) speed / render-only: median {statistics.median(share):.0%} "
          f"(min {min(share):.0%}, max {max(share):.0%}) (aim >= 50%)")
    print(t.ratio("pipeline, 2 workers", "pipeline, 1 worker") + " (aim >= 1.7)")
    print(t.ratio("pipeline, 1 worker", "pipeline, 1 worker on 1 core")
          + " (what llvmpipe's own threads give one worker)")
    print(t.ratio("pipeline, 2 workers", "pipeline, 1 worker on 1 core") + " (the pipeline's own scaling)")
    print(t.ratio("render-only, 2 workers", "render-only, 1 worker on 1 core") + " (the renderer's own scaling)")
    print(t.ratio("CPU loop, 2 processes", "CPU loop, 1 process") + " (this machine's ceiling for 2 processes)")
    print(f"peak memory (VmHWM): this process {main_peak:.0f} MiB (render-only + 1-worker pipeline); workers "
          + ", ".join(f"{v:.0f}" for v in peaks.values()) + " MiB each (aim < 1536)")
    record("bench_generate.py", "whole pipeline (sample, build, render, annotate, write) vs render-only; "
               "1 vs 2 workers",
               f"pipeline {statistics.median(share):.0%} of render-only (min {min(share):.0%}, max {max(share):.0%}); "
               f"2 workers {t.headline('pipeline, 2 workers', 'pipeline, 1 worker')} one "
               f"({t.headline('pipeline, 2 workers', 'pipeline, 1 worker on 1 core')} one held to one core; "
               f"render-only {t.headline('render-only, 2 workers', 'render-only, 1 worker on 1 core')}; "
               f"a pure CPU loop {t.headline('CPU loop, 2 processes', 'CPU loop, 1 process')}); "
               f"{max(peaks.values()):.0f} MiB per worker (VmHWM); {t.load_text()}")


if __name__ == "__main__":
    main()
