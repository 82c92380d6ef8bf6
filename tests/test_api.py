"""The public API: the names ``edd_sim`` exports, imported lazily, each documented parameter by parameter."""

from __future__ import annotations

import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest

import edd_sim

ROOT = Path(__file__).resolve().parent.parent
API = ["get_spec", "sample_scene", "render", "generate", "load_dataset", "export", "decode_masks", "EddDataset",
       "avalanche_benchmark", "RunConfig", "run_experiment", "stress", "probe_run", "record_run", "register_envs",
       "ray_session", "EddSimError", "__version__"]


def test_the_api_is_this_list():
    assert edd_sim.__all__ == API


def test_import_is_quick_and_loads_neither_torch_nor_sapien():
    code = ("import sys, time; t = time.perf_counter(); import edd_sim; dt = time.perf_counter() - t; "
            "import json; print(json.dumps({'seconds': dt, 'all': edd_sim.__all__, "
            "'heavy': sorted(m for m in ('torch', 'sapien', 'mani_skill', 'rerun', 'cv2', 'pandas') if m in sys.modules)}))")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    found = json.loads(result.stdout)
    assert found["heavy"] == []
    assert found["all"] == API
    assert found["seconds"] < 1.0


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        edd_sim.nope  # noqa: B018
    assert not hasattr(edd_sim, "_API_missing")


@pytest.mark.parametrize("name", [n for n in API if n != "__version__"])
def test_each_name_resolves_and_documents_every_parameter(name):
    value = getattr(edd_sim, name)
    assert value is getattr(edd_sim, name)
    doc = inspect.getdoc(value)
    assert doc and len(doc.splitlines()[0]) > 10, f"{name}: no docstring"
    if inspect.isclass(value) and hasattr(value, "__dataclass_fields__"):
        section, params = "Attributes:", list(value.__dataclass_fields__)
    elif inspect.isclass(value):
        return
    else:
        section, params = "Args:", [p for p in inspect.signature(value).parameters]
    if not params:
        return
    assert section in doc, f"{name}: no {section} section"
    documented = {line.strip().split(":")[0] for line in doc.split(section, 1)[1].splitlines()
                  if line.startswith("    ") and not line.startswith("        ") and ":" in line}
    missing = [p for p in params if p not in documented]
    assert not missing, f"{name}: parameters not documented: {missing}"


def test_every_user_error_class_derives_from_eddsimerror():
    import ast

    bad = []
    for package in ("edd_sim", "learners", "viz"):
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                    bases = {b.id if isinstance(b, ast.Name) else b.attr for b in node.bases
                             if isinstance(b, (ast.Name, ast.Attribute))}
                    builtin = bases & {"ValueError", "RuntimeError", "Exception", "TypeError", "KeyError"}
                    if builtin and not bases - builtin and node.name != "EddSimError":
                        bad.append(f"{path.relative_to(ROOT)}: {node.name}({', '.join(sorted(bases))})")
    assert not bad, "error classes not derived from EddSimError:\n" + "\n".join(bad)


def test_one_wording_for_an_unknown_name():
    from edd_sim.errors import unknown
    from edd_sim.views.decomposition import DecompositionError, STRATEGIES

    assert unknown("method", "x", allowed=["er", "ft"]) == "unknown method 'x'; allowed: er, ft"
    assert unknown("domain", "Y", allowed=("Home",),
                   hint="or a spec file") == "unknown domain 'Y'; allowed: Home (or a spec file)"
    with pytest.raises(edd_sim.EddSimError, match=r"^unknown decomposition strategy 'x'; allowed: bbox, ") as err:
        STRATEGIES.get("x")
    assert isinstance(err.value, DecompositionError)


def test_every_registry_has_one_shape():
    """Methods, strategies, sources, corruptions and robots are each a Registry: register, get, names, and
    an unknown name in the one wording, raised as the registry's own error."""
    from learners.methods import METHODS, MethodError

    from edd_sim.registry import Registry
    from edd_sim.scene.assets import ROBOT_MODELS
    from edd_sim.segmentation import CORRUPTIONS, SOURCES
    from edd_sim.views.decomposition import STRATEGIES

    for registry, first, error in ((METHODS, "er", MethodError), (STRATEGIES, "bbox", edd_sim.EddSimError),
                                   (SOURCES, "gt", edd_sim.EddSimError), (CORRUPTIONS, "missed", edd_sim.EddSimError),
                                   (ROBOT_MODELS, "pepper", edd_sim.EddSimError)):
        assert isinstance(registry, Registry)
        names = registry.names()
        assert first in names and list(registry) == names and registry.get(first) is registry[first]
        with pytest.raises(error, match=rf"^unknown {registry.what} 'nope'; allowed: {', '.join(names)}"):
            registry.get("nope")


def test_a_registry_registers_in_both_forms_and_lists_first_names_first():
    from edd_sim.registry import Registry

    loaded = []
    reg = Registry("widget", first=("b", "a"), load=lambda: loaded.append(reg.register("a", 1)))

    @reg.register("z")
    def z():
        return "z"

    reg.register("b", 2)
    assert reg.names() == ["b", "a", "z"] and loaded == [1] and reg.get("z") is z and "c" not in reg
    reg.names()
    assert loaded == [1]  # the loader runs once
    with pytest.raises(edd_sim.EddSimError, match=r"^unknown widget 'c'; allowed: b, a, z$"):
        reg.get("c")
