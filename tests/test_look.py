"""The textured look: procedural materials, real-world UVs; the flat look of rooms and furniture as before styles."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from edd_sim.scene.assets import _recipe_materials
from edd_sim.data.generate import GenerateError, generate
from edd_sim.scene.render import Renderer, scene_items
from edd_sim.scene.sampling import sample_scene, scene_seed
from edd_sim.scene.spec import SpecError, get_spec, load_spec
from edd_sim.scene.textures import MATERIALS, make_texture

W, H = 256, 144


@pytest.fixture(scope="module")
def renderers() -> dict[str, Renderer]:
    return {style: Renderer(W, H, style=style) for style in ("flat", "textured")}


def _config(domain: str = "Home", index: int = 0):
    return sample_scene(get_spec(domain), scene_seed(0, domain, index))


def texture_energy(rgb: np.ndarray) -> float:
    """Mean |Laplacian| of the grey image at 256 px wide, away from strong edges (docs/look.md)."""
    h = round(rgb.shape[0] * 256 / rgb.shape[1])
    grey = cv2.cvtColor(cv2.resize(rgb, (256, h), interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY).astype(np.float32)
    lap = np.abs(cv2.Laplacian(grey, cv2.CV_32F))
    strong = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)) > 100
    strong = cv2.dilate(strong.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return float(lap[~strong].mean())


# ---------------------------------------------------------------- textures
def _seam_ratio(image: np.ndarray, axis: int) -> float:
    """The wrap-around step (last row to first) against the largest step inside (element borders included)."""
    img = image.astype(np.float32)
    steps = np.abs(np.diff(img, axis=axis)).mean(axis=(1 - axis, 2))
    wrap = np.abs(img.take(0, axis) - img.take(-1, axis)).mean()
    return float(wrap / (steps.max() + 1e-6))


@pytest.mark.parametrize("material", list(MATERIALS))
def test_textures_tile_seamlessly(material):
    image = make_texture(material, (0.6, 0.45, 0.3), variant=1, size=128)
    assert image.shape == (128, 128, 3) and image.dtype == np.uint8
    for axis in (0, 1):
        assert _seam_ratio(image, axis) <= 1.5, f"{material}: a seam where copies meet (axis {axis})"


def test_the_seam_check_finds_a_seam():
    rng = np.random.default_rng(0)
    ramp = np.linspace(0, 200, 128)[None, :, None] + rng.normal(0, 1, (128, 128, 3))  # no wrap
    assert _seam_ratio(np.clip(ramp, 0, 255).astype(np.uint8), 1) > 3


def test_textures_are_seeded_and_varied():
    a = make_texture("planks", (0.64, 0.46, 0.32), variant=0, size=128)
    assert np.array_equal(a, make_texture("planks", (0.64, 0.46, 0.32), variant=0, size=128))
    assert not np.array_equal(a, make_texture("planks", (0.64, 0.46, 0.32), variant=1, size=128))
    mean = a.reshape(-1, 3).mean(0) / 255
    assert np.allclose(mean, [0.64, 0.46, 0.32], atol=0.12)  # the palette's colour, varied around it


# ---------------------------------------------------------------- UVs at real-world scale
def _floor_texels_per_metre(renderer: Renderer, config) -> tuple[float, float]:
    import sapien

    renderer.build(config)
    floor = next(e for e in renderer._entities if e.name == "floor")
    part = floor.find_component_by_type(sapien.render.RenderBodyComponent).render_shapes[0].parts[0]
    xyz, uv = part.get_vertices(), part.get_vertex_uv()
    top = part.get_vertex_normal()[:, 2] > 0.5  # the floor box's top face
    size = MATERIALS["planks"].size
    uv_spans, metre_spans = np.sort(np.ptp(uv[top], 0)), np.sort(np.ptp(xyz[top][:, :2], 0))
    return tuple(uv_spans * size / metre_spans)


def test_uv_scale_is_real_world_whatever_the_room(renderers):
    config = _config()
    small = config.replace(room=dataclasses.replace(config.room, width=3.0, depth=2.5))
    large = config.replace(room=dataclasses.replace(config.room, width=14.0, depth=9.0))
    expected = MATERIALS["planks"].size / MATERIALS["planks"].tile  # texels per metre: a plank is 15 cm anywhere
    for room in (small, large):
        for span in _floor_texels_per_metre(renderers["textured"], room):
            assert span == pytest.approx(expected, rel=0.02)


def test_furniture_uvs_are_metres_over_the_tile():
    from edd_sim.scene.assets import furniture_parts
    from edd_sim.scene.surfaces import part_mesh

    config = _config()
    sofa = next(f for f in config.furniture if f.kind == "sofa")
    for size in (sofa.size, (sofa.size[0] * 1.3, sofa.size[1], sofa.size[2])):
        part = next(p for p in furniture_parts(dataclasses.replace(sofa, size=size)) if p.material)
        verts, _, _, uvs = part_mesh(part.mesh)
        # along y (the sofa's length) the u coordinate is metres: the same texel size on a longer sofa
        top = np.abs(verts[:, 1]).argmax()
        assert abs(uvs[top, 0]) == pytest.approx(abs(verts[top, 1]), abs=1e-5)


# ---------------------------------------------------------------- frames
FLAT_REFERENCE = Path(__file__).parent / "data" / "flat-before-styles.npz"  # tests/data/flat_before_styles.py


def test_flat_draws_rooms_and_furniture_as_before_styles():
    """Frames that edd-sim drew before styles (commit 504cb16, tests/data/flat_before_styles.py): the same
    SceneConfigs drawn flat today give the same instance maps and, away from the robot (whose model has
    changed since), the same colours within 2 grey levels (CPU rasterisers differ in the last bits)."""
    from edd_sim.scene.scene_config import SceneConfig

    reference = np.load(FLAT_REFERENCE)
    renderer = Renderer(128, 72, style="flat")
    domains = sorted(k[: -len("_config")] for k in reference.files if k.endswith("_config"))
    assert domains == ["Hallway", "Home", "SmallOffice"]
    for domain in domains:
        config = SceneConfig.from_dict(json.loads(str(reference[f"{domain}_config"])))
        frame = renderer.render(config)
        old_instances = reference[f"{domain}_instances"]
        agents = cv2.dilate(((frame.instances > 0) | (old_instances > 0)).astype(np.uint8), np.ones((5, 5))) > 0
        assert (frame.instances == old_instances).mean() > 0.998, domain
        diff = np.abs(frame.rgb.astype(int) - reference[f"{domain}_rgb"].astype(int)).max(2)[~agents]
        assert diff.mean() < 0.2 and (diff <= 2).mean() > 0.998, (domain, diff.mean(), (diff <= 2).mean())


def test_textured_frames_have_texture_and_the_same_masks(renderers):
    config = _config("Home")
    flat, textured = renderers["flat"].render(config), renderers["textured"].render(config)
    assert texture_energy(textured.rgb) > 2.5 * texture_energy(flat.rgb)
    assert np.array_equal(flat.instances, textured.instances)  # the same geometry: the same masks
    assert flat.table == textured.table
    dense_flat = renderers["flat"].draw(config, renderers["flat"].build(config), dense=True)
    dense_tex = renderers["textured"].draw(config, renderers["textured"].build(config), dense=True)
    assert np.array_equal(dense_flat.semantic, dense_tex.semantic)
    assert np.allclose(dense_flat.depth, dense_tex.depth, atol=1e-3)


def test_textured_frames_are_deterministic(renderers):
    first = renderers["textured"].render(_config("SmallOffice"))
    renderers["textured"].render(_config("Hallway"))
    again = Renderer(W, H, style="textured").render(_config("SmallOffice"))
    assert np.array_equal(first.rgb, renderers["textured"].render(_config("SmallOffice")).rgb)
    assert np.array_equal(first.rgb, again.rgb)


def test_floor_material_is_visible(renderers):
    config, renderer = _config("Home"), renderers["textured"]
    looks, floor = {}, None
    for material in ("wood", "tiles", "carpet", "concrete"):
        scene = config.replace(room=dataclasses.replace(config.room, floor_material=material))
        frame = renderer.draw(scene, renderer.build(scene), dense=True)
        looks[material], floor = frame.rgb.astype(np.int16), frame.semantic == 0  # class 0: the floor
    names = list(looks)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert np.abs(looks[a] - looks[b])[floor].mean() > 4, f"{a} and {b} floors look alike"


# ---------------------------------------------------------------- bad input
def test_unknown_floor_material_names_the_file_the_field_and_the_allowed_values(tmp_path: Path):
    data = yaml.safe_load(Path(get_spec("Home").path).read_text())
    data["room"]["floor_material"] = "marble"
    path = tmp_path / "marble.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(SpecError) as err:
        load_spec(path)
    message = str(err.value)
    assert str(path) in message and "room.floor_material" in message and "wood, carpet, tiles, concrete" in message


def test_unknown_recipe_material_names_the_file_the_field_and_the_allowed_values():
    entry = {"parts": [{"box": [0, 1, 0, 1, 0, 1], "color": "main"}], "materials": {"main": "marble"}}
    with pytest.raises(ValueError) as err:
        _recipe_materials(Path("assets/recipes.yaml"), "plinth", entry)
    message = str(err.value)
    assert "assets/recipes.yaml" in message and "materials.main" in message and "planks, tiles" in message
    with pytest.raises(ValueError, match="no part has this colour role"):
        _recipe_materials(Path("assets/recipes.yaml"), "plinth", {**entry, "materials": {"legs": "wood"}})


# ---------------------------------------------------------------- generate --style
def test_generate_records_the_style_and_labels_do_not_change(tmp_path: Path):
    flat, textured = tmp_path / "flat", tmp_path / "textured"
    generate(["Hallway"], 1, seed=3, out=flat, width=64, height=36, progress=False, style="flat")
    generate(["Hallway"], 1, seed=3, out=textured, width=64, height=36, progress=False)
    scene = Path("Rendered/Pepper/Scenes/Hallway_0.json")
    assert (flat / scene).read_bytes() == (textured / scene).read_bytes()  # features, scores, ratings, instances
    manifest = flat / "Rendered" / "manifest.json"
    assert json.loads(manifest.read_text())["style"] == "flat"
    assert json.loads((textured / "Rendered" / "manifest.json").read_text())["style"] == "textured"
    with pytest.raises(GenerateError, match="style='flat'"):
        generate(["Hallway"], 2, seed=3, out=flat, width=64, height=36, progress=False, style="textured")
    old = {k: v for k, v in json.loads(manifest.read_text()).items() if k != "style"}  # a manifest from before styles
    manifest.write_text(json.dumps(old))
    with pytest.raises(GenerateError, match="style='flat'"):
        generate(["Hallway"], 2, seed=3, out=flat, width=64, height=36, progress=False)
    generate(["Hallway"], 2, seed=3, out=flat, width=64, height=36, progress=False, style="flat")
    with pytest.raises(GenerateError, match="--style 'glossy'"):
        generate(["Hallway"], 1, seed=3, out=tmp_path / "x", width=64, height=36, progress=False, style="glossy")


def test_the_commands_refuse_an_unknown_style(tmp_path: Path):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    runner = CliRunner()
    for command in (["render", "--domain", "Home", "--n", "1", "--out", str(tmp_path / "r")],
                    ["generate", "--out", str(tmp_path / "g"), "--domains", "Home", "--per-domain", "1"]):
        result = runner.invoke(app, [*command, "--style", "glossy"])
        assert result.exit_code == 2 and "--style 'glossy'" in result.output and "textured, flat" in result.output
    assert not (tmp_path / "g").exists() and not (tmp_path / "r").exists()


def test_part_meshes_read_back_from_the_disk_cache_are_the_computed_ones(tmp_path, monkeypatch):
    """part_mesh keeps its arrays in the mesh cache: a process that reads them back gets the arrays trimesh and
    the crease normals give, byte for byte and of the same dtypes; a file that is not a whole array is computed
    again."""
    from edd_sim.scene import surfaces

    monkeypatch.setenv("EDD_SIM_CACHE", str(tmp_path))  # meshes built and stored here, not in the user's cache
    paths = sorted({part.mesh for item in scene_items(_config("Home", 1)) if item.box is None
                    for part in item.parts if part.material})
    assert paths and all(p.startswith(str(tmp_path)) for p in paths)
    surfaces.part_mesh.cache_clear()
    try:
        first = {p: surfaces.part_mesh(p) for p in paths}  # computed, and stored
        stored = sorted((tmp_path / "meshes" / "parts").glob("*.npy"))
        assert len(stored) == len(paths)
        surfaces.part_mesh.cache_clear()
        stored[0].write_bytes(stored[0].read_bytes()[:40])  # a torn file
        for p in paths:
            again, computed = surfaces.part_mesh(p), surfaces._part_mesh(p)
            for a, b, c in zip(again, computed, first[p]):
                assert a.dtype == b.dtype == c.dtype and a.tobytes() == b.tobytes() == c.tobytes()
                assert a.flags["C_CONTIGUOUS"]
    finally:
        surfaces.part_mesh.cache_clear()  # the other tests' meshes live in the user's cache


def test_mesh_paths_follow_the_cache_folder_within_a_process(tmp_path, monkeypatch):
    """The meshes this process built are remembered per cache folder: after ``EDD_SIM_CACHE`` changes, a scene's
    parts are files in the new folder, not paths into the old one (the other tests of the mesh cache rely on it:
    each gives a fresh folder and expects its meshes built there)."""
    paths = {}
    for name in ("first", "second"):
        monkeypatch.setenv("EDD_SIM_CACHE", str(tmp_path / name))
        paths[name] = {part.mesh for item in scene_items(_config("Home", 1)) if item.box is None
                       for part in item.parts}
        assert paths[name] and all(p.startswith(str(tmp_path / name)) and Path(p).exists() for p in paths[name])
    assert {Path(p).name for p in paths["first"]} == {Path(p).name for p in paths["second"]}


def test_plain_parts_from_the_built_arrays_look_as_the_imported_files(tmp_path, monkeypatch):
    """A render process hands SAPIEN the arrays of the meshes (kept in memory when it built them, beside the GLB
    for the others) instead of importing their GLB files: part_mesh gives the same arrays byte for byte, and the
    frames of fresh scenes are those of the files (the same masks and depth; colours within one level where a
    few pixels round differently). A GLB without its arrays file (an older cache's) is given one."""
    import trimesh

    from edd_sim.scene import assets, surfaces

    monkeypatch.setenv("EDD_SIM_CACHE", str(tmp_path))  # every mesh new: built in this process
    surfaces.part_mesh.cache_clear()
    try:
        configs = [sample_scene(get_spec(d), scene_seed(77, d, 0)) for d in ("Home", "MeetingRoom", "Hallway")]
        items = [item for c in configs for item in scene_items(c) if item.box is None]
        built = {p.mesh for item in items for p in item.parts}
        assert all(assets.built_mesh(p) is not None for p in built)
        for path in sorted(built)[:40]:
            a = surfaces._part_mesh(path)
            memory = assets.built_mesh(path)
            with monkeypatch.context() as patch:
                patch.setattr(assets, "_BUILT", assets.OrderedDict())  # another process: the arrays file
                disk = assets.built_mesh(path)
                assert all(x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in zip(memory, disk))
                patch.setattr(assets, "_BUILT", assets.OrderedDict())
                assets.arrays_file(path).unlink()  # a GLB alone, as an older cache holds it
                healed = assets.built_mesh(path)
                assert assets.arrays_file(path).is_file()
                assert all(x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in zip(memory, healed))
                patch.setattr(surfaces, "_glb_mesh", lambda p: trimesh.load(p, force="mesh", process=False))
                b = surfaces._part_mesh(path)  # the GLB parsed, as before its arrays were kept
                patch.setattr(assets, "built_mesh", lambda p: None)
                assert surfaces.plain_mesh.__wrapped__(path) is None  # no arrays: SAPIEN imports the file
            assert all(x.dtype == y.dtype and x.tobytes() == y.tobytes() for x, y in zip(a, b))
        renderer = Renderer(W, H, style="textured")
        arrays = [renderer.draw(c, renderer.build(c), dense=True) for c in configs]
        with monkeypatch.context() as patch:
            patch.setattr(surfaces, "plain_mesh", lambda path: None)  # every plain part imported from its file
            files = [renderer.draw(c, renderer.build(c), dense=True) for c in configs]
    finally:
        surfaces.part_mesh.cache_clear()
    for a, f in zip(arrays, files):
        assert np.array_equal(a.instances, f.instances) and np.array_equal(a.semantic, f.semantic)
        assert np.allclose(a.depth, f.depth, atol=1e-4)
        diff = np.abs(a.rgb.astype(int) - f.rgb.astype(int))
        assert diff.max() <= 1 and (diff > 0).mean() < 1e-3, (diff.max(), (diff > 0).mean())


def test_an_empty_plain_part_is_imported_from_its_file_and_renders(tmp_path, monkeypatch):
    """NAO's robot has no parts of its "dark" colour: an empty mesh, which SAPIEN takes only from its file."""
    from edd_sim.scene import assets, surfaces

    monkeypatch.setenv("EDD_SIM_CACHE", str(tmp_path))
    meshes = assets._cached_parts(("robot", assets.MODEL_VERSION, "nao", 0.58), lambda: assets.ROBOT_MODELS["nao"](0.58))
    assert len(assets.built_mesh(meshes["dark"])[1]) == 0 and surfaces.plain_mesh(meshes["dark"]) is None
    assert surfaces.plain_mesh(meshes["white"]) is not None
    config = _config("Home")
    robot = next(i for i, a in enumerate(config.agents) if a.kind == "robot")
    config = dataclasses.replace(config, agents=tuple(dataclasses.replace(a, model="nao") if i == robot else a
                                                     for i, a in enumerate(config.agents)))
    frame = Renderer(W, H, style="textured").render(config)
    assert frame.rgb.std() > 0

