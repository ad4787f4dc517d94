"""The Typer application and its command groups; the consoles every command prints to."""

from __future__ import annotations

from collections.abc import Callable
from typing import Annotated, Any, TypeVar

import typer
from rich.console import Console

from dmfbench import __version__

# Plain click help (rich_markup_mode=None): typer's rich help shows a <bool> metavar on every
# flag and reads brackets in help text ([[variant]]) as markup.
app = typer.Typer(help="Reproduce and extend Deep Model Fusion RL (Wang et al., ROBIO 2019).",
                  no_args_is_help=True, add_completion=False, rich_markup_mode=None)


envs_app = typer.Typer(help="The environment suite: FetchPush, FetchSlide and FetchPickAndPlace"
                       " variants.",
                       no_args_is_help=True, rich_markup_mode=None)


methods_app = typer.Typer(help="The methods of the paper's Table I and Figs. 5-6.",
                          no_args_is_help=True, rich_markup_mode=None)


primitives_app = typer.Typer(help="The primitive models DMF fuses and TL starts from.",
                             no_args_is_help=True, rich_markup_mode=None)


app.add_typer(envs_app, name="envs")


app.add_typer(methods_app, name="methods")


app.add_typer(primitives_app, name="primitives")


console = Console()


# Messages are whole lines in a log (a path is never cut in two); a terminal wraps them itself.
err_console = Console(stderr=True, soft_wrap=True)


F = TypeVar("F", bound=Callable[..., Any])


def _version(value: bool) -> None:
    if value:
        typer.echo(f"dmfbench {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="Print the version and exit.")] = False
) -> None:
    """dmfbench: DMF, MGR and DDPG-HER on FetchPush/FetchSlide variants.

    Example: dmfbench run --method dmf3-mgr --task push --env env-1 --profile smoke
    """
