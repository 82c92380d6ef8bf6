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
