"""benchmarks/measure.py: per-round ratios, each process's own peak memory, the row written to a results file."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import measure  # noqa: E402


def test_headline_is_the_median_of_per_round_ratios():
    t = measure.Timings({"base": [1.0, 2.0, 3.0, 4.0, 10.0], "fast": [0.5, 1.0, 1.0, 1.0, 1.0]})
    assert t.ratios("fast", "base") == [2.0, 2.0, 3.0, 4.0, 10.0]
    assert t.headline("fast", "base") == "3.00× (min 2.00, max 10.00) over 5 rounds"


def test_sides_alternate_and_rounds_are_at_least_five():
    order = []
    measure.alternate({"a": lambda: order.append("a"), "b": lambda: order.append("b")}, rounds=5, warmup=False)
    assert order == ["a", "b", "b", "a", "a", "b", "b", "a", "a", "b"]
    with pytest.raises(ValueError, match="at least 5"):
        measure.alternate({"a": lambda: None}, rounds=4)


def test_peak_memory_is_the_process_own(tmp_path):
    """A child that allocates 200 MB and one that does not: each reads its own VmHWM, not the parent's."""
    code = ("import sys; sys.path.insert(0, {bench!r}); import measure, time; x = bytearray({n}); "
            "x[::4096] = b'1' * len(x[::4096]); print(measure.peak_memory_mib())")
    bench = str(Path(measure.__file__).parent)
    big, small = (float(subprocess.run([sys.executable, "-c", code.format(bench=bench, n=n)], capture_output=True,
                                       text=True, check=True).stdout) for n in (200 * 2 ** 20, 1))
    assert big - small > 150
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(2)"])
    try:
        time.sleep(0.3)
        assert 0 < measure.peak_memory_mib(child.pid) < measure.peak_memory_mib() + 100
    finally:
        child.kill()
        child.wait()


def test_load_warning_only_beyond_the_cores():
    assert measure.load_warning(0.1) is None
    assert "WARNING" in measure.load_warning(measure.cores() + 0.5)


def test_record_writes_the_row_with_its_provenance(tmp_path, monkeypatch):
    """A benchmark's row lands in its results file with the command, the machine, the load and the code it used;
    the docs render it as a table row under its provenance line."""
    from edd_sim import results

    monkeypatch.setattr(sys, "argv", [str(Path(measure.__file__).parent / "bench_viz.py"), "--rounds", "5"])
    path = measure.record("bench_viz.py (threads)", "A vs B", "1.50× (min 1.20, max 1.70) over 5 rounds",
                          results_dir=tmp_path)
    assert path == tmp_path / "bench" / "bench_viz-threads.json"
    data = results.read("bench/bench_viz-threads", tmp_path)
    assert data["command"] == "python benchmarks/bench_viz.py --rounds 5"
    assert data["machine"]["cores"] == measure.cores() and data["load"]["before"] >= 0
    assert "benchmarks/bench_viz.py" in data["code"]["paths"] and "benchmarks/measure.py" in data["code"]["paths"]
    assert not results.stale(data)
    text = results.render_table("bench/*:row", tmp_path)
    assert "| `bench_viz.py (threads)` | A vs B | 1.50× (min 1.20, max 1.70) over 5 rounds |" in text
    assert "python benchmarks/bench_viz.py --rounds 5" in text
