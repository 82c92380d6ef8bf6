"""The documentation's figures come from results files (edd_sim/results.py): every marked block of README.md and
docs/*.md is what its file renders, every file it names exists and carries its provenance, benchmark rows were
measured on a machine that was not busier than its cores, and a figure whose code changed is seen as stale."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import pytest

from edd_sim import results

ROOT = Path(__file__).resolve().parent.parent
PAGES = results.pages()
sys.path.insert(0, str(ROOT / "scripts"))
import figures  # noqa: E402


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_block_is_what_its_results_file_renders(page):
    text = page.read_text()
    assert results.render_page(text) == text, (
        f"{page.name}: a figure block differs from its results file: run `python scripts/figures.py render`")


def test_every_results_file_has_its_provenance_and_is_shown():
    assert results.names(), "docs/results/ holds no results file"
    shown = {ref.rsplit(":", 1)[0] for page in PAGES for ref in results.references(page.read_text())}
    for name in results.names():
        data = results.read(name)  # validates the required fields
        assert data["name"] == name
        assert data["commit"] and re.fullmatch(r"[0-9a-f]{40}", data["commit"]), name
        assert data["machine"]["cpu"] and data["machine"]["cores"] >= 1, name
        assert any(Path(name).match(s) for s in shown), f"{name}: shown on no page"


def test_benchmark_rows_were_measured_at_most_at_the_cores_load():
    for name in results.names():
        if name.startswith("bench/"):
            data = results.read(name)
            busiest = max(data["load"]["before"], data["load"]["after"])
            assert busiest <= data["machine"]["cores"], f"{name}: measured at load {busiest}"


def test_a_figure_whose_code_changed_is_stale(tmp_path):
    rec = results.start("x", code=["edd_sim/results.py"], command="python make_x.py")
    data = rec.record({"t": results.table(["a", "b"], [[1, "2.0"]])}, {"v": "0.48"})
    assert not results.stale(data)
    assert results.stale({**data, "code": {**data["code"], "digest": "0" * 64}})
    assert results.stale({**data, "code": {"paths": ["edd_sim/no_such_module.py"], "digest": data["code"]["digest"]}})
    (tmp_path / "x.json").write_text(json.dumps({**data, "code": {**data["code"], "digest": "0" * 64}}))
    page = "a\n<!-- figure x:t -->\nold\n<!-- /figure -->\nb <!-- value x:v -->0.4<!-- /value --> c\n"
    fresh = results.render_page(page, tmp_path)
    assert "| a | b |\n|---|---|\n| 1 | 2.0 |" in fresh and "<!-- value x:v -->0.48<!-- /value -->" in fresh
    assert "older version" not in fresh and "python make_x.py" in fresh
    assert "From an older version" in results.render_page(page, tmp_path, mark_stale=True)
    assert results.render_page(fresh, tmp_path) == fresh  # rendering is idempotent


def test_a_block_naming_what_does_not_exist_is_one_clear_error(tmp_path):
    with pytest.raises(results.ResultsError, match="no such results file"):
        results.render_page("<!-- figure nothing:t -->\n<!-- /figure -->", tmp_path)
    rec = results.start("x", code=["edd_sim/results.py"], command="c")
    rec.write(tmp_path / "x.json", {"t": results.table(["a"], [[1]])})
    with pytest.raises(results.ResultsError, match="has no table 'u'.*it has: t"):
        results.render_page("<!-- figure x:u -->\n<!-- /figure -->", tmp_path)
    with pytest.raises(results.ResultsError, match="has no value 'w'"):
        results.render_page("<!-- value x:w -->1<!-- /value -->", tmp_path)
    with pytest.raises(results.ResultsError, match="2 cells under 1 columns"):
        results.table(["a"], [[1, 2]])


def test_record_copies_a_commands_results_file_and_refuses_a_mismatched_name(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(results, "RESULTS_DIR", tmp_path / "results")
    rec = results.start("demo", code=["edd_sim/results.py"], command="edd-sim demo --out o")
    source = rec.write(tmp_path / "results.json", {"t": results.table(["a"], [[1]])})
    assert figures.record("probe", source) == 2
    assert figures.record("demo", source) == 0
    assert results.read("demo", tmp_path / "results")["command"] == "edd-sim demo --out o"


def test_fresh_timing_reads_pytests_durations_and_summary():
    import fresh_timing

    log = ("===== slowest 30 durations =====\n254.28s call     tests/test_ray.py::test_two_node[a-b]\n"
           "9.55s setup    tests/test_ray.py::test_x\n(2 durations < 0.005s hidden.)\n"
           "===== 585 passed, 2 warnings in 747.73s (0:12:27) =====\n")
    assert fresh_timing.slowest(log) == [["254.3", "call", "`tests/test_ray.py::test_two_node[a-b]`"],
                                         ["9.6", "setup", "`tests/test_ray.py::test_x`"]]
    assert fresh_timing.minutes(747.7) == "12 min 28 s"
    assert fresh_timing.summary(log) == "585 passed, 2 warnings"
    assert fresh_timing.summary("500 passed in 600.1s (0:10:00)\n12 passed, 1 skipped in 200.0s\n") == \
        "500 passed; 12 passed, 1 skipped"


def test_train_work_sums_each_runs_epochs_from_its_histories(tmp_path):
    import train_work

    header = "fold,step,trained_through,epoch,train_loss,val_loss,best_val,improved,lr,samples,train_s,epoch_s\n"
    for run, epochs in (("edd-cl", 3), ("edd-ft", 1)):
        for fold in (0, 1):
            folder = tmp_path / "runs" / run / "folds" / f"fold{fold}"
            folder.mkdir(parents=True)
            (folder / "history.csv").write_text(header + "".join(
                f"{fold},0,Home,{e},1.0,0.5,0.5,True,0.001,10,0.1,0.25\n" for e in range(1, epochs + 1)))
    frame = train_work.work(tmp_path).set_index("run")
    assert frame.loc["edd-cl", "epochs"] == 6 and frame.loc["edd-ft", "epochs"] == 2
    assert frame.loc["all", "epochs"] == 8 and frame.loc["all", "samples"] == 80
    assert frame.loc["all", "epoch seconds"] == 2.0
