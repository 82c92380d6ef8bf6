"""The documentation's figures, from the results files under docs/results/ (see edd_sim/results.py).

    python scripts/figures.py status              # every results file: fresh or stale, and what refreshes it
    python scripts/figures.py render              # fill every marked block of README.md and docs/*.md
    python scripts/figures.py render --check      # exit 1 naming each block that differs from its file
    python scripts/figures.py record demo out/demo/results.json   # a command's results file (and the pictures it
                                                                  # lists) into docs/results/ and docs/

``make figures`` runs ``status`` and ``render``. Nothing here measures anything: a figure changes only when
the command that measures it writes its results file again.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from edd_sim import results
from edd_sim.io import atomic_write, write_json

PAGES = results.pages()


def status() -> int:
    rows = []
    for name in results.names():
        data = results.read(name)
        state = "STALE" if results.stale(data) else "fresh"
        rows.append((state, name, data["commit"][:7], data["date"][:10], data["refresh"]))
    for state, name, head, date, refresh in sorted(rows):
        print(f"{state:5}  {name:28} {head} {date}")
        if state == "STALE":
            print(f"       refresh: {refresh}")
    used = {ref.rsplit(":", 1)[0] for page in PAGES for ref in results.references(page.read_text())}
    unused = [n for n in results.names() if not any(Path(n).match(u) for u in used)]
    if unused:
        print(f"not shown on any page: {', '.join(unused)}")
    print(f"{sum(r[0] == 'STALE' for r in rows)} of {len(rows)} results files are stale")
    return 0


def render(check: bool) -> int:
    differ, failed = [], False
    for page in PAGES:
        text = page.read_text()
        try:
            new = results.render_page(text)
        except results.ResultsError as e:
            print(f"{page.relative_to(results.ROOT)}: {e}", file=sys.stderr)
            failed = True
            continue
        if new != text:
            differ.append(page)
            if not check:
                page.write_text(new)
    verb = "differ from their results files" if check else "rendered"
    for page in differ:
        print(f"{page.relative_to(results.ROOT)}: {verb}")
    return 1 if failed or (check and differ) else 0


def record(name: str, source: Path) -> int:
    data = json.loads(source.read_text())
    results.validate(data, str(source))
    if data["name"] != name:
        print(f"{source}: holds results {data['name']!r}, not {name!r}", file=sys.stderr)
        return 2
    target = results.path_of(name)
    target.parent.mkdir(parents=True, exist_ok=True)
    for docs, rel in data.get("pictures", {}).items():  # pictures the pages show, made by the same command
        picture = results.ROOT / docs
        atomic_write(picture, (source.parent / rel).read_bytes())
        print(f"wrote {picture} (from {source.parent / rel})")
    write_json(target, data)
    print(f"wrote {target} ({data['command']}, {data['commit'][:7]})")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("status")
    r = sub.add_parser("render")
    r.add_argument("--check", action="store_true")
    c = sub.add_parser("record")
    c.add_argument("name")
    c.add_argument("source", type=Path)
    args = parser.parse_args(argv)
    if args.command == "status":
        return status()
    if args.command == "render":
        return render(args.check)
    return record(args.name, args.source)


if __name__ == "__main__":
    sys.exit(main())
