"""A domain spec's ``look:`` (exposure, white balance, contrast of the textured camera) and the envs' exposure."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from edd_sim.scene.render import Renderer
from edd_sim.scene.sampling import sample_scene, scene_seed
from edd_sim.scene.scene_config import Look, SceneConfig
from edd_sim.scene.spec import LOOK_RANGES, SpecError, get_spec, load_spec
from edd_sim.scene.surfaces import EXPOSURE_GAIN, TONE_GAMMA, WHITE_BALANCE_K, camera_gain, kelvin_to_rgb, tone_map

W, H = 128, 72


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(W, H, style="textured")


def _spec_file(tmp_path: Path, look, name: str = "home.yaml") -> Path:
    """The shipped Home spec with ``look`` as its look (None: no ``look:`` at all)."""
    data = yaml.safe_load(Path(get_spec("Home").path).read_text())
    data.pop("look", None)
    if look is not None:
        data["look"] = look
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def _config(look: Look | None = None, domain: str = "Home") -> SceneConfig:
    config = sample_scene(get_spec(domain), scene_seed(0, domain, 0))
    return config if look is None else config.replace(look=look)


def _mean_sd(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x = rgb.reshape(-1, 3).astype(float)
    return x.mean(0), x.std(0)


# ---------------------------------------------------------------- the field
def test_the_look_parses_and_reaches_the_scene(tmp_path: Path):
    spec = load_spec(_spec_file(tmp_path, {"exposure": 0.5, "white_balance": 5200, "contrast": 1.1}))
    assert spec.look == Look(0.5, 5200.0, 1.1)
    assert load_spec(_spec_file(tmp_path, {"contrast": 1.2})).look == Look(contrast=1.2)  # the rest: defaults
    assert load_spec(_spec_file(tmp_path, None)).look == Look() == Look(0.0, WHITE_BALANCE_K, 1.0)
    config = sample_scene(spec, 5)
    assert config.look == spec.look
    assert SceneConfig.from_json(config.to_json()) == config
    old = json.loads(config.to_json())
    old.pop("look")  # a scene file written before looks: the default look
    assert SceneConfig.from_dict(old).look == Look()
    assert dataclasses.replace(config, look=Look()) == SceneConfig.from_dict(old)


@pytest.mark.parametrize("look, field, words", [
    ({"exposure": 3}, "look.exposure", "[-2, 2], got 3"),
    ({"white_balance": 900}, "look.white_balance", "[2500, 10000], got 900"),
    ({"contrast": "high"}, "look.contrast", "[0.5, 2], got 'high'"),
    ({"contrast": True}, "look.contrast", "got True"),
    ({"gamma": 2.0}, "look.gamma", "unknown field; allowed: exposure, white_balance, contrast"),
    (5, "look", "expected a mapping, got int"),
])
def test_bad_looks_are_one_line_errors(tmp_path: Path, look, field, words):
    path = _spec_file(tmp_path, look)
    with pytest.raises(SpecError) as caught:
        load_spec(path)
    message = str(caught.value)
    assert message.startswith(f"{path}: field '{field}': ") and words in message, message
    assert "\n" not in message


def test_the_ranges_hold_the_defaults():
    for name, (lo, hi) in LOOK_RANGES.items():
        assert lo <= getattr(Look(), name) <= hi


# ---------------------------------------------------------------- the pixels
def test_the_default_look_is_the_camera_without_looks(tmp_path: Path, renderer: Renderer):
    """A spec without ``look:`` renders as one with the default knobs spelled out, and the default camera is the
    fixed one: the same gain and the same tone table as before looks."""
    without = sample_scene(load_spec(_spec_file(tmp_path, None, "a.yaml")), 11)
    spelled = sample_scene(load_spec(_spec_file(tmp_path, {"exposure": 0, "white_balance": 4300, "contrast": 1},
                                                "b.yaml")), 11)
    assert np.array_equal(renderer.render(without).rgb, renderer.render(spelled).rgb)
    for stops in (-1.0, 0.0, 0.5):
        assert np.array_equal(camera_gain(stops), EXPOSURE_GAIN * 2.0 ** stops / np.asarray(kelvin_to_rgb(4300.0)))
    levels = np.arange(256, dtype=np.uint8)
    before = np.clip((levels / 255.0) ** (2.2 / TONE_GAMMA) * 255 + 0.5, 0, 255).astype(np.uint8)
    assert np.array_equal(tone_map(levels), before)


def test_look_exposure_adds_to_the_renderers_and_follows_its_sign(renderer: Renderer):
    config = _config(Look())
    base = renderer.render(config).rgb
    brighter = renderer.render(config.replace(look=Look(exposure=0.5))).rgb
    darker = renderer.render(config.replace(look=Look(exposure=-0.5))).rgb
    assert darker.mean() + 5 < base.mean() < brighter.mean() - 5
    # the look's stops and the renderer's are one exposure: +0.5 on either gives the same frame
    assert np.array_equal(Renderer(W, H, style="textured", exposure=0.5).render(config).rgb, brighter)


def test_white_balance_and_contrast_do_what_they_say(renderer: Renderer):
    config = _config(Look())
    base_mean, base_sd = _mean_sd(renderer.render(config).rgb)
    warm_mean, _ = _mean_sd(renderer.render(config.replace(look=Look(white_balance=6500))).rgb)
    assert warm_mean[0] / warm_mean[2] > base_mean[0] / base_mean[2] + 0.05  # a cooler white: the frame warmer
    _, contrast_sd = _mean_sd(renderer.render(config.replace(look=Look(contrast=1.3))).rgb)
    assert (contrast_sd > base_sd * 1.15).all()


def test_the_flat_look_and_the_dim_shift_keep_their_meaning(renderer: Renderer):
    from edd_sim.probe.shifts import shift_config

    config = _config(Look(exposure=1.0, white_balance=6000, contrast=1.4))
    flat = Renderer(W, H, style="flat")
    assert np.array_equal(flat.render(config).rgb, flat.render(config.replace(look=Look())).rgb)
    dim = shift_config(config, "dim", severity=5)
    assert dim.look == config.look and dim.lighting != config.lighting
    assert renderer.render(dim).rgb.mean() + 5 < renderer.render(config).rgb.mean()


def test_the_paper_domains_carry_their_fitted_looks():
    from edd_sim.constants import PAPER_DOMAINS

    looks = {d: get_spec(d).look for d in PAPER_DOMAINS}
    assert all(sample_scene(get_spec(d), 3).look == look for d, look in looks.items())
    assert any(look != Look() for look in looks.values())


# ---------------------------------------------------------------- the envs
ENVS = """
import warnings
import numpy as np, gymnasium as gym
import edd_sim.sim.maniskill_env
from edd_sim.scene.render import Renderer
from edd_sim.sim import register_envs

warnings.simplefilter("ignore")
means = {}
for stops in (0.0, 1.0):
    env = gym.make("EDDSocialScene-v1", obs_mode="rgb+segmentation", sim_backend="physx_cpu", render_backend="cpu",
                   domain="Hallway", seed=3, width=128, height=72, exposure=stops)
    obs, _ = env.reset()
    rgb = obs["sensor_data"]["camera"]["rgb"][0].numpy().astype(int)
    frame = Renderer(128, 72, exposure=stops).render(env.unwrapped.config)
    assert np.abs(rgb - frame.rgb.astype(int)).mean() < 2.0, f"exposure {stops}: RGB differs from the renderer"
    means[stops] = rgb.mean()
    env.close()
assert means[1.0] > means[0.0] + 5, means
walk_id, _ = register_envs()
walk = {}
for stops in (0.0, -1.0):
    env = gym.make(walk_id, width=64, height=36, domain="Hallway", exposure=stops)
    obs, _ = env.reset(seed=3)
    walk[stops] = obs["rgb"].astype(float).mean()
    env.close()
assert walk[-1.0] < walk[0.0] - 5, walk
for make in (lambda: gym.make("EDDSocialScene-v1", sim_backend="physx_cpu", render_backend="cpu", exposure=9),
             lambda: gym.make(walk_id, width=64, height=36, exposure="x")):
    try:
        make()
        raise AssertionError("accepted a bad exposure")
    except ValueError as exc:
        assert "exposure" in str(exc) and "from -4 to 4" in str(exc) and "\\n" not in str(exc), exc
print("ENVS OK", flush=True)
"""


def test_the_envs_take_an_exposure():
    result = subprocess.run([sys.executable, "-c", ENVS], capture_output=True, text=True, timeout=300)
    assert "ENVS OK" in result.stdout, result.stderr[-3000:]
