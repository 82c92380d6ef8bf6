"""``edd-sim sequence``: a whole new rendered domain sequence in one command.

Chooses the domains (given, or ``--sample K`` of every domain with a spec, in an order
drawn with the seed), renders and labels them with :func:`edd_sim.data.generate.generate`
into ``OUT`` (``OUT/Rendered/<Robot>/...``), writes the chosen order to
``OUT/sequence.yaml`` in ``scenes/sequences.yaml``'s ``orders:`` format, and prints the
``edd-sim train`` command that learns the sequence in that order.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Optional, Sequence

import typer
import yaml
from edd_sim.errors import EddSimError

SEQUENCE_FILE = "sequence.yaml"
ORDER_NAME = "sequence"


def choose_domains(domains: Sequence[str] | None = None, sample: int | None = None, seed: int = 0) -> list[str]:
    """The given domains (checked against the specs), or ``sample`` of all domains in a seeded order."""
    from edd_sim.scene.sampling import stage_rng
    from edd_sim.scene.spec import get_spec, spec_files

    if (domains is None) == (sample is None):
        raise EddSimError("give either domains (--domains A,B,...) or a number to sample (--sample K), not both")
    known = list(spec_files())
    if domains is not None:
        chosen = [d.strip() for d in domains if d.strip()]
        if not chosen:
            raise EddSimError("--domains: no domain given")
        repeated = sorted({d for d in chosen if chosen.count(d) > 1})
        if repeated:
            raise EddSimError(f"--domains: {', '.join(repeated)} given twice; a sequence visits each domain once")
        for domain in chosen:
            get_spec(domain)  # unknown domains name the known ones
        return chosen
    if not 1 <= sample <= len(known):
        raise EddSimError(f"--sample must be 1-{len(known)} (the domains with a spec: {', '.join(known)}), got {sample}")
    order = stage_rng(seed, "sequence").permutation(len(known))[:sample]
    return [known[int(i)] for i in order]


def write_sequence(out: str | Path, domains: Sequence[str], name: str = ORDER_NAME) -> Path:
    """``OUT/sequence.yaml``: ``orders: {name: [domains...]}`` (written atomically)."""
    from edd_sim.io import atomic_write

    text = ("# Domain order written by `edd-sim sequence` (the format of scenes/sequences.yaml).\n"
            + yaml.safe_dump({"orders": {name: list(domains)}}, default_flow_style=None, sort_keys=False))
    return atomic_write(Path(out) / SEQUENCE_FILE, text.encode())


def read_sequence(path: str | Path, name: str | None = None) -> tuple[str, ...]:
    """The order ``name`` (default: the only or first one) of a ``sequence.yaml``; domains must have specs."""
    from edd_sim.scene.spec import SpecError, SpecReader, spec_files

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise SpecError(f"{path}: cannot read the sequence: {exc}") from None
    reader = SpecReader(str(path), data)
    orders = reader.get("orders")
    if not isinstance(orders, dict) or not orders:
        reader.fail("orders", "expected a mapping from order name to a list of domain ids")
    name = name or next(iter(orders))
    if name not in orders:
        reader.fail(f"orders.{name}", f"no such order; defined: {', '.join(orders)}")
    domains = orders[name]
    known = spec_files()
    if not isinstance(domains, list) or not domains or any(d not in known for d in domains):
        reader.fail(f"orders.{name}", f"expected a non-empty list of domain ids from {', '.join(known)}, got {domains!r}")
    return tuple(domains)


def train_command(out: str | Path, domains: Sequence[str]) -> str:
    """The ``edd-sim train`` command that learns the sequence in ``out`` in its order."""
    run = Path("runs") / Path(out).name
    return " ".join(shlex.quote(str(v)) for v in ("edd-sim", "train", str(out), "--out", str(run), "--domains",
                                                  ",".join(domains)))


def make_sequence(domains: Sequence[str], per_domain: int, *, seed: int, out: str | Path, width: int = 256,
                  height: int = 144, workers: int = 1, robot: str = "Pepper", progress: bool = True) -> tuple[Path, Path]:
    """Render and label ``domains`` into ``out`` and write its ``sequence.yaml``; returns both paths.

    ``out`` stays locked from the first scene to the order file (:func:`edd_sim.guard.output_lock`)."""
    from edd_sim.data.generate import check_request, generate
    from edd_sim.guard import output_lock

    check_request(list(domains), per_domain, seed=seed, width=width, height=height, workers=workers,
                  robot=robot)  # before the folder is made
    with output_lock(out, "edd-sim sequence"):
        collection = generate(list(domains), per_domain, seed=seed, out=Path(out), width=width, height=height,
                              workers=workers, robot=robot, progress=progress)
        return collection, write_sequence(out, domains)


def sequence_command(
    out: Path = typer.Option(..., help="Dataset root; written as OUT/Rendered/<Robot>/... with OUT/sequence.yaml."),
    *, domains: Optional[str] = typer.Option(None, help="Comma-separated domain ids, in sequence order."),
    sample: Optional[int] = typer.Option(None, min=1, help="Instead of --domains: K domains drawn from all specs."),
    seed: int = typer.Option(0, help="Dataset seed (and the seed of --sample's draw)."),
    per_domain: int = typer.Option(20, min=1, help="Images per domain."),
    size: str = typer.Option("256x144", help="WIDTHxHEIGHT."),
    workers: int = typer.Option(1, min=1, help="Worker processes, each with its own SAPIEN scene."),
    robot: str = typer.Option("Pepper", help="Robot name used in IMAGE_ID and folder names."),
) -> None:
    """Generate a whole new domain sequence (given or sampled domains) and print the train command."""
    from edd_sim.guard import interruptible
    from edd_sim.scene.render import parse_size
    from edd_sim.errors import USER_ERRORS
    from edd_sim.scene.spec import resolve_domains

    try:
        height, width = parse_size(size)
        chosen = choose_domains(resolve_domains(domains) if domains is not None else None, sample, seed)
        typer.echo(f"sequence: {' -> '.join(chosen)}")
        with interruptible(f"finished scenes are kept in {out}: run the same command again to resume"):
            collection, path = make_sequence(chosen, per_domain, seed=seed, out=out, width=width, height=height,
                                             workers=workers, robot=robot)
    except USER_ERRORS as exc:
        typer.secho(f"error: {exc}", fg=typer.colors.RED, err=True)
        raise typer.Exit(2)
    typer.echo(f"dataset: {collection}\norder: {path}\nnext: {train_command(out, chosen)}")


__all__ = ["choose_domains", "make_sequence", "read_sequence", "sequence_command", "train_command", "write_sequence"]
