"""The dataset loader, the rendered sidecars and the Detections file format."""

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402

from edd_sim.constants import ACTIONS  # noqa: E402
from edd_sim.data.dataset import COLUMNS, DatasetError, gt_detections, instance_kinds, load_dataset  # noqa: E402
from edd_sim.data.detections_io import load_detections, rle_decode, rle_encode, save_detections  # noqa: E402
from edd_sim.scene.frame import Detections  # noqa: E402

CSV = Path("FixtureDB/Pepper/Annotations/annotations.csv")


@pytest.fixture
def data(tmp_path):
    return write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 4, size=(18, 32), seed=1)


@pytest.mark.parametrize("naming", ["office", "home"])
def test_round_trip_both_namings(tmp_path, naming):
    root = write_fixture_dataset(tmp_path, ("Home", "Hallway"), 5, size=(18, 32), naming=naming, seed=2)
    df = load_dataset(root)
    assert list(df.columns) == list(COLUMNS)
    assert len(df) == 10 and (df["n_raters"] == 3).all()
    assert list(df["domain"]) == ["Home"] * 5 + ["Hallway"] * 5
    assert list(df["ref"][:5]) == ["0", "1", "2", "3", "4"]
    assert all(Path(p).exists() for p in df["image_path"])
    if naming == "home":
        assert Path(df["image_path"][0]).name.startswith("0_") and "people" in Path(df["image_path"][0]).name
    raw = pd.read_csv(root / CSV)
    expected = raw.groupby("IMAGE_ID")[list(ACTIONS)].mean()
    got = df.set_index("image_id")[list(ACTIONS)]
    np.testing.assert_allclose(got.loc[expected.index].to_numpy(), expected.to_numpy())
    assert df["mask_path"].notna().all() and df["scene_path"].notna().all()


def test_real_layout_has_no_sidecars(tmp_path):
    df = load_dataset(write_fixture_dataset(tmp_path, ("Home",), 3, size=(18, 32), sidecars=False))
    assert df["mask_path"].isna().all() and df["scene_path"].isna().all()
    with pytest.raises(DatasetError, match="--detections"):
        gt_detections(df.iloc[0])


def test_robot_and_domain_filters(tmp_path):
    write_fixture_dataset(tmp_path, ("Home", "BigOffice-2"), 3, size=(18, 32), robot="Pepper")
    write_fixture_dataset(tmp_path, ("Home",), 2, size=(18, 32), robot="NAO", seed=5)
    assert len(load_dataset(tmp_path)) == 8
    assert set(load_dataset(tmp_path, robot="pepper")["robot"]) == {"Pepper"}
    assert len(load_dataset(tmp_path, robot="Pepper", domains=["Home"])) == 3
    with pytest.raises(DatasetError, match="no images for domain"):
        load_dataset(tmp_path, robot="NAO", domains=["Home", "BigOffice-2"])


def test_collection_root_is_accepted(data):
    assert len(load_dataset(data / "FixtureDB")) == 8


def _edit_csv(root, fn):
    path = root / CSV
    table = pd.read_csv(path)
    fn(table).to_csv(path, index=False)
    return path


def test_missing_column(data):
    _edit_csv(data, lambda t: t.drop(columns=["Carry Drinks"]))
    with pytest.raises(DatasetError, match=r"annotations\.csv: missing columns \['Carry Drinks'\]"):
        load_dataset(data)


def test_missing_image(data):
    (data / "FixtureDB/Pepper/Images/BigOffice-2_2.png").unlink()
    with pytest.raises(DatasetError, match=r"annotations\.csv: no image for BigOffice-2_2"):
        load_dataset(data)


@pytest.mark.parametrize("value", [6, 0, float("nan"), "bad"])
def test_bad_score(data, value):
    def edit(t):
        t["Cleaning"] = t["Cleaning"].astype(object)
        t.loc[4, "Cleaning"] = value
        return t

    _edit_csv(data, edit)
    with pytest.raises(DatasetError, match=r"annotations\.csv: line 6: score .* for 'Cleaning'"):
        load_dataset(data)


def test_unknown_and_malformed_domains(data):
    _edit_csv(data, lambda t: t.assign(IMAGE_ID=t["IMAGE_ID"].str.replace("BigOffice-2", "Moonbase")))
    with pytest.raises(DatasetError, match="unknown domain 'Moonbase'"):
        load_dataset(data)
    _edit_csv(data, lambda t: t.assign(IMAGE_ID=t["IMAGE_ID"].str.replace("Moonbase", "moonbase")))
    with pytest.raises(DatasetError, match="'moonbase' is not a domain id"):
        load_dataset(data)
    _edit_csv(data, lambda t: t.assign(IMAGE_ID=t["IMAGE_ID"].str.replace("Pepper_moonbase_", "Peppermoonbase")))
    with pytest.raises(DatasetError, match="is not <Robot>_<Domain>_<ref>"):
        load_dataset(data)


def test_robot_folder_mismatch(data):
    _edit_csv(data, lambda t: t.assign(IMAGE_ID=t["IMAGE_ID"].str.replace("Pepper_", "NAO_")))
    with pytest.raises(DatasetError, match="names robot 'NAO' but the file is in the 'Pepper' folder"):
        load_dataset(data)


def test_duplicate_rater_row(data):
    _edit_csv(data, lambda t: t.assign(Rater=[0, 1, 2] * (len(t) // 3)))
    assert len(load_dataset(data)) == 8  # one row per rater: fine
    _edit_csv(data, lambda t: t.assign(Rater=[0, 1, 1] * (len(t) // 3)))
    with pytest.raises(DatasetError, match="rater 1 rated Pepper_Home_0 twice"):
        load_dataset(data)


def test_image_id_in_two_collections(tmp_path):
    write_fixture_dataset(tmp_path, ("Home",), 2, size=(18, 32), collection="A")
    write_fixture_dataset(tmp_path, ("Home",), 2, size=(18, 32), collection="B")
    with pytest.raises(DatasetError, match="IMAGE_ID Pepper_Home_0 is also annotated in .*A/Pepper"):
        load_dataset(tmp_path)


def test_raters_pool_over_files(data):
    path = data / CSV
    table = pd.read_csv(path)
    table.iloc[:3].to_csv(path.with_name("extra.csv"), index=False)  # three more raters for Home_0
    df = load_dataset(data)
    assert df.set_index("image_id").at["Pepper_Home_0", "n_raters"] == 6


def test_gt_detections_from_sidecars(data):
    df = load_dataset(data)
    row = df.iloc[0]
    det = gt_detections(row)
    kinds = instance_kinds(row["scene_path"])
    assert "robot" in det.classes and len(det) <= len(kinds)
    assert det.shape == (18, 32) and det.masks.dtype == bool


def test_rle_round_trip():
    rng = np.random.default_rng(0)
    for mask in [np.zeros((3, 4), bool), np.ones((3, 4), bool), rng.random((7, 9)) > 0.5,
                 np.eye(5, dtype=bool)]:
        runs = rle_encode(mask)
        assert runs.sum() == mask.size
        np.testing.assert_array_equal(rle_decode(runs, mask.shape), mask)


def test_detections_file_round_trip(tmp_path, data):
    df = load_dataset(data)
    dets = {row["image_id"]: gt_detections(row) for _, row in df.iterrows()}
    dets["Pepper_Home_9"] = Detections.empty(18, 32)
    path = save_detections(tmp_path / "dets.npz", dets, {"source": "gt", "settings": {"threshold": 0.3}})
    loaded = load_detections(path)
    assert loaded.meta == {"source": "gt", "settings": {"threshold": 0.3}}
    assert set(loaded) == set(dets) and len(loaded) == len(dets)
    for key, det in dets.items():
        back = loaded[key]
        assert back.classes == det.classes
        np.testing.assert_array_equal(back.masks, det.masks)
        np.testing.assert_array_equal(back.boxes, det.boxes)
        np.testing.assert_array_equal(back.scores, det.scores)
    with pytest.raises(ValueError, match="source"):
        save_detections(tmp_path / "x.npz", dets, {})
