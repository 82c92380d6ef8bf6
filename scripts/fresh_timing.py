"""docs/results/fresh-timing.json from what scripts/fresh_timing.sh measured (run by it, in the fresh clone, so
the file's commit and code digest are the timed code's; not by hand)."""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from edd_sim import results

sys.path.insert(0, str(Path(__file__).resolve().parent))
import train_work  # noqa: E402


DEMO_TARGET_MIN, TEST_TARGET_MIN = 10, 15  # the README's promise on an idle 2-core machine


def minutes(seconds: float) -> str:
    return f"{int(seconds // 60)} min {seconds % 60:.0f} s"


def slowest(log: str) -> list[list[str]]:
    """pytest's ``--durations`` lines: seconds, phase, test."""
    found = re.findall(r"^(\d+\.\d+)s (call|setup|teardown)\s+(\S+)$", log, re.M)
    return [[f"{float(s):.1f}", phase, f"`{test}`"] for s, phase, test in found]


def summary(log: str) -> str:
    """pytest's closing lines (one per pytest run of ``make test``), e.g. ``585 passed, 2 warnings``."""
    lines = re.findall(r"^=*\s*(\d+ (?:passed|failed)[^\n]*?) in [\d.]+s", log, re.M)
    return "; ".join(lines) if lines else "(no pytest summary line)"


def main() -> int:
    p = argparse.ArgumentParser()
    for name in ("--setup", "--demo", "--test", "--load-before"):
        p.add_argument(name, type=float, required=True)
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--demo-results", type=Path, required=True)
    p.add_argument("--test-log", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    demo = json.loads(a.demo_results.read_text())
    rows = [["`make setup` (a new virtual environment)", minutes(a.setup)],
            [f"`make demo SEED={a.seed}` (empty mesh cache and output folder)", minutes(a.demo)]]
    values = {"setup": minutes(a.setup), "demo": minutes(a.demo), "demo_minutes": f"{a.demo / 60:.1f}",
              "seed": str(a.seed)}
    tables = {"steps": None, "demo-steps": demo["tables"]["timings"]}
    trained = train_work.work(a.demo_results.parent)  # early stopping sets how much training a seed's data asks
    tables["demo-training"] = results.table(list(trained.columns[1:]),
                                            [[str(v) for v in row[1:]] for row in trained.itertuples(index=False)])
    if a.test >= 0:
        log = a.test_log.read_text()
        rows.append([f"`make test` ({summary(log)})", minutes(a.test)])
        values.update(test=minutes(a.test), test_minutes=f"{a.test / 60:.1f}", tests=summary(log))
        tables["durations"] = results.table(["seconds", "phase", "test"], slowest(log))
    if a.test < 0:  # the same tables as a timed suite gives, so that pages naming them render
        tables["durations"] = results.table(["seconds", "phase", "test"], [], note="The suite was not run.")
    tables["steps"] = results.table(["step", "wall"], rows)
    targets = [["`make demo` on a fresh clone", f"≤ {DEMO_TARGET_MIN} min", minutes(a.demo),
                "met" if a.demo <= DEMO_TARGET_MIN * 60 else "not met"]]
    if a.test >= 0:
        targets.append(["`make test` on a fresh clone", f"≤ {TEST_TARGET_MIN} min", minutes(a.test),
                        "met" if a.test <= TEST_TARGET_MIN * 60 else "not met"])
    tables["targets"] = results.table(["what", "target", "recorded", "verdict"], targets,
                                      note="One run on the machine named; other machines of the same kind have "
                                           "run the same commands several times slower.")
    recorder = results.Recorder("fresh-timing", ("edd_sim", "learners", "viz", "scenes", "assets", "tests",
                                                 "pyproject.toml", "constraints.txt", "scripts/setup.sh", "Makefile"),
                                f"scripts/fresh_timing.sh (SEED={a.seed})", "scripts/fresh_timing.sh",
                                a.load_before)
    path = recorder.write(a.out, tables, values)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
