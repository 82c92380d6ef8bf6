"""docs/interop.md: every Python example runs, as written, on a tiny sequence ``generate`` wrote (its
``out/`` paths moved into the test's folder)."""

import os
import re
from pathlib import Path

import pytest

os.environ.setdefault("WANDB_MODE", "disabled")
PAGE = Path(__file__).resolve().parent.parent / "docs" / "interop.md"
FENCE = re.compile(r"^```python\n(.*?)^```", re.M | re.S)
EXAMPLES = FENCE.findall(PAGE.read_text())
NEEDS = {"avalanche": "avalanche", "from datasets": "datasets", "webdataset": "webdataset"}


def test_the_page_has_one_example_per_target():
    assert len(EXAMPLES) == 4
    assert [next((m for k, m in NEEDS.items() if k in e), "torch") for e in EXAMPLES] == [
        "torch", "avalanche", "datasets", "webdataset"]


@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_the_example_runs(rendered_sequence, tmp_path, index, capsys):
    example = EXAMPLES[index]
    for key, module in NEEDS.items():
        if key in example:
            pytest.importorskip(module, reason=f"the {module} extra (scripts/setup.sh installs it)")
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "sequence").symlink_to(rendered_sequence)
    code = example.replace('"out/', f'"{tmp_path}/out/')
    assert code != example
    exec(compile(code, f"{PAGE}:example {index + 1}", "exec"), {"__name__": "__interop_example__"})
    printed = capsys.readouterr().out
    assert printed.strip(), "the example prints what it read"


RAY_PAGE = PAGE.with_name("ray.md")
RAY_EXAMPLE = next(e for e in FENCE.findall(RAY_PAGE.read_text()) if ".data.read_webdataset" in e)


def test_ray_pages_shards_example_reads_exported_shards(rendered_sequence, tmp_path):
    """Run as a user runs it: a script in a fresh process (Ray binds to the loopback interface only when the
    project sets it up before Ray is first imported, which a test process may already have done)."""
    import importlib.util
    import subprocess
    import sys

    for module in ("ray", "webdataset"):
        if importlib.util.find_spec(module) is None:
            pytest.skip(f"the {module} extra (scripts/setup.sh installs it)")
    from edd_sim.data.export import export

    shards = export(rendered_sequence, tmp_path / "out" / "sequence-wds", fmt="webdataset", shard_mb=64)
    code = RAY_EXAMPLE.replace('"out/', f'"{tmp_path}/out/')
    assert code != RAY_EXAMPLE and shards
    script = tmp_path / "read_shards.py"
    script.write_text(code)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    printed = done.stdout.strip().splitlines()[-1]
    assert printed.split()[-1] in {"Home", "MeetingRoom", "Hallway", "BigOffice-2", "BigOffice-3", "SmallOffice"}
    assert "(" in printed  # the image's shape
