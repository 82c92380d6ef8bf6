"""Whole generation pipeline vs render-only, 1 and 2 workers, in the same run.

    .venv/bin/python benchmarks/bench_generate.py [--per-domain 6]

Pipeline = sample + build + render + features + norm model + raters + PNG/JSON
writes, per scene. Render-only = build + render of the same SceneConfigs in a warm
renderer. Workers are warmed up (shader compile) before timing. Aims (issue 3):
pipeline >= 50 % of render-only at 256x144; 2 workers >= 1.7x one; < 1.5 GB/worker.
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from edd_sim.generate import Job, init_worker, run_job
from edd_sim.render import Renderer
from edd_sim.sampling import sample_scene, scene_seed
from edd_sim.spec import get_spec, spec_files


def _job_with_rss(job: Job) -> tuple[int, float]:
    run_job(job)
    return os.getpid(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _warm(folder: str, workers: int = 0) -> None:
    if workers:
        init_worker(workers)
    run_job(Job("Home", 10_000 + os.getpid() % 1000, 0, folder, "Pepper", 256, 144))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=6)
    args = parser.parse_args()
    domains = list(spec_files())
    with tempfile.TemporaryDirectory() as tmp:
        def jobs(name: str) -> list[Job]:
            return [Job(d, i, 0, f"{tmp}/{name}", "Pepper", 256, 144) for d in domains for i in range(args.per_domain)]

        configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in domains for i in range(args.per_domain)]
        renderer = Renderer(256, 144)
        for c in configs[:3]:
            renderer.render(c)
        t0 = time.perf_counter()
        for c in configs:
            renderer.render(c)
        render_rate = len(configs) / (time.perf_counter() - t0)
        del renderer

        _warm(f"{tmp}/warm")
        t0 = time.perf_counter()
        for job in jobs("one"):
            run_job(job)
        one_rate = len(configs) / (time.perf_counter() - t0)
        one_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

        with ProcessPoolExecutor(2, mp_context=get_context("spawn"), initializer=_warm, initargs=(f"{tmp}/warm", 2)) as pool:
            list(pool.map(_job_with_rss, jobs("warmup")[:4]))  # both workers started and warm
            t0 = time.perf_counter()
            results = list(pool.map(_job_with_rss, jobs("two")))
            two_rate = len(configs) / (time.perf_counter() - t0)
        per_worker = {}
        for pid, rss in results:
            per_worker[pid] = max(rss, per_worker.get(pid, 0))

    print(f"scenes: {len(configs)} at 256x144 over {len(domains)} domains")
    print(f"render-only (1 process)    {render_rate:7.1f} scenes/s")
    print(f"pipeline, 1 worker         {one_rate:7.1f} scenes/s   = {one_rate / render_rate:5.0%} of render-only (aim >= 50%)")
    print(f"pipeline, 2 workers        {two_rate:7.1f} scenes/s   = {two_rate / one_rate:5.2f}x one worker (aim >= 1.7x)")
    print(f"peak memory: 1 worker {one_rss:.0f} MiB; 2 workers " + ", ".join(f"{v:.0f}" for v in per_worker.values())
          + " MiB each (aim < 1536)")


if __name__ == "__main__":
    main()
