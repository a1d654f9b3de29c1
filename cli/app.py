"""The Typer application object that every command module registers on, and its help style.

One help style for every command: ``-h`` beside ``--help``, flags without a value column
(``--force/--no-force``), values as typer's ``<type>`` (choices as ``<a|b|c>``), arguments in
capitals, and an "Examples" section under every command's options.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, TypeVar

import typer
from typer.core import TyperCommand, TyperGroup

F = TypeVar("F", bound=Callable[..., Any])

#: ``-h`` as well as ``--help``; click hands this down to every subcommand's context.
CONTEXT_SETTINGS: dict[str, Any] = {"help_option_names": ["-h", "--help"]}


def _flag_help_option(opt: Any) -> Any:
    """The help option shown as a flag (typer would give it a ``<bool>`` value column)."""
    if opt is not None:
        opt.metavar = ""
    return opt


class LuojiaCommand(TyperCommand):
    """A command whose ``-h/--help`` row shows no value type."""

    def get_help_option(self, ctx: Any) -> Any:
        return _flag_help_option(super().get_help_option(ctx))


class LuojiaGroup(TyperGroup):
    """A command group whose ``-h/--help`` row shows no value type."""

    def get_help_option(self, ctx: Any) -> Any:
        return _flag_help_option(super().get_help_option(ctx))


def new_app(name: str, help: str) -> typer.Typer:
    """A Typer app (the root, or a group such as ``datasets``) in the luojia help style."""
    return typer.Typer(
        name=name,
        help=help,
        cls=LuojiaGroup,
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
        context_settings=CONTEXT_SETTINGS,
    )


app = new_app(
    "luojia",
    "Offline LiDAR-inertial mapping, occupancy grids and what-if planning for Livox MID-360 "
    "recordings (LUOJIA Explorer).\n\n"
    "Outputs go in the working folder unless --out (or --to) says otherwise; nothing is "
    "overwritten without --force.",
)


def command(
    name: str, *, help: str, examples: Sequence[str], on: typer.Typer | None = None
) -> Callable[[F], F]:
    """Register a command with its help and at least one example command line.

    The help is given here, not as the docstring: rich shows a docstring's line breaks as
    they are, and this text is wrapped by the terminal.
    """
    if not examples:
        raise ValueError(f"command {name!r} needs an example for its help")
    epilog = "Examples:\n\n" + "\n\n".join(f"  {e}" for e in examples)
    return (on or app).command(name, cls=LuojiaCommand, help=help, epilog=epilog)


def _show_version(value: bool) -> None:
    if value:
        from luojia_map import __version__

        typer.echo(f"luojia-map {__version__}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: bool = typer.Option(
        False,
        "--version",
        callback=_show_version,
        is_eager=True,
        metavar="",
        help="Show the version.",
    ),
) -> None:
    """Offline LiDAR-inertial mapping for Livox MID-360 recordings."""
