"""One way to time two sides of a benchmark: alternating rounds, the median of per-round ratios.

    from measure import alternate, peak_memory_mib, record
    result = alternate({"baseline": fn_a, "candidate": fn_b}, rounds=5)
    print(result.report("candidate", "baseline", unit="img/s", work=n_images))
    record("bench_x.py", "what it compares", f"{result.headline('candidate', 'baseline')}; {result.load_text()}")

Each round runs every side once, in an order that alternates between rounds, so drift
on a shared machine enters both sides alike. The headline is the median over rounds of
``time(baseline) / time(candidate)`` (a speed ratio: > 1 means the candidate is faster),
with its min and max; at least ``MIN_ROUNDS`` rounds. The load average before and after
is printed, with a warning when the machine was busier than its cores.

Memory is each process's own peak resident size (``VmHWM`` of ``/proc/PID/status``, read
by the process itself before it exits, or by its parent while it lives), not
``ru_maxrss``, which a forked worker inherits from its parent. ``record`` writes the benchmark's row
into its results file ``docs/results/bench/<name>.json`` (:mod:`edd_sim.results`: the command, commit,
machine, load, and a digest of the benchmark and of every project module it imported), from which
``docs/benchmarks.md`` renders its table (``scripts/figures.py render``).
"""

from __future__ import annotations

import os
import re
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the checkout's edd_sim, run from anywhere


MIN_ROUNDS = 5
STARTED_LOAD = os.getloadavg()[0]  # the load when the benchmark started (measure is imported first)


def load() -> float:
    return os.getloadavg()[0]


def cores() -> int:
    return os.cpu_count() or 1


def peak_memory_mib(pid: int | None = None) -> float:
    """Peak resident memory of process ``pid`` (default: this one) in MiB, from ``/proc/PID/status`` VmHWM."""
    try:
        with open(f"/proc/{pid or os.getpid()}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    if pid not in (None, os.getpid()):
        raise RuntimeError(f"no /proc/{pid}/status: a process's own peak is readable on Linux only")
    import resource  # elsewhere: this process's own peak (a fresh process, so nothing inherited)

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def load_warning(load_avg: float) -> str | None:
    if load_avg > cores():
        return (f"WARNING: load average {load_avg:.2f} is above the {cores()} cores: other work shared the machine; "
                "ratios are noisier than usual and absolute times are slower")
    return None


def record(benchmark: str, compares: str, measured: str, results_dir: Path | None = None) -> Path:
    """Write the benchmark's row to ``docs/results/bench/<benchmark>.json`` and print it.

    ``benchmark`` is the script's file name, with the part in parentheses for a second row of one script
    (``"bench_x.py (threads)"``). The code the row depends on is the script and every module of the project
    it has imported by now; the load is the load when the script started and now. ``results_dir`` (default
    ``docs/results``) is where the file goes.
    """
    from edd_sim import results

    name = "bench/" + re.sub(r"[^\w.-]+", "-", benchmark.removesuffix(".py").replace(".py (", "-")).strip("-")
    code = [Path(sys.argv[0]).resolve().relative_to(results.ROOT).as_posix(), *results.loaded_code()]
    recorder = results.Recorder(name, tuple(sorted(set(code))), results.command_line(), results.command_line(),
                                round(STARTED_LOAD, 2))
    row = results.table(["benchmark", "what it compares", "measured"], [[f"`{benchmark}`", compares, measured]])
    path = recorder.write(results.path_of(name, results_dir or results.RESULTS_DIR), {"row": row})
    print(f"{benchmark} | {compares} | {measured}\n-> {path}", flush=True)
    warning = load_warning(max(STARTED_LOAD, load()))
    if warning:
        print(warning, flush=True)
    return path


@dataclass
class Timings:
    seconds: dict[str, list[float]] = field(default_factory=dict)
    load_before: float = 0.0
    load_after: float = 0.0

    def ratios(self, candidate: str, baseline: str) -> list[float]:
        return [b / c for b, c in zip(self.seconds[baseline], self.seconds[candidate])]

    def summary(self, unit: str = "", work: float | None = None) -> str:
        """The load and each side's median time per round (and rate, given the work per round)."""
        lines = [f"load average {self.load_before:.2f} before, {self.load_after:.2f} after ({cores()} cores)"]
        warning = load_warning(max(self.load_before, self.load_after))
        if warning:
            lines.append(warning)
        for side, secs in self.seconds.items():
            med = statistics.median(secs)
            rate = f", {work / med:.1f} {unit}" if work else ""
            lines.append(f"{side:>24}: median {med:.3f} s per round{rate} (rounds: {', '.join(f'{s:.3f}' for s in secs)})")
        return "\n".join(lines)

    def ratio(self, candidate: str, baseline: str) -> str:
        return f"{candidate} / {baseline} speed: {self.headline(candidate, baseline, 3)}"

    def headline(self, candidate: str, baseline: str, digits: int = 2) -> str:
        """``median X (min A, max B) over N rounds`` of the per-round speed ratios."""
        r = self.ratios(candidate, baseline)
        return (f"{statistics.median(r):.{digits}f}× (min {min(r):.{digits}f}, max {max(r):.{digits}f}) "
                f"over {len(r)} rounds")

    def median(self, side: str) -> float:
        return statistics.median(self.seconds[side])

    def load_text(self) -> str:
        return f"load {self.load_before:.2f}→{self.load_after:.2f}"

    def report(self, candidate: str, baseline: str, unit: str = "", work: float | None = None) -> str:
        return self.summary(unit, work) + "\n" + self.ratio(candidate, baseline)


def alternate(sides: dict[str, Callable[[], object]], rounds: int = MIN_ROUNDS, warmup: bool = True) -> Timings:
    """Time each side once per round, alternating the order between rounds (at least ``MIN_ROUNDS``)."""
    if rounds < MIN_ROUNDS:
        raise ValueError(f"rounds must be at least {MIN_ROUNDS} (the median of fewer ratios says little)")
    names = list(sides)
    if warmup:
        for name in names:
            sides[name]()
    out = Timings({name: [] for name in names}, load_before=load())
    for r in range(rounds):
        for name in (names if r % 2 == 0 else names[::-1]):
            t0 = time.perf_counter()
            sides[name]()
            out.seconds[name].append(time.perf_counter() - t0)
    out.load_after = load()
    return out
