"""The ``edd-sim`` command line. Each command is a thin wrapper over a library function.

Heavy imports (torch, sapien, rerun) happen inside the commands so that
``edd-sim --help`` stays instant.
"""

from __future__ import annotations

import typer

app = typer.Typer(
    name="edd-sim",
    help="Scene generator and evaluator for EDD: render social scenes in SAPIEN, label them, "
    "train and probe the dual-branch continual learner.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
