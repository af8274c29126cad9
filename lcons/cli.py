"""The ``lcons`` command line: thin typer commands over the library API."""

from __future__ import annotations

import typer

from . import __version__

app = typer.Typer(
    name="lcons",
    help="Consensus of mechanical systems on Lie groups: run scenarios, write HDF5 traces, plot them.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(value: bool) -> None:
    if value:
        typer.echo(f"lcons {__version__}")
        raise typer.Exit()


@app.callback(invoke_without_command=True)
def main(
    version: bool = typer.Option(
        False, "--version", callback=_print_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Consensus of mechanical systems on Lie groups."""
