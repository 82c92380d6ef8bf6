"""A user's own domain specs: a spec file given to ``--domains`` (or a folder via ``--specs``/``EDD_SIM_SCENES``)
works like a shipped one in generate, render, sequence, pretrain and sweeps; the dataset records the spec it was
made from and refuses to resume after the spec's fields changed."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import yaml
from typer.testing import CliRunner

from edd_sim.cli import app

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import cli_error  # noqa: E402
from edd_sim.scene.spec import get_spec

runner = CliRunner()


def _crowded(folder: Path, domain: str = "Crowded") -> Path:
    """The README's recipe: a copy of a shipped spec with another id and more people."""
    data = yaml.safe_load(Path(get_spec("SmallOffice").path).read_text())
    data["domain"] = domain
    data["description"] = "a small office with a crowd"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "crowded.yaml"
    path.write_text("# my domain\n" + yaml.safe_dump(data, sort_keys=False))
    return path


def _ok(args) -> str:
    res = runner.invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output + repr(res.exception)
    return res.output


def _error(args) -> str:
    return cli_error(runner, app, args)


def test_generate_takes_a_spec_file_and_records_it(tmp_path):
    spec = _crowded(tmp_path / "my")
    out = tmp_path / "data"
    _ok(["generate", "--out", out, "--domains", f"Home,{spec}", "--per-domain", "1", "--size", "64x36"])
    folder = out / "Rendered" / "Pepper"
    assert (folder / "Images" / "Crowded_0.png").exists() and (folder / "Annotations" / "Crowded.csv").exists()
    manifest = json.loads((out / "Rendered" / "manifest.json").read_text())
    assert manifest["specs"]["Crowded"]["file"] == str(spec.resolve())
    assert manifest["specs"]["Crowded"]["fields"]["description"] == "a small office with a crowd"
    assert manifest["specs"]["Home"]["sha256"] and manifest["domains"] == {"Home": 1, "Crowded": 1}

    # a comment changes the file but not the scenes: the same command resumes (adds one image)
    spec.write_text(spec.read_text().replace("# my domain", "# my domain, commented"))
    _ok(["generate", "--out", out, "--domains", f"Home,{spec}", "--per-domain", "2", "--size", "64x36"])
    assert (folder / "Images" / "Crowded_1.png").exists()
    # an edited field is refused, naming the field, before anything is written
    data = yaml.safe_load(spec.read_text())
    data["population"]["adults"] = [9, 9]
    spec.write_text(yaml.safe_dump(data, sort_keys=False))
    line = _error(["generate", "--out", out, "--domains", str(spec), "--per-domain", "3", "--size", "64x36"])
    assert "the spec of Crowded changed" in line and "population.adults" in line
    assert not (folder / "Images" / "Crowded_2.png").exists()


def test_specs_folder_lists_user_domains_and_render_takes_them(tmp_path):
    _crowded(tmp_path / "my")
    listing = _ok(["--specs", tmp_path / "my", "domains"])
    assert any(line.startswith("Crowded") and " user " in line for line in listing.splitlines())
    assert any(line.startswith("Home") and " shipped " in line for line in listing.splitlines())
    _ok(["--specs", tmp_path / "my", "render", "--domain", "Crowded", "--n", "1", "--out", tmp_path / "r",
         "--size", "64x36"])
    assert (tmp_path / "r" / "rgb" / "Crowded_0.png").exists()


def test_environment_variable_adds_a_folder(tmp_path, monkeypatch):
    _crowded(tmp_path / "my")
    monkeypatch.setenv("EDD_SIM_SCENES", str(tmp_path / "my"))
    get_spec.cache_clear()
    assert get_spec("Crowded").domain == "Crowded" and get_spec("Home").domain == "Home"


def test_bad_spec_paths_get_one_line(tmp_path):
    assert "--domains my/absent.yaml: no such spec file" in _error(
        ["generate", "--out", tmp_path / "d", "--domains", "my/absent.yaml"])
    assert "--specs" in _error(["--specs", tmp_path / "nowhere", "domains"])
    spec = _crowded(tmp_path / "my", domain="Home")  # a copy that keeps the shipped id
    line = _error(["generate", "--out", tmp_path / "d", "--domains", str(spec)])
    assert "'Home' is already declared by" in line and "another domain id" in line
    bad = tmp_path / "bad.yaml"
    bad.write_text("domain: Bad\nroom: {width: [2, 3]}\n")
    assert str(bad) in _error(["render", "--domain", bad, "--out", tmp_path / "r"])
    assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()


def test_sequence_and_sweep_take_spec_files(tmp_path):
    from learners.sweep_spec import load_sweep

    spec = _crowded(tmp_path / "my")
    out = _ok(["sequence", "--out", tmp_path / "seq", "--domains", f"{spec},Home", "--per-domain", "1",
               "--size", "64x36"])
    assert "Crowded -> Home" in out and (tmp_path / "seq" / "Rendered" / "Pepper" / "Images" / "Crowded_0.png").exists()
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text(yaml.safe_dump({"data": {"generate": {"domains": "my/crowded.yaml,Home", "per_domain": 6}},
                                     "fixed": {"epochs": 1}, "grid": {"arch": ["single"]}}))
    assert load_sweep(sweep).generate["domains"] == ["Crowded", "Home"]


def test_workers_get_the_spec_as_data_and_nothing_is_left_behind(tmp_path):
    """Spawned workers render a spec file's scenes (no environment variable names the file: each job carries
    its DomainSpec); a job renders from its spec where the id is unknown; the command's spec search ends with
    the command."""
    import os
    import pickle

    from edd_sim.data.scene_jobs import Job, scene_files
    from edd_sim.scene.spec import SpecSearch, load_spec, spec_files, using_specs

    spec = _crowded(tmp_path / "my")
    out = tmp_path / "data"
    _ok(["generate", "--out", out, "--domains", str(spec), "--per-domain", "2", "--size", "64x36", "--workers", "2"])
    assert sorted(p.name for p in (out / "Rendered" / "Pepper" / "Images").iterdir()) == ["Crowded_0.png",
                                                                                         "Crowded_1.png"]
    _ok(["--specs", tmp_path / "my", "domains"])
    assert "Crowded" not in spec_files()
    assert not {"EDD_SIM_SCENES", "EDD_SIM_SPEC_FILES"} & set(os.environ)
    parsed = load_spec(spec)
    assert pickle.loads(pickle.dumps(parsed)) == parsed
    job = Job("Crowded", 0, 0, str(tmp_path / "job"), "Pepper", 64, 36, spec=parsed)
    with using_specs(SpecSearch()):
        assert "Crowded" not in spec_files()
        sidecar = json.loads(scene_files(pickle.loads(pickle.dumps(job)))["scene"])
    assert sidecar == json.loads((out / "Rendered" / "Pepper" / "Scenes" / "Crowded_0.json").read_text())


def test_get_spec_follows_the_folders_it_is_looked_up_in(tmp_path, monkeypatch):
    """The cached spec of an id is the one of the folders searched now, not of an earlier look-up."""
    for name, adults in (("a", [1, 1]), ("b", [7, 7])):
        path = _crowded(tmp_path / name)
        data = yaml.safe_load(path.read_text())
        data["population"]["adults"] = adults
        path.write_text(yaml.safe_dump(data))
    monkeypatch.setenv("EDD_SIM_SCENES", str(tmp_path / "a"))
    assert get_spec("Crowded").population.adults == (1, 1)
    monkeypatch.setenv("EDD_SIM_SCENES", str(tmp_path / "b"))
    assert get_spec("Crowded").population.adults == (7, 7)
