"""The documentation: the site builds strictly (no broken link, no missing page), and every command and
Python example in README.md and docs/ refers to what exists: each ``edd-sim`` line names a command and only
its options, each Python block parses and its imports of the project resolve. Blocks that are run end to end
are in the tests of what they show (``tests/test_user_specs.py`` runs the README's own-domain recipe)."""

from __future__ import annotations

import ast
import importlib
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import click
import pytest
import typer

from edd_sim.cli import app

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.M | re.S)


def blocks(language: str):
    for page in PAGES:
        for match in FENCE.finditer(page.read_text()):
            if match.group(1) == language:
                yield page, match.group(2)


def commands():
    """Every ``edd-sim ...`` command line of the bash blocks (continuation lines joined, comments cut)."""
    for page, text in blocks("bash"):
        for line in text.replace("\\\n", " ").splitlines():
            line = line.split(" #")[0].strip()
            try:
                words = shlex.split(line) if line else []
            except ValueError:  # a quote that the shell's comment cut in half: not a command line
                words = line.split()
            for i, word in enumerate(words):
                if word.endswith("edd-sim") and not word.startswith("-"):
                    yield page, words[i + 1:]
                    break


def test_the_site_builds_strictly(tmp_path):
    mkdocs = Path(sys.executable).parent / "mkdocs"
    if not mkdocs.exists():
        pytest.skip("mkdocs is not installed (the [docs] extra; scripts/setup.sh installs it)")
    result = subprocess.run([str(mkdocs), "build", "--strict", "-q", "-d", str(tmp_path / "site")], cwd=ROOT,
                            capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "architecture" / "index.html").exists()
    listed = set(re.findall(r"\b([\w-]+\.md)\b", (ROOT / "mkdocs.yml").read_text()))
    missing = sorted(p.name for p in (ROOT / "docs").glob("*.md") if p.name not in listed)
    assert not missing, f"pages not in mkdocs.yml's nav: {missing}"


def test_every_documented_command_and_option_exists():
    group = typer.main.get_command(app)
    global_options = {o for p in group.params for o in p.opts}
    bad = []
    for page, words in commands():
        words = [w for w in words]
        while words and words[0] in global_options:  # edd-sim --specs DIR <command>
            words = words[2:]
        if not words or words[0] in ("--help",):
            continue
        name = words[0]
        command = group.commands.get(name)
        if command is None:
            bad.append(f"{page.name}: `edd-sim {' '.join(words)}`: no command {name!r}")
            continue
        options = {o for p in command.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}
        for word in words[1:]:
            option = word.split("=")[0]
            if option.startswith("--") and option not in options:
                bad.append(f"{page.name}: `edd-sim {name}`: no option {option}")
    assert not bad, "\n".join(bad)


def _resolves(module: str, names: list[str]) -> list[str]:
    try:
        imported = importlib.import_module(module)
    except ImportError as exc:
        return [f"import {module}: {exc}"]
    return [f"{module}.{n}" for n in names if n != "*" and not hasattr(imported, n)
            and importlib.util.find_spec(f"{module}.{n}") is None]


def test_every_python_example_parses_and_its_project_imports_resolve():
    bad = []
    for page, text in blocks("python"):
        try:
            tree = ast.parse(text)
        except SyntaxError as exc:
            bad.append(f"{page.name}: a Python block does not parse: {exc}")
            continue
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in (
                    "edd_sim", "learners", "viz"):
                bad += [f"{page.name}: {b}" for b in _resolves(node.module, [a.name for a in node.names])]
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] in ("edd_sim", "learners", "viz"):
                        bad += [f"{page.name}: {b}" for b in _resolves(alias.name, [])]
    assert not bad, "\n".join(bad)
