"""The package's shape stays as docs/architecture.md draws it: one package per pipeline stage, imports only
downward in the stage order, no import cycle between modules (imports inside functions included), no module
using another module's private (``_name``) names, and no import hidden from this reading (``importlib``,
a module ``__getattr__``) outside the few places listed here. Read from the source with ``ast``; nothing is
imported."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("edd_sim", "learners", "viz")
# Lowest first. A module may import its own stage and the stages before it, never one after it.
STAGES = ("foundation", "scene", "labels", "data", "views", "plots", "learners", "viz", "segmentation|probe", "sim",
          "entry")
FOUNDATION = {"edd_sim", "edd_sim.constants", "edd_sim.devices", "edd_sim.errors", "edd_sim.io", "edd_sim.registry",
              "edd_sim.resources", "edd_sim.guard", "edd_sim.results"}
PLOTS = {"viz.plots", "viz.contact_sheet", "viz.charts"}  # static pictures of plain data (no run reading)
ENTRY = {"edd_sim.cli", "edd_sim.demo", "edd_sim.demo_results", "edd_sim.doctor", "edd_sim.quicklook",
         "edd_sim.segmentation.cli", "learners.cli", "viz.cli", "viz.screenshot"}


def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            found[".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")] = path
    return found


# Modules that import by a computed name, each for a reason of its own; no other module may.
DYNAMIC_IMPORTS = {
    "edd_sim": "the public API: each name imported on first use (its __getattr__), so `import edd_sim` stays quick",
    "edd_sim.doctor": "imports the optional third-party packages it reports on, by name",
    "edd_sim.data.export": "imports the optional third-party writer package that an --format needs, by name",
    "learners.methods": "the method registry loads its built-in method modules by name",
}


def from_base(name: str, path: Path, node: ast.ImportFrom) -> str:
    """The absolute module that ``from <module> import ...`` in module ``name`` reads from."""
    if not node.level:
        return node.module or ""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    parts = package.split(".")
    return ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))


def private(attr: str) -> bool:
    return attr.startswith("_") and not attr.startswith("__")


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project's modules that ``name`` imports anywhere in its source (top level or inside functions)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = from_base(name, path, node)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base for a in node.names]
        for target in targets:
            while target not in known and "." in target:
                target = target.rsplit(".", 1)[0]
            if target in known and target != name:
                found.add(target)
    return found


def stage(name: str) -> str:
    if name in ENTRY:
        return "entry"
    if name in FOUNDATION:
        return "foundation"
    if name in PLOTS:
        return "plots"
    parts = name.split(".")
    if parts[0] in ("learners", "viz"):
        return parts[0]
    return parts[1]


def rank(name: str) -> int:
    return next(i for i, s in enumerate(STAGES) if stage(name) in s.split("|"))


def graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def test_every_module_belongs_to_a_stage():
    unknown = [m for m in graph() if not any(stage(m) in s.split("|") for s in STAGES)]
    assert not unknown, f"modules outside the stage packages: {unknown}"


def test_imports_run_only_downward():
    upward = [f"{a} ({stage(a)}) imports {b} ({stage(b)})" for a, deps in graph().items() for b in deps
              if rank(b) > rank(a) and b != "edd_sim"]
    assert not upward, "\n".join(upward)


def test_there_is_no_import_cycle():
    edges, cycles = graph(), []
    state: dict[str, int] = {}  # 1 on the path, 2 done

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(edges[node]):
            if nxt == "edd_sim":  # the package's own __init__ (its version) imports nothing of the project
                continue
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(path[path.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [node])
    assert not cycles, "\n".join(cycles)


def test_no_module_passes_about_600_lines():
    long = {name: n for name, path in modules().items() if (n := len(path.read_text().splitlines())) > 650}
    assert not long, long


def private_uses(name: str, path: Path, known: dict[str, Path]) -> list[str]:
    """Where module ``name`` reaches another project module's private names: ``from m import _x``, and
    ``m._x`` on a name bound to a project module (``import a.b as m``, ``from a import b as m``)."""
    tree, found, bound = ast.parse(path.read_text()), [], {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.asname and a.name in known and a.name != name:
                    bound[a.asname] = a.name
        elif isinstance(node, ast.ImportFrom):
            base = from_base(name, path, node)
            for a in node.names:
                if f"{base}.{a.name}" in known and f"{base}.{a.name}" != name:
                    bound[a.asname or a.name] = f"{base}.{a.name}"
                elif base in known and base != name and private(a.name):
                    found.append(f"{name}:{node.lineno} imports {a.name} from {base}")
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in bound \
                and private(node.attr):
            found.append(f"{name}:{node.lineno} uses {bound[node.value.id]}.{node.attr}")
    return found


def test_no_module_uses_another_modules_private_names():
    known = modules()
    found = [use for name, path in known.items() for use in private_uses(name, path, known)]
    assert not found, "promote what is shared to a public name:\n" + "\n".join(found)


def hidden_imports(name: str, path: Path) -> list[str]:
    """``importlib.import_module``/``__import__`` calls and a module-level ``__getattr__`` in module ``name``."""
    tree, found = ast.parse(path.read_text()), []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else ""
            if called in ("import_module", "__import__"):
                found.append(f"{name}:{node.lineno} calls {called}")
    found += [f"{name}:{node.lineno} defines a module __getattr__" for node in tree.body
              if isinstance(node, ast.FunctionDef) and node.name == "__getattr__"]
    return found


def test_no_import_is_hidden_from_the_import_graph():
    found = [hit for name, path in modules().items() if name not in DYNAMIC_IMPORTS for hit in hidden_imports(name, path)]
    assert not found, "import the module by its name (or add it to DYNAMIC_IMPORTS with its reason):\n" + \
        "\n".join(found)


def test_the_checks_can_fail(tmp_path):
    """The two checks above find what they are meant to find (in modules written here)."""
    known = {"edd_sim.a": tmp_path / "a.py", "edd_sim.b": tmp_path / "b.py", "edd_sim": tmp_path / "__init__.py"}
    known["edd_sim.a"].write_text("from edd_sim.b import _secret\nimport edd_sim.b as B\nB._other()\n"
                                  "from . import b\nb._third\nfrom edd_sim.b import public as _alias\n")
    known["edd_sim.b"].write_text("import importlib\nimportlib.import_module('edd_sim.a')\n"
                                  "def __getattr__(name):\n    return name\n")
    uses = private_uses("edd_sim.a", known["edd_sim.a"], known)
    assert sorted(u.split(" ", 1)[1] for u in uses) == ["imports _secret from edd_sim.b", "uses edd_sim.b._other",
                                                  "uses edd_sim.b._third"], uses
    assert len(hidden_imports("edd_sim.b", known["edd_sim.b"])) == 2


MAX_FUNCTION_LINES = 80
MAX_POSITIONAL = 2  # in a public function of four or more parameters; the rest are keyword-only


def functions(path: Path):
    """(qualified name, node, whether it is API-shaped) of every function of ``path``, methods and nested
    functions included; API-shaped: a module-level function or a method of a module-level class."""
    def walk(node, prefix, top):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = f"{prefix}{child.name}"
                if not isinstance(child, ast.ClassDef):
                    yield name, child, top
                yield from walk(child, name + ".", isinstance(child, ast.ClassDef) and top and not prefix)
    yield from walk(ast.parse(path.read_text()), "", True)


def signature_problems(name: str, path: Path) -> list[str]:
    """Functions of module ``name`` over MAX_FUNCTION_LINES lines, and public module-level functions or
    methods of four or more parameters that take more than MAX_POSITIONAL of them positionally."""
    found = []
    for qualified, fn, api in functions(path):
        lines = fn.end_lineno - fn.lineno + 1
        if lines > MAX_FUNCTION_LINES:
            found.append(f"{name}.{qualified}: {lines} lines")
        if not api or any(p.startswith("_") for p in qualified.split(".")):
            continue
        args = fn.args
        positional = [a.arg for a in args.posonlyargs + args.args]
        if positional[:1] in (["self"], ["cls"]):
            positional = positional[1:]
        if args.vararg is None and len(positional) + len(args.kwonlyargs) >= 4 and len(positional) > MAX_POSITIONAL:
            found.append(f"{name}.{qualified}: {len(positional)} positional parameters")
    return found


def test_functions_are_short_and_take_their_options_by_keyword():
    found = [hit for name, path in modules().items() for hit in signature_problems(name, path)]
    assert not found, "\n".join(found)


def test_the_signature_check_can_fail(tmp_path):
    path = tmp_path / "m.py"
    path.write_text("def f(a, b, c, d=1):\n    pass\n\n\ndef g(a, b, *, c, d=1):\n    pass\n\n\n"
                    "class K:\n    def m(self, a, b, c, d):\n        pass\n\n\ndef _private(a, b, c, d):\n    pass\n\n\n"
                    "def outer(a, b, c, d):\n    def nested(a, b, c, d):\n        pass\n\n\n"
                    "def long():\n" + "    x = 1\n" * 80)
    assert signature_problems("m", path) == ["m.f: 4 positional parameters", "m.K.m: 4 positional parameters",
                                             "m.outer: 4 positional parameters", "m.long: 81 lines"]
