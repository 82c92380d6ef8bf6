"""Bad input: every fault class gets one clear ``error: ...`` line (exit 2, no traceback),
before any work, and nothing already written is lost or mixed.

Processes (locks, two real writers, ``kill -9``, Ctrl-C, the viewer's address) are in
``test_faults_processes.py``. Data is tiny: fixture datasets of 64x36 images; the one
training run trains one step of one epoch at 32x18.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from edd_sim.cli import app
from edd_sim.data.dataset import DatasetError, gt_detections, image_warnings, load_dataset
from edd_sim.data.detections_io import load_detections, save_detections
from edd_sim.guard import GuardError, check_name, output_lock, sweep_temporaries
from edd_sim.io import atomic_path

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402

runner = CliRunner()
DOMAINS = ("Home", "BigOffice-2")
TRAIN = ["--domains", "Home,BigOffice-2", "--folds", "2", "--epochs", "1", "--weights", "none", "--size", "32x18",
         "--workers", "1", "--threads", "1", "--quiet"]


def fails(args, *fragments) -> str:
    """Run the CLI; it must fail with exit code 2 and one ``error:`` line holding every fragment."""
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 2, res.output + repr(res.exception)
    assert isinstance(res.exception, SystemExit) and "Traceback" not in res.output, res.output
    errors = [line for line in res.output.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, res.output
    for fragment in fragments:
        assert fragment in errors[0], errors[0]
    return errors[0]


def files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> Path:
    return write_fixture_dataset(tmp_path_factory.mktemp("faults"), DOMAINS, 6, size=(36, 64), seed=4)


@pytest.fixture(scope="module")
def detections_file(data, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("dets") / "gt.npz"
    save_detections(path, {r["image_id"]: gt_detections(r) for _, r in load_dataset(data).iterrows()}, {"source": "gt"})
    return path


# ---------------------------------------------------------------- train: options checked before any work
@pytest.mark.parametrize("option, value, message", [
    ("--epochs", "0", "--epochs must be an integer of at least 1, got 0"),
    ("--batch-size", "-4", "--batch-size must be an integer of at least 2"),
    ("--buffer", "0", "--buffer must be an integer of at least 1"),
    ("--decoys", "-1", "--decoys must be an integer of at least 0"),
    ("--patience", "-1", "--patience must be"),
    ("--lr", "nan", "--lr must be a positive finite number"),
    ("--lr", "-0.1", "--lr must be a positive finite number"),
    ("--size", "0x0", "--size '0x0': width must be 16-3840"),
    ("--size", "wide", "expected WIDTHxHEIGHT"),
    ("--device", "cuda:7", "--device cuda:7: this machine has"),
    ("--device", "tpu", "--device 'tpu': expected auto, cpu or cuda[:N]"),
    ("--mode", "sideways", "--mode 'sideways': expected image or action"),
    ("--robot", "../../etc", "--robot '../../etc': expected a name"),
    ("--folds", "1", "--folds must be at least 2"),
])
def test_bad_train_options_fail_before_anything_is_made(data, tmp_path, option, value, message):
    fails(["train", data, *TRAIN, option, value, "--out", tmp_path / "run"], message)
    assert not (tmp_path / "run").exists()  # no half-made run folder


def test_out_that_is_a_file_or_cannot_be_written(data, tmp_path):
    (tmp_path / "file").write_text("precious")
    for command in (["train", data, *TRAIN], ["generate", "--domains", "Home", "--per-domain", "1"]):
        fails([*command, "--out", tmp_path / "file"], f"{tmp_path / 'file'}: is a file, not a folder")
        fails([*command, "--out", tmp_path / "file" / "sub"], f"is inside {tmp_path / 'file'}, which is a file")
        fails([*command, "--out", "/proc/edd-sim/out"], "/proc/edd-sim/out: cannot write there")
    fails(["segment", data, "--source", "gt", "--out", tmp_path], "is a folder; expected the Detections file")
    fails(["segment", data, "--source", "gt", "--out", tmp_path / "file" / "d.npz"], "is a file, not a folder")
    assert (tmp_path / "file").read_text() == "precious" and sorted(p.name for p in tmp_path.iterdir()) == ["file"]


# ---------------------------------------------------------------- train: a resume on other data is refused
def test_a_resume_on_other_data_settings_or_threads_is_refused(tmp_path):
    data = write_fixture_dataset(tmp_path / "data", DOMAINS, 6, size=(36, 64), seed=4)
    run = tmp_path / "run"
    args = ["train", data, *TRAIN, "--out", run, "--stop-after", "1"]
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    fingerprint = yaml.safe_load((run / "config.yaml").read_text())["fingerprint"]
    assert fingerprint["torch_threads"] == 1 and fingerprint["images"].startswith("12 (")
    before = files(run)

    write_fixture_dataset(tmp_path / "data", DOMAINS, 7, size=(36, 64), seed=4)  # the dataset grows
    fails(args, f"{run} holds a run with a different config or data", "2 image(s) added (Pepper_BigOffice-2_6, "
          "Pepper_Home_6)", "add --overwrite", "or use another --out")
    fails([*args[:-2], "--epochs", "2", "--stop-after", "1"], "epochs: 1 -> 2")
    i = args.index("--threads")
    fails([*args[:i + 1], "2", *args[i + 2:]], "torch CPU threads: 1 -> 2", "pass --threads 1 to resume")
    assert files(run) == before  # refused before anything was written

    write_fixture_dataset(tmp_path / "data", DOMAINS, 6, size=(36, 64), seed=4)  # the same ids, files rewritten
    (tmp_path / "data" / "FixtureDB" / "Pepper" / "Images" / "Home_6.png").unlink()
    fails(args, "image, mask or scene files (size or modification time) changed")

    res = runner.invoke(app, [str(a) for a in [*args, "--overwrite"]])  # start afresh on the current data
    assert res.exit_code == 0, res.output
    assert yaml.safe_load((run / "config.yaml").read_text())["fingerprint"]["image_files"] != fingerprint["image_files"]
    assert not (run / "predictions.csv").exists() and (run / "folds" / "fold0" / "checkpoint.pt").exists()


def test_a_damaged_checkpoint_on_resume_is_named_and_can_be_set_aside(tmp_path, data):
    """A truncated checkpoint.pt makes the resumed train fail in one line naming it; moved aside, the same
    command trains that fold again and finishes."""
    run = tmp_path / "run"
    args = ["train", data, *TRAIN, "--out", run]
    res = runner.invoke(app, [str(a) for a in [*args, "--stop-after", "1"]])
    assert res.exit_code == 0, res.output
    ckpt = run / "folds" / "fold0" / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[: ckpt.stat().st_size // 2])
    fails(args, str(ckpt), "damaged or truncated file", "move it aside", "fold 0 is trained again")
    ckpt.rename(tmp_path / "set-aside.pt")
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    assert (run / "metrics.json").exists() and ckpt.exists()


def test_a_damaged_prediction_file_on_resume_is_named(tmp_path, data):
    run = tmp_path / "run"
    args = ["train", data, *TRAIN, "--out", run]
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    history = run / "folds" / "fold1" / "history.csv"
    history.write_bytes(b"")
    (run / "predictions.csv").unlink()
    fails(args, str(history), "damaged or truncated file", f"move {history.parent} aside")


def test_a_resume_with_other_folds_is_refused(tmp_path, data):
    """A run folder whose splits.csv holds other folds (e.g. from before the scikit-learn splits) cannot resume."""
    run = tmp_path / "run"
    args = ["train", data, *TRAIN, "--out", run, "--stop-after", "1"]
    assert runner.invoke(app, [str(a) for a in args]).exit_code == 0
    splits = pd.read_csv(run / "splits.csv", dtype={"image_id": str})
    test0 = splits.index[(splits["fold"] == 0) & (splits["part"] == "test")][0]
    train0 = splits.index[(splits["fold"] == 0) & (splits["part"] == "train")][0]
    splits.loc[[test0, train0], "part"] = ["train", "test"]
    splits.to_csv(run / "splits.csv", index=False)
    before = files(run)
    fails(args, f"{run / 'splits.csv'} holds other folds", "--overwrite")
    assert files(run) == before


def test_overwrite_only_removes_a_run_folder(data, tmp_path):
    (tmp_path / "notes.txt").write_text("precious")
    fails(["train", data, *TRAIN, "--out", tmp_path, "--overwrite"], "is not a run folder (no config.yaml)",
          "not removing its contents")
    assert (tmp_path / "notes.txt").read_text() == "precious"


# ---------------------------------------------------------------- Detections files
def _variant(source: Path, dest: Path, **changes) -> Path:
    with np.load(source, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    arrays.update(changes)
    for key in [k for k, v in changes.items() if v is None]:
        del arrays[key]
    with open(dest, "wb") as out:
        np.savez(out, **arrays)
    return dest


def test_broken_detections_files_are_named_with_what_is_wrong(data, detections_file, tmp_path):
    with np.load(detections_file) as f:
        rle, classes = f["rle"], f["classes"]
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "dets.txt").write_text("Home_0 human 0 0 10 10\n")
    (tmp_path / "truncated.npz").write_bytes(detections_file.read_bytes()[:400])
    cases = {
        tmp_path / "empty.npz": "not a Detections file: expected the .npz archive that `edd-sim segment`",
        tmp_path / "dets.txt": "expected the .npz archive that `edd-sim segment` or `edd-sim segment --from-coco` "
                               "writes, found a text or other file",
        tmp_path / "truncated.npz": "not a Detections file (empty, truncated or corrupt",
        _variant(detections_file, tmp_path / "noformat.npz", format=None): "not a Detections file",
        _variant(detections_file, tmp_path / "norle.npz", rle=None): "missing arrays ['rle']",
        _variant(detections_file, tmp_path / "short.npz", rle=rle[:-1]): "rle_first must rise from 0 to",
        _variant(detections_file, tmp_path / "runs.npz", rle=rle + 1): "does not cover its image",
        _variant(detections_file, tmp_path / "classes.npz", classes=classes[:-1]): "first must rise from 0 to",
        _variant(detections_file, tmp_path / "dtype.npz", boxes=np.zeros((len(classes), 4), "U1")): "wrong type",
    }
    for path, message in cases.items():
        with pytest.raises(ValueError, match=message.replace("(", r"\(").replace("[", r"\[")):
            load_detections(path)
    fails(["train", data, *TRAIN, "--detections", tmp_path / "truncated.npz", "--out", tmp_path / "run"],
          f"--detections {tmp_path / 'truncated.npz'}: not a Detections file")
    fails(["train", data, *TRAIN, "--detections", tmp_path / "absent.npz", "--out", tmp_path / "run"], "no such file")
    fails(["train", data, *TRAIN, "--detections", tmp_path / "dets.txt", "--out", tmp_path / "run"],
          "found a text or other file")
    assert not (tmp_path / "run").exists()
    assert len(load_detections(detections_file)) == 12  # the intact file still loads


# ---------------------------------------------------------------- a broken run folder
def test_a_broken_config_yaml_is_one_error(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.json").write_text("{}")
    for text, message in [("config: [", "config.yaml: not readable YAML (line 1"),
                          ("- just a list", "not a run's config.yaml"),
                          ("config: {data: x}\nresolved: {}", "not a run's config.yaml"),
                          ("config: {data: x, colour: red}\nresolved: {order: [Home]}", "unknown field(s) colour"),
                          ("config: {folds: 2}\nresolved: {order: [Home]}", "field 'data' missing"),
                          ("config: {data: x, folds: many}\nresolved: {order: [Home]}", "'folds' a positive integer")]:
        (run / "config.yaml").write_text(text)
        fails(["evaluate", run], message)
        fails(["table", run], message)
    fails(["evaluate", tmp_path / "nothing"], "not a run folder (no config.yaml)")


# ---------------------------------------------------------------- names that become paths
def test_names_that_become_paths_are_checked(tmp_path):
    for bad in ("../up", "a/b", "..", ".hidden", "", "x" * 300):
        with pytest.raises(GuardError):
            check_name(bad, "name")
    assert check_name("Pepper-2.v1", "name") == "Pepper-2.v1"
    out = tmp_path / "out"
    for command in ("generate", "sequence"):
        fails([command, "--out", out, "--domains", "Home", "--per-domain", "1", "--robot", "../../escape"],
              "--robot '../../escape': expected a name of letters, digits and '-'")
        fails([command, "--out", out, "--domains", "Home", "--per-domain", "1", "--robot", "Pep_per"],
              "--robot 'Pep_per'")
    assert list(tmp_path.iterdir()) == []  # nothing written, inside --out or outside it

    data = write_fixture_dataset(tmp_path / "data", ("Home",), 2, size=(36, 64))
    csv = data / "FixtureDB" / "Pepper" / "Annotations" / "annotations.csv"
    csv.write_text(csv.read_text().replace("Pepper_Home_1,", "Pepper_Home_../../../etc/passwd,"))
    with pytest.raises(DatasetError, match=r"line \d+: IMAGE_ID 'Pepper_Home_../../../etc/passwd': its ref .* must be "
                                           "a plain name"):
        load_dataset(data)


# ---------------------------------------------------------------- temporaries are never data
def test_temporaries_are_never_loaded_and_are_swept(tmp_path):
    data = write_fixture_dataset(tmp_path / "data", ("Home",), 3, size=(36, 64))
    folder = data / "FixtureDB" / "Pepper"
    expected = load_dataset(data)
    # what a kill inside atomic_path leaves (in .tmp/), and what older versions left beside the file
    (folder / "Annotations" / ".tmp").mkdir()
    (folder / "Annotations" / ".tmp" / "Home.csv.k2j3h4g5.csv").write_text("IMAGE_ID\nhalf a fi")
    (folder / "Annotations" / ".Home.csv.a1b2c3d4.csv").write_text("IMAGE_ID\nhalf a fi")
    (folder / "Images" / ".tmp").mkdir()
    (folder / "Images" / ".tmp" / "Home_9.png.x1y2z3w4.png").write_bytes(b"\x89PNG")
    assert load_dataset(data).equals(expected)

    target = tmp_path / "out" / "table.csv"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            assert tmp.parent == target.parent / ".tmp" and not tmp.name.startswith(".")
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert not target.exists() and not (target.parent / ".tmp").exists()
    with atomic_path(target) as tmp:
        tmp.write_text("whole")
    assert target.read_text() == "whole" and list(target.parent.iterdir()) == [target]  # no .tmp/ left

    # the next writer sweeps its output, but not a folder inside it that is another output (its own lock)
    (data / ".tmp").mkdir()
    (data / ".tmp" / "x.json.abcdefgh.json").write_text("{")
    nested = data / "probe"
    with output_lock(nested, "a nested writer"):
        (nested / ".tmp").mkdir()
        (nested / ".tmp" / "summary.md.abcdefgh.md").write_text("in flight")
        assert sweep_temporaries(data) == 3
    assert (nested / ".tmp" / "summary.md.abcdefgh.md").exists()  # the nested writer's, for its own next run
    assert not (folder / "Annotations" / ".tmp").exists() and not (folder / "Images" / ".tmp").exists()
    assert (folder / "Annotations" / ".Home.csv.a1b2c3d4.csv").exists()  # not ours to remove, and never read


# ---------------------------------------------------------------- odd images, duplicated rows
def test_odd_images_are_counted_and_duplicated_rows_refused(tmp_path):
    data = write_fixture_dataset(tmp_path / "data", ("Home",), 4, size=(36, 64))
    images = data / "FixtureDB" / "Pepper" / "Images"
    cv2.imwrite(str(images / "Home_0.png"), np.zeros((36, 64), np.uint8))  # greyscale
    cv2.imwrite(str(images / "Home_1.png"), np.zeros((36, 64, 3), np.uint16))  # 16-bit
    cv2.imwrite(str(images / "Home_2.png"), np.zeros((8, 8, 3), np.uint8))  # a thumbnail
    warnings = image_warnings(load_dataset(data))
    assert warnings[0].startswith("2 of 4 images are not 8-bit RGB") and "Home_0.png: 8-bit greyscale" in warnings[0]
    assert warnings[1] == "1 of 4 images are smaller than 32 px on a side (e.g. Home_2.png: 8x8)"
    res = runner.invoke(app, ["info", str(data)])
    assert res.exit_code == 0 and "warning: 2 of 4 images are not 8-bit RGB" in res.output

    (images / "Home_3.png").write_bytes(b"not a png at all")
    with pytest.raises(DatasetError, match="Home_3.png: not a readable image"):
        image_warnings(load_dataset(data))

    csv = data / "FixtureDB" / "Pepper" / "Annotations" / "annotations.csv"
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join([*lines, lines[2]]) + "\n")  # a copied line
    with pytest.raises(DatasetError, match=rf"lines 3 and {len(lines) + 1} are the same row for Pepper_Home_0 .*"
                                           "add a Rater column"):
        load_dataset(data)


# ---------------------------------------------------------------- a spec that validates but cannot be sampled
def test_a_valid_spec_that_cannot_be_sampled_fails_before_rendering(tmp_path, monkeypatch):
    from edd_sim.scene.spec import get_spec

    spec = yaml.safe_load(Path(get_spec("SmallOffice").path).read_text())
    spec.update(domain="Cupboard", furniture=[{"kind": "cabinet", "count": [4, 4], "place": "wall"},
                                              {"kind": "desk", "count": [3, 3], "place": "center"}])
    spec["room"].update(width=[1.5, 1.5], depth=[1.5, 1.5])
    spec["population"]["adults"] = [10, 10]
    (tmp_path / "cupboard.yaml").write_text(yaml.safe_dump(spec))
    monkeypatch.setenv("EDD_SIM_SCENES", str(tmp_path))
    get_spec.cache_clear()
    try:
        fails(["generate", "--out", tmp_path / "out", "--domains", "Home,Cupboard", "--per-domain", "1"],
              f"{tmp_path / 'cupboard.yaml'}: the spec is valid but its scenes cannot be sampled", "no free place")
    finally:
        get_spec.cache_clear()
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- generate: settings recorded first
def test_generate_records_its_settings_before_the_first_scene(tmp_path, monkeypatch):
    import edd_sim.data.generate as G

    def killed(job):
        manifest = json.loads((tmp_path / "Rendered" / "manifest.json").read_text())
        assert manifest["seed"] == 3 and manifest["size"] == [64, 36]
        assert manifest["unfinished"] == {"domains": ["Home"], "per_domain": 2} and manifest["domains"] == {}
        raise KeyboardInterrupt  # as a kill would stop it, before any scene is written

    monkeypatch.setattr(G, "run_job", killed)
    res = runner.invoke(app, ["generate", "--out", str(tmp_path), "--domains", "Home", "--per-domain", "2",
                              "--seed", "3", "--size", "64x36"])
    assert res.exit_code == 130 and "Traceback" not in res.output
    assert f"interrupted; finished scenes are kept in {tmp_path}: run the same command again to resume" in res.output
    before = files(tmp_path)
    base = ["generate", "--out", tmp_path, "--domains", "Home", "--size", "64x36"]
    fails([*base, "--per-domain", "2", "--seed", "4"], "made with seed=3, not 4")
    fails([*base, "--per-domain", "2", "--seed", "3", "--size", "65x36"], "made with size=[64, 36], not [65, 36]")
    fails([*base, "--per-domain", "5", "--seed", "3"], "an unfinished run of --domains Home --per-domain 2")
    assert files(tmp_path) == before


# ---------------------------------------------------------------- annotation CSVs: no rows, not UTF-8
def _latin1_reason_on_line_4(csv: Path) -> None:
    lines = csv.read_text().splitlines()
    lines[3] = lines[3].rsplit(",", 1)[0] + ",caf\u00e9"  # a spreadsheet's Latin-1 export
    csv.write_bytes(("\n".join(lines) + "\n").encode("latin-1"))


def test_a_header_only_or_latin1_annotation_csv_is_one_line(data, tmp_path):
    import shutil

    for name, write, words in [
        ("header", lambda csv: csv.write_text(csv.read_text().splitlines()[0] + "\n"),
         ("no data rows, only the header",)),
        ("latin1", _latin1_reason_on_line_4, ("line 4, column", "byte 0xe9 is not UTF-8", "save the file as UTF-8")),
    ]:
        copy = tmp_path / name
        shutil.copytree(data, copy)
        csv = next(copy.rglob("Annotations/*.csv"))
        write(csv)
        fails(["info", copy], str(csv), *words)
