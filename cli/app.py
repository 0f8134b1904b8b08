"""The ``ratheal`` command: one typer app, thin commands, one-line errors.

Each command lives in its own module under ``ratheal.cli`` and registers itself on :data:`app`;
:data:`COMMAND_MODULES` lists them. Command modules import heavy libraries inside the command
functions so that ``ratheal --help`` and ``ratheal predict`` start fast.

Exit codes: 0 success, 1 runtime failure, 2 bad usage or input.
"""

from __future__ import annotations

import importlib
import sys
from importlib.metadata import PackageNotFoundError, version
from typing import Annotated

import typer

__all__ = ["app", "main", "COMMAND_MODULES"]

app = typer.Typer(
    name="ratheal",
    help="Callus stiffness over time for rat femur osteotomies (Wehner et al., PLoS One 2014).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
)

#: Modules that define commands, imported by :func:`main` (and by tests via :func:`load_commands`).
COMMAND_MODULES = [
    "ratheal.cli.bending_cmd",
    "ratheal.cli.simulate_cmd",
    "ratheal.cli.grid_cmd",
    "ratheal.cli.predict_cmd",
]

_state = {"debug": False}


def package_version() -> str:
    """The installed version of the ratheal distribution."""
    try:
        return version("ratheal")
    except PackageNotFoundError:  # pragma: no cover - running from an uninstalled tree
        return "0+unknown"


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"ratheal {package_version()}")
        raise typer.Exit()


@app.callback()
def _root(
    debug: Annotated[
        bool, typer.Option("--debug", help="Show a full traceback on errors.")
    ] = False,
    show_version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version_callback, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Callus stiffness over time for rat femur osteotomies (Wehner et al., PLoS One 2014)."""
    _state["debug"] = debug


def debug_enabled() -> bool:
    """Whether ``--debug`` was given."""
    return _state["debug"]


def load_commands() -> typer.Typer:
    """Import every command module so that its commands are registered; return the app."""
    for name in COMMAND_MODULES:
        importlib.import_module(name)
    return app


def main() -> None:
    """Console-script entry point: run the app and map errors to exit codes."""
    from ratheal.fe_core.errors import InputError, RathealError

    load_commands()
    debug = "--debug" in sys.argv[1:]
    try:
        app(standalone_mode=False)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        sys.exit(1)
    except Exception as exc:  # noqa: BLE001 - the one place that turns errors into exit codes
        show = getattr(exc, "show", None)
        if callable(show) and hasattr(exc, "exit_code"):  # click/typer usage errors
            show()
            sys.exit(2 if type(exc).__name__ != "ClickException" else exc.exit_code)
        if debug:
            raise
        code = 2 if isinstance(exc, InputError) else 1
        kind = "error" if isinstance(exc, RathealError) else f"error ({type(exc).__name__})"
        typer.echo(f"{kind}: {exc}", err=True)
        sys.exit(code)
    sys.exit(0)
