"""The package's shape stays as docs/architecture.md draws it: one package per pipeline stage, imports only
downward in the stage order, and no import cycle between modules (imports inside functions included).
Read from the source with ``ast``; nothing is imported."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("edd_sim", "learners", "viz")
# Lowest first. A module may import its own stage and the stages before it, never one after it.
STAGES = ("foundation", "scene", "labels", "data", "views", "plots", "learners", "viz", "segmentation|probe", "sim",
          "entry")
FOUNDATION = {"edd_sim", "edd_sim.constants", "edd_sim.errors", "edd_sim.io", "edd_sim.resources", "edd_sim.guard",
              "edd_sim.results"}
PLOTS = {"viz.plots", "viz.contact_sheet", "viz.charts"}  # static pictures of plain data (no run reading)
ENTRY = {"edd_sim.cli", "edd_sim.demo", "edd_sim.demo_results", "edd_sim.doctor", "edd_sim.quicklook",
         "edd_sim.segmentation.cli", "learners.cli", "viz.cli", "viz.screenshot"}


def modules() -> dict[str, Path]:
    found = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            found[".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")] = path
    return found


def imports(name: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The project's modules that ``name`` imports anywhere in its source (top level or inside functions)."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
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
