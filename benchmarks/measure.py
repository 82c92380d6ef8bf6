"""One way to time two sides of a benchmark: alternating rounds, the median of per-round ratios.

    from measure import alternate
    result = alternate({"baseline": fn_a, "candidate": fn_b}, rounds=5)
    print(result.report("candidate", "baseline", unit="img/s", work=n_images))

Each round runs every side once, in an order that alternates between rounds, so drift
on a shared machine enters both sides alike. The headline is the median over rounds of
``time(baseline) / time(candidate)`` (a speed ratio: > 1 means the candidate is faster),
with its min and max; the load average before and after is printed, with a warning when
the machine was busier than its cores.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field


def load() -> float:
    return os.getloadavg()[0]


@dataclass
class Timings:
    seconds: dict[str, list[float]] = field(default_factory=dict)
    load_before: float = 0.0
    load_after: float = 0.0

    def ratios(self, candidate: str, baseline: str) -> list[float]:
        return [b / c for b, c in zip(self.seconds[baseline], self.seconds[candidate])]

    def summary(self, unit: str = "", work: float | None = None) -> str:
        """The load and each side's median time per round (and rate, given the work per round)."""
        lines = [f"load average {self.load_before:.2f} before, {self.load_after:.2f} after ({os.cpu_count()} cores)"]
        if max(self.load_before, self.load_after) > (os.cpu_count() or 1):
            lines.append("WARNING: the machine was loaded beyond its cores; ratios are noisier than usual")
        for side, secs in self.seconds.items():
            med = statistics.median(secs)
            rate = f", {work / med:.1f} {unit}" if work else ""
            lines.append(f"{side:>24}: median {med:.3f} s per round{rate} (rounds: {', '.join(f'{s:.3f}' for s in secs)})")
        return "\n".join(lines)

    def ratio(self, candidate: str, baseline: str) -> str:
        r = self.ratios(candidate, baseline)
        return (f"{candidate} / {baseline} speed: median {statistics.median(r):.3f} "
                f"(min {min(r):.3f}, max {max(r):.3f}) over {len(r)} rounds")

    def report(self, candidate: str, baseline: str, unit: str = "", work: float | None = None) -> str:
        return self.summary(unit, work) + "\n" + self.ratio(candidate, baseline)


def alternate(sides: dict[str, Callable[[], object]], rounds: int = 5, warmup: bool = True) -> Timings:
    """Time each side once per round, alternating the order between rounds."""
    if rounds < 1:
        raise ValueError("rounds must be at least 1")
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
