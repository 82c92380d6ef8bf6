"""Results files: the figures a command produced, with where and from what code they came.

A results file is one JSON object written by the command that measured it::

    {"name": "demo", "command": "edd-sim demo --out out/demo", "commit": "4257d5d…", "dirty": false,
     "date": "2026-12-24T06:10:00+00:00",
     "machine": {"cpu": "AMD EPYC 7B13", "cores": 2, "memory_gib": 23.5, "gpu": null},
     "load": {"before": 0.12, "after": 1.83},
     "code": {"paths": ["edd_sim", "learners"], "digest": "…"},
     "refresh": "edd-sim demo --out out/demo && python scripts/figures.py record demo out/demo/results.json",
     "tables": {"results": {"columns": ["run", "RMSE"], "rows": [["edd-cl", "0.78 (0.00)"]]}},
     "values": {"gap.edd-cl": "0.48"}}

Tables and values hold formatted strings: the producer decides how a figure is written, so rendering it is
a lookup. The docs never retype a figure; they hold marked blocks that :func:`render_page` fills from the
files under ``docs/results/`` (``scripts/figures.py render``; ``tests/test_figures.py`` fails when a page's
block differs from what its file renders)::

    <!-- figure demo:results -->            a table, with its provenance line under it
    ...
    <!-- /figure -->
    EDD closes <!-- value demo:gap.edd-cl -->0.48<!-- /value --> of the gap.

``code.digest`` is a digest of the files under ``code.paths`` when the figure was measured; a figure whose
code has changed since is *stale* (:func:`stale`): the documentation site marks it as from an older version
and ``make figures`` lists it with the command that refreshes it.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import subprocess
import sys
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from edd_sim.errors import EddSimError
from edd_sim.io import write_json

ROOT = Path(__file__).resolve().parent.parent  # a source checkout: where docs/results/ lives
RESULTS_DIR = ROOT / "docs" / "results"
CODE_SUFFIXES = (".py", ".yaml", ".yml", ".json", ".csv")
REQUIRED = ("name", "command", "commit", "date", "machine", "load", "code", "refresh")


class ResultsError(EddSimError):
    """A results file or a marked block that cannot be read or rendered."""


# ---- provenance --------------------------------------------------------------------------------


def pages() -> list[Path]:
    """The pages that show figures: the README and every page of the documentation site."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def machine() -> dict[str, Any]:
    """This machine: CPU model, cores, memory, GPU (``None`` where torch is absent or sees none)."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    memory = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                memory = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    gpu = None
    if "torch" in sys.modules:  # never import torch only to say there is no GPU
        torch = sys.modules["torch"]
        if torch.cuda.is_available():
            gpu = torch.cuda.get_device_name(0)
    return {"cpu": cpu, "cores": os.cpu_count() or 1, "memory_gib": memory, "gpu": gpu}


def machine_text(m: Mapping[str, Any]) -> str:
    memory = f", {m['memory_gib']:.0f} GiB" if m.get("memory_gib") else ""
    return f"{m['cpu']}, {m['cores']} cores{memory}, {'GPU ' + m['gpu'] if m.get('gpu') else 'no GPU'}"


def load() -> float:
    return round(os.getloadavg()[0], 2)


def _git(*args: str) -> str:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return ""


def commit(paths: Sequence[str] = ()) -> tuple[str, bool]:
    """The checkout's commit and whether its tracked files under ``paths`` (all, without any) differ from it
    (``("", False)`` outside git)."""
    head = _git("rev-parse", "HEAD")
    return head, bool(head and _git("status", "--porcelain", "--untracked-files=no", "--", *paths))


def code_files(paths: Iterable[str]) -> list[Path]:
    files = []
    for rel in paths:
        path = ROOT / rel
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files += [p for p in path.rglob("*") if p.is_file() and p.suffix in CODE_SUFFIXES
                      and "__pycache__" not in p.parts and ".tmp" not in p.parts]
        else:
            raise ResultsError(f"code path {rel!r}: no such file or folder under {ROOT}")
    return sorted(set(files))


def code_digest(paths: Iterable[str]) -> str:
    """SHA-256 over the relative names and contents of the code files under ``paths``."""
    h = hashlib.sha256()
    for path in code_files(paths):
        h.update(path.relative_to(ROOT).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def loaded_code() -> list[str]:
    """The checkout's files of every module this process has imported (what a benchmark's figure depends on)."""
    found = []
    for module in list(sys.modules.values()):
        file = getattr(module, "__file__", None)
        if not (file and Path(file).is_absolute()):  # namespace packages, extension modules' relative names
            continue
        path = Path(file).resolve()
        if path.is_file() and path.is_relative_to(ROOT) and ".venv" not in path.relative_to(ROOT).parts:
            found.append(path.relative_to(ROOT).as_posix())
    return sorted(set(found))


def command_line(argv: Sequence[str] | None = None) -> str:
    """The command as a user would type it (``edd-sim ...`` for the console script)."""
    argv = list(sys.argv if argv is None else argv)
    if argv and Path(argv[0]).name == "edd-sim":
        argv[0] = "edd-sim"
    elif argv and argv[0].endswith(".py"):
        argv[0] = Path(argv[0]).resolve().relative_to(ROOT).as_posix() if Path(argv[0]).resolve().is_relative_to(ROOT) \
            else argv[0]
        argv.insert(0, "python")
    return " ".join(argv)


@dataclass
class Recorder:
    """Take the load when the work starts; :meth:`write` the figures with the provenance when it ends."""

    name: str
    code: tuple[str, ...]
    command: str
    refresh: str
    load_before: float

    def record(self, tables: Mapping[str, Mapping[str, Any]] | None = None,
               values: Mapping[str, str] | None = None, **extra: Any) -> dict[str, Any]:
        head, dirty = commit(self.code)
        data = {"name": self.name, "command": self.command, "commit": head, "dirty": dirty,
                "date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "machine": machine(),
                "load": {"before": self.load_before, "after": load()},
                "code": {"paths": list(self.code), "digest": code_digest(self.code)},
                "refresh": self.refresh, "tables": dict(tables or {}), "values": dict(values or {}), **extra}
        validate(data, self.name)
        return data

    def write(self, path: Path | str, tables=None, values=None, **extra: Any) -> Path:
        return write_json(path, self.record(tables, values, **extra))


def start(name: str, *, code: Sequence[str], refresh: str = "", command: str | None = None) -> Recorder:
    """A :class:`Recorder` for results ``name`` made by the code under ``code`` (paths from the checkout)."""
    command = command or command_line()
    return Recorder(name, tuple(code), command, refresh or command, load())


def table(columns: Sequence[str], rows: Iterable[Sequence[Any]], note: str = "") -> dict[str, Any]:
    rows = [[str(c) for c in row] for row in rows]
    bad = [r for r in rows if len(r) != len(columns)]
    if bad:
        raise ResultsError(f"table rows of {len(bad[0])} cells under {len(columns)} columns: {bad[0]}")
    return {"columns": list(columns), "rows": rows, **({"note": note} if note else {})}


# ---- reading ------------------------------------------------------------------------------------


def validate(data: Mapping[str, Any], where: str) -> None:
    missing = [k for k in REQUIRED if k not in data]
    if missing:
        raise ResultsError(f"{where}: results file lacks {', '.join(missing)}")
    for name, t in data.get("tables", {}).items():
        if not isinstance(t, Mapping) or not {"columns", "rows"} <= set(t):
            raise ResultsError(f"{where}: table {name!r} needs 'columns' and 'rows'")


def path_of(name: str, results_dir: Path | None = None) -> Path:
    return (results_dir or RESULTS_DIR) / f"{name}.json"


def read(name: str, results_dir: Path | None = None) -> dict[str, Any]:
    path = path_of(name, results_dir)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ResultsError(f"{path}: no such results file (a page names results {name!r})") from None
    except json.JSONDecodeError as e:
        raise ResultsError(f"{path}: not JSON ({e})") from None
    validate(data, str(path))
    return data


def names(results_dir: Path | None = None) -> list[str]:
    results_dir = results_dir or RESULTS_DIR
    return sorted(p.relative_to(results_dir).with_suffix("").as_posix() for p in results_dir.rglob("*.json"))


def stale(data: Mapping[str, Any]) -> bool:
    """Whether the code the figures came from has changed since they were measured."""
    try:
        return code_digest(data["code"]["paths"]) != data["code"]["digest"]
    except ResultsError:
        return True  # a code path that is gone: the code has certainly changed


# ---- rendering ----------------------------------------------------------------------------------

BLOCK = re.compile(r"<!-- figure (?P<ref>[\w./*-]+:[\w.-]+) -->\n(?P<body>.*?)<!-- /figure -->", re.S)
VALUE = re.compile(r"<!-- value (?P<ref>[\w./-]+:[\w.-]+) -->(?P<body>.*?)<!-- /value -->")


def provenance(data: Mapping[str, Any]) -> str:
    head = data["commit"][:7] + ("+changes to its code" if data.get("dirty") else "") if data["commit"] else "no git"
    return (f"*`docs/results/{data['name']}.json`: `{data['command']}` at {head}, {data['date'][:10]}, "
            f"{machine_text(data['machine'])}, load {data['load']['before']:.2f}→{data['load']['after']:.2f}.*")


def _split(ref: str) -> tuple[str, str]:
    name, key = ref.rsplit(":", 1)
    return name, key


def render_table(ref: str, results_dir: Path | None = None, mark_stale: bool = False) -> str:
    """The markdown of block ``ref`` (``name:table``; ``bench/*:row`` joins the rows of every matching file)."""
    name, key = _split(ref)
    files = [read(n, results_dir) for n in names(results_dir) if Path(n).match(name)] if "*" in name \
        else [read(name, results_dir)]
    if not files:
        raise ResultsError(f"block {ref}: no results file matches {name!r} in {results_dir or RESULTS_DIR}")
    columns, rows, lines = None, [], []
    for data in files:
        t = data["tables"].get(key)
        if t is None:
            raise ResultsError(f"block {ref}: {path_of(data['name'], results_dir)} has no table {key!r} "
                               f"(it has: {', '.join(data['tables']) or 'none'})")
        if columns is not None and t["columns"] != columns:
            raise ResultsError(f"block {ref}: {data['name']}'s columns differ from the others'")
        columns = t["columns"]
        rows += t["rows"]
        line = provenance(data)
        if mark_stale and stale(data):
            line += f" **From an older version ({data['commit'][:7]}): its code has changed since.**"
        lines.append(line + (f" {t['note']}" if t.get("note") else ""))
    out = ["| " + " | ".join(columns) + " |", "|" + "|".join("---" for _ in columns) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out) + "\n\n" + "\n".join(f"{line}  " if i < len(lines) - 1 else line
                                               for i, line in enumerate(lines)) + "\n"


def render_value(ref: str, results_dir: Path | None = None) -> str:
    name, key = _split(ref)
    data = read(name, results_dir)
    if key not in data["values"]:
        raise ResultsError(f"value {ref}: {path_of(name, results_dir)} has no value {key!r}")
    return data["values"][key]


def render_page(text: str, results_dir: Path | None = None, mark_stale: bool = False) -> str:
    """``text`` with every marked block and value filled from its results file."""
    text = BLOCK.sub(lambda m: f"<!-- figure {m['ref']} -->\n{render_table(m['ref'], results_dir, mark_stale)}"
                               f"<!-- /figure -->", text)
    return VALUE.sub(lambda m: f"<!-- value {m['ref']} -->{render_value(m['ref'], results_dir)}<!-- /value -->",
                     text)


def references(text: str) -> list[str]:
    return [m["ref"] for m in BLOCK.finditer(text)] + [m["ref"] for m in VALUE.finditer(text)]
