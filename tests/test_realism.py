"""``edd-sim realism``: statistics ordered on synthetic images, one-line errors, the command end to end."""

import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from edd_sim.cli import app
from edd_sim.probe.realism import found, image_stats, parse_detectors, RealismError

sys.path.insert(0, str(Path(__file__).parent))
from test_faults import fails  # noqa: E402

runner = CliRunner()


def _noise(seed: int, sigma: float, shape=(144, 256)) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = np.full((*shape, 3), 128.0)
    return np.clip(base + rng.normal(0, sigma, (*shape, 1)), 0, 255).astype(np.uint8).repeat(3, 2)[..., :3]


def test_texture_grows_with_fine_noise_and_flat_shading_has_none():
    flat = np.full((144, 256, 3), 120, np.uint8)
    flat[:, 128:] = 200  # one strong edge: left out of the texture
    weak, strong = _noise(0, 3.0), _noise(0, 8.0)
    t = [image_stats(im)["texture"] for im in (flat, weak, strong)]
    assert t[0] == pytest.approx(0.0, abs=1e-6) and t[0] < t[1] < t[2]


def test_saturation_colour_match_and_spectrum_are_ordered():
    grey = np.full((72, 128, 3), 128, np.uint8)
    pale = grey.copy()
    pale[..., 0] = 170
    vivid = grey.copy()
    vivid[..., 0], vivid[..., 1:] = 230, 30
    s = [image_stats(im)["saturation"] for im in (grey, pale, vivid)]
    assert s[0] == 0 and s[0] < s[1] < s[2]
    white = _noise(1, 20.0)
    smooth = cv2.GaussianBlur(white, (0, 0), 3)
    assert image_stats(smooth)["spectrum_slope"] < image_stats(white)["spectrum_slope"] - 1
    assert abs(image_stats(white)["spectrum_slope"]) < 0.5  # white noise: a flat spectrum


def test_found_matches_boxes_one_to_one():
    gt = np.array([[10, 10, 30, 60], [50, 10, 70, 60]], float)
    assert found(gt, np.array([[8, 5, 33, 66]])) == 1
    assert found(gt, np.array([[8, 5, 33, 66], [48, 8, 72, 62], [49, 9, 71, 61]])) == 2
    assert found(gt, np.zeros((0, 4))) == 0 and found(gt, np.array([[100, 100, 120, 140]])) == 0


def test_detector_list_is_checked():
    assert parse_detectors("hog") == ("hog",) and parse_detectors("none") == ()
    with pytest.raises(RealismError, match="allowed: hog, mediapipe"):
        parse_detectors("hog,yolo")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> Path:
    from edd_sim.data.generate import generate

    root = tmp_path_factory.mktemp("rendered")
    generate(["Home"], 2, seed=3, out=root / "data", width=128, height=72, progress=False)
    return root / "data"


@pytest.fixture()
def real(tmp_path) -> Path:
    folder = tmp_path / "real" / "Home"
    folder.mkdir(parents=True)
    for i in range(2):
        cv2.imwrite(str(folder / f"frame{i}.jpg"), _noise(i, 12.0, (108, 192)))
    return tmp_path / "real"


def test_bad_folders_and_options_are_one_line_errors(rendered, real, tmp_path):
    fails(["realism", tmp_path / "nowhere", rendered], "REAL_DIR", "no such folder")
    (tmp_path / "empty").mkdir()
    fails(["realism", tmp_path / "empty", rendered], "REAL_DIR", "no images")
    fails(["realism", real, tmp_path / "empty"], "DATA", "no annotation files")
    fails(["realism", real, rendered, "--detectors", "yolo"], "--detectors", "allowed: hog, mediapipe")
    fails(["realism", real, rendered, "--width", "8"], "--width", "32-4096")
    boxes = tmp_path / "boxes.csv"
    boxes.write_text("image,x1,y1\nframe0.jpg,1,2\n")
    fails(["realism", real, rendered, "--real-boxes", boxes], "--real-boxes", "missing columns", "x2")
    boxes.write_text("image,x1,y1,x2,y2\nother.jpg,1,2,3,4\n")
    fails(["realism", real, rendered, "--real-boxes", boxes], "--real-boxes", "line 2", "not in REAL_DIR")
    (real / "Home" / "broken.png").write_bytes(b"not a png")
    fails(["realism", real, rendered, "--detectors", "none"], "broken.png", "not a readable image")


def test_the_command_end_to_end(rendered, real, tmp_path):
    boxes = tmp_path / "boxes.csv"
    boxes.write_text("image,x1,y1,x2,y2,kind\nframe0.jpg,20,10,50,100,adult\nframe1.jpg,60,30,80,70,child\n")
    out = tmp_path / "out"
    res = runner.invoke(app, ["realism", str(real), str(rendered), "--out", str(out), "--detectors", "hog",
                              "--real-boxes", str(boxes)])
    assert res.exit_code == 0, res.output + repr(res.exception)
    table = pd.read_csv(out / "realism.csv")
    assert list(table["source"]) == ["real", "rendered"] and list(table["domain"]) == ["Home", "Home"]
    real_row, rendered_row = table.iloc[0], table.iloc[1]
    assert real_row["texture"] > rendered_row["texture"]  # noise frames against flat shading
    assert real_row["colour_match"] == pytest.approx(1.0)
    assert real_row["agent_height_median"] == pytest.approx((90 / 108 + 40 / 108) / 2, abs=1e-4)
    assert rendered_row["agents"] >= 1 and 0 < rendered_row["agent_height_mean"] <= 1
    assert 0 <= rendered_row["found_hog"] <= 1 and real_row["people"] == 2
    assert "| real | Home |" in (out / "realism.md").read_text() and "found by hog" in res.output
    assert len(pd.read_csv(out / "realism-images.csv")) == 4


def test_channel_statistics_against_a_numeric_target(tmp_path):
    from edd_sim.probe.realism import TARGETS, channel_table, measure, parse_target, Frame

    folder = tmp_path / "frames"
    folder.mkdir()
    halves = np.zeros((40, 64, 3), np.uint8)
    halves[:20] = (255, 128, 0)  # half the pixels at one colour, half black: mean = colour / 2, SD = colour / 2
    cv2.imwrite(str(folder / "a.png"), halves[..., ::-1])
    cv2.imwrite(str(folder / "b.png"), np.zeros((40, 64, 3), np.uint8))
    frames = [Frame(folder / "a.png", "A", "rendered"), Frame(folder / "b.png", "B", "rendered")]
    per_image = measure(frames, width=64)
    target = ((0.25, 0.125, 0.0), (0.5, 0.25, 0.25))
    table = channel_table(per_image, target).set_index("domain")
    a = table.loc["A"]
    assert [a["mean_R"], a["mean_G"], a["mean_B"]] == pytest.approx([0.5, 128 / 510, 0.0], abs=1e-6)
    assert [a["sd_R"], a["sd_G"], a["sd_B"]] == pytest.approx([0.5, 128 / 510, 0.0], abs=1e-6)
    pooled = table.loc["all"]  # both images: a quarter of the pixels coloured
    assert pooled["mean_R"] == pytest.approx(0.25, abs=1e-6) and pooled["mean_R_minus_target"] == pytest.approx(0.0, abs=1e-6)
    assert pooled["sd_R"] == pytest.approx(np.sqrt(0.25 * 0.75), abs=1e-6)
    assert pooled["sd_R_of_target"] == pytest.approx(np.sqrt(0.25 * 0.75) / 0.5, abs=1e-6)
    assert parse_target("custom-norm") == TARGETS["custom-norm"]
    assert parse_target("0.1,0.2,0.3,0.4,0.5,0.6") == ((0.1, 0.2, 0.3), (0.4, 0.5, 0.6))
    for bad in ("0.1,0.2", "warm", "0.1,0.2,0.3,0,0.5,0.6", "2,0,0,0.1,0.1,0.1"):
        with pytest.raises(RealismError, match="--target"):
            parse_target(bad)


def test_rendered_frames_alone_against_the_target(rendered, tmp_path):
    out = tmp_path / "out"
    res = runner.invoke(app, ["realism", str(rendered), "--out", str(out), "--detectors", "none"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    channels = pd.read_csv(out / "realism-channels.csv")
    assert list(channels["source"]) == ["target", "rendered"]
    assert channels.iloc[0]["mean_R"] == pytest.approx(0.640)
    row = channels.iloc[1]
    assert 0 < row["mean_R"] < 1 and row["sd_G_of_target"] == pytest.approx(row["sd_G"] / 0.244, abs=1e-3)
    assert "against the target (custom-norm)" in res.output and "| rendered | Home |" in res.output
    res = runner.invoke(app, ["realism", str(rendered), "--out", str(out), "--detectors", "none", "--target",
                              "0.5,0.5,0.5,0.2,0.2,0.2"])
    assert res.exit_code == 0 and pd.read_csv(out / "realism-channels.csv").iloc[1]["mean_R_minus_target"] == \
        pytest.approx(row["mean_R"] - 0.5, abs=1e-4)
    fails(["realism", rendered, "--target", "bright"], "--target", "custom-norm")
