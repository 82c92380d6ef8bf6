"""Ray vs this machine's own paths, in the same run: generation and a sweep of tiny trials.

    .venv/bin/python benchmarks/bench_ray.py [--per-domain 20] [--rounds 5] [--trials 4] [--skip-sweep]

1. ``generate``: the same scenes (3 domains x N at 256x144, seed 0) with ``--workers 2`` (two
   spawned processes) and with ``--backend ray`` on a local Ray of 2 CPUs, end to end as a user
   runs them (each round starts and stops its pool or its Ray). Also the start-up cost (a run of
   2 scenes, where starting dominates) and the peak memory (VmHWM, each process's own) of each
   render worker and of Ray's own processes (GCS, raylet, agents).
2. ``sweep``: ``--trials`` tiny ``train`` runs (24-image fixture, 2 folds, 2 epochs, 64x36, random
   weights, one torch thread each) as one ``edd-sim sweep`` on a local Ray of 2 CPUs against
   ``run_experiment`` on the same configs one after another (one thread, the same results).

Sides alternate within each round (:mod:`measure`); the headline is the median of the per-round
speed ratios. Do not trust it on a loaded machine: the load average is printed.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from measure import alternate, peak_memory_mib, record  # noqa: E402

DOMAINS = ["Home", "BigOffice-2", "MeetingRoom"]


class PeakMemory:
    """Polls this process's descendants; keeps each one's own peak resident memory (VmHWM) and name."""

    def __init__(self, interval: float = 0.2):
        self.peaks: dict[int, tuple[str, float]] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, args=(interval,), daemon=True)

    def _poll(self, interval):
        while not self._stop.is_set():
            for p in psutil.Process().children(recursive=True):
                try:
                    name, peak = p.name(), peak_memory_mib(p.pid)
                except (RuntimeError, psutil.Error):  # gone meanwhile
                    continue
                self.peaks[p.pid] = (name, max(peak, self.peaks.get(p.pid, ("", 0))[1]))
            self._stop.wait(interval)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()


def bench_generate(per_domain: int, rounds: int) -> str:
    from edd_sim.data.generate import generate

    tmp = Path(tempfile.mkdtemp(prefix="bench-ray-"))
    counter = iter(range(10**6))

    def side(backend: str, n: int):
        def run():
            out = tmp / f"{backend}-{next(counter)}"
            generate(DOMAINS, n, seed=0, out=out, width=256, height=144, workers=2, progress=False, backend=backend)
            shutil.rmtree(out)
        return run

    print(f"generate: {len(DOMAINS) * per_domain} scenes at 256x144 per round, 2 workers / 2 Ray CPUs")
    timings = alternate({"local --workers 2": side("local", per_domain), "ray": side("ray", per_domain)},
                        rounds=rounds, warmup=False)
    print(timings.report("ray", "local --workers 2", unit="scenes/s", work=len(DOMAINS) * per_domain))
    start = alternate({"local --workers 2": side("local", 1), "ray": side("ray", 1)}, rounds=rounds, warmup=False)
    print(f"start-up ({len(DOMAINS)} scenes, start and stop included):")
    print(start.report("ray", "local --workers 2"))
    for backend in ("local", "ray"):
        with PeakMemory() as mem:
            side(backend, per_domain)()
        workers = [(n, m) for n, m in mem.peaks.values() if (n.startswith("ray::") and "Agent" not in n)
                   or (backend == "local" and n.startswith("python"))]
        overhead = [(n, m) for n, m in mem.peaks.values() if (n, m) not in workers]
        print(f"peak memory, {backend}: workers " + ", ".join(f"{m:.0f}" for _, m in workers) + " MiB"
              + (f"; Ray's own processes {sum(m for _, m in overhead):.0f} MiB ("
                 + ", ".join(f"{n} {m:.0f}" for n, m in overhead) + ")" if overhead else ""))
    shutil.rmtree(tmp, ignore_errors=True)
    return (f"generate, {len(DOMAINS) * per_domain} scenes: ray / local {timings.headline('ray', 'local --workers 2')}; "
            f"start-up (3 scenes): {start.headline('ray', 'local --workers 2')}; {timings.load_text()}")


def bench_sweep(trials: int, rounds: int) -> str:
    from learners.protocol import RunConfig
    from learners.runner import run_experiment
    from learners.sweep import run_sweep
    from learners.sweep_spec import load_sweep
    from tests.fixtures import write_fixture_dataset

    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    data = write_fixture_dataset(tmp / "data", per_domain=12, size=(36, 64))
    seeds = list(range(42, 42 + trials))
    spec = tmp / "spec.yaml"
    spec.write_text(f"name: bench\ndata: {data}\nfixed: {{domains: [Home, BigOffice-2], folds: 2, epochs: 2, "
                    f"size: 64x36, weights: none, precise_bn: 'off', workers: 1}}\ngrid:\n  seed: {seeds}\n"
                    "resources: {cpu: 1}\nmax_failures: 0\n")
    sweep = load_sweep(spec)
    counter = iter(range(10**6))

    def ray_side():
        out = tmp / f"sweep-{next(counter)}"
        summary = run_sweep(sweep, out, log=lambda *_: None, progress=False)
        assert not summary["failed"], summary["failed"]
        shutil.rmtree(out)

    def sequential():
        out = tmp / f"seq-{next(counter)}"
        for trial in sweep.trials:
            cfg = RunConfig.from_dict({**trial.config.to_dict(), "data": str(data)})
            run_experiment(cfg, out / trial.name, progress=False, log=lambda *_: None)
        shutil.rmtree(out)

    print(f"sweep: {trials} tiny trials (1 CPU, 1 torch thread each) on a local Ray of 2 CPUs vs one after another")
    timings = alternate({"sequential": sequential, "ray sweep": ray_side}, rounds=rounds, warmup=False)
    print(timings.report("ray sweep", "sequential", unit="trials/s", work=trials))
    shutil.rmtree(tmp, ignore_errors=True)
    return f"sweep of {trials} tiny trials: ray / sequential {timings.headline('ray sweep', 'sequential')}; " \
           f"{timings.load_text()}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=20)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--trials", type=int, default=4)
    parser.add_argument("--skip-generate", action="store_true")
    parser.add_argument("--skip-sweep", action="store_true")
    args = parser.parse_args()
    t0 = time.perf_counter()
    measured = []
    if not args.skip_generate:
        measured.append(bench_generate(args.per_domain, args.rounds))
    if not args.skip_sweep:
        measured.append(bench_sweep(args.trials, args.rounds))
    print(f"benchmark took {time.perf_counter() - t0:.0f} s")
    record("bench_ray.py", "generate --backend ray vs --workers 2 (end to end, start-up); a sweep of tiny trials "
               "on a local Ray vs one after another", "; ".join(measured))


if __name__ == "__main__":
    main()
