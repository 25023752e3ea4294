"""``fp2`` entry point: builds the typer app from the core command modules and plugin-provided commands."""

from __future__ import annotations

import importlib
import logging
import os
import sys
import traceback
from typing import Any

import typer

from fp2 import __version__
from fp2.errors import FP2Error

# Core command modules, imported lazily by name so a heavy subsystem is only loaded when its command runs.
CORE_COMMAND_MODULES: tuple[str, ...] = (
    "fp2.cli.plugins_cmd",
    "fp2.cli.bench_cmd",
    "fp2.cli.new_adapter",
    "fp2.cli.inspect_cmd",
    "fp2.cli.sim_cmd",
    "fp2.cli.train_cmd",
    "fp2.cli.eval_cmd",
    "fp2.cli.view_cmd",
    "fp2.cli.report_cmd",
)


def build_app() -> typer.Typer:
    app = typer.Typer(
        name="fp2",
        help="FP2: force control for robotic foundation models.",
        no_args_is_help=True,
        add_completion=False,
        pretty_exceptions_enable=False,
    )

    def _print_version(value: bool) -> None:
        if value:
            typer.echo(f"fp2 {__version__}")
            raise typer.Exit()

    @app.callback()
    def _root(
        verbose: bool = typer.Option(
            False, "--verbose", "-v", help="Log at INFO level; errors keep their traceback."
        ),
        version: bool = typer.Option(
            False, "--version", callback=_print_version, is_eager=True, help="Print the fp2 version and exit."
        ),
    ) -> None:
        logging.basicConfig(
            level=logging.INFO if verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s"
        )

    @app.command()
    def version() -> None:
        """Print the fp2 version."""
        typer.echo(__version__)

    for name in CORE_COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:
                continue
            raise
        module.register(app)

    if os.environ.get("FP2_NO_PLUGIN_COMMANDS") != "1":
        from fp2.plugins import get_plugin_manager

        get_plugin_manager().add_commands(app)
    return app


DEBUG_ENV = "FP2_DEBUG"
BUG_REPORT = "this is a bug in fp2 (or a plugin); please report it with the traceback above"


def _command_path(command: Any, args: list[str]) -> str:
    """``"fp2 train force-policy"`` for ``fp2 -v train force-policy --out x`` (sub-command names in args)."""
    names: list[str] = []
    for token in args:
        if token.startswith("-"):
            continue
        sub = getattr(command, "commands", {}).get(token)
        if sub is None:
            break
        names.append(token)
        command = sub
    return " ".join(["fp2", *names])


def _debug(args: list[str]) -> bool:
    first_command = next((i for i, a in enumerate(args) if not a.startswith("-")), len(args))
    root_flags = args[:first_command]
    return os.environ.get(DEBUG_ENV, "") == "1" or "--verbose" in root_flags or "-v" in root_flags


def main(argv: list[str] | None = None) -> None:
    """Run the CLI with the one error path: FP2's own errors (:class:`fp2.errors.FP2Error`) print
    ``fp2 <command>: error: <message>`` and exit 1, usage errors exit 2, both without a traceback unless
    ``--verbose`` / ``FP2_DEBUG=1``; anything else keeps its traceback and is reported as a bug."""
    args = sys.argv[1:] if argv is None else list(argv)
    debug = _debug(args)
    where = "fp2"
    try:
        command = typer.main.get_command(build_app())
        where = _command_path(command, args)
        code = command.main(args=args, prog_name="fp2", standalone_mode=False)
    except FP2Error as e:
        _fail(where, str(e), 1, debug, e)
    except Exception as e:
        if type(e).__name__ == "Abort":  # click's, from a prompt interrupted by Ctrl-C or EOF
            _fail(where, "aborted", 1, False, None)
        # click's ClickException family (typer vendors click in some versions, so match by interface)
        if not (hasattr(e, "format_message") and isinstance(getattr(e, "exit_code", None), int)):
            _bug(where, e)
        if not e.format_message():  # no_args_is_help: the help text was the message
            raise SystemExit(e.exit_code) from None
        ctx = getattr(e, "ctx", None)
        hint = f"(see `{ctx.command_path if ctx is not None else 'fp2'} --help`)" if e.exit_code == 2 else ""
        _fail(where, e.format_message(), e.exit_code, debug, e, hint=hint)
    raise SystemExit(code if isinstance(code, int) else 0)


def _bug(where: str, error: BaseException) -> None:
    traceback.print_exception(error)
    typer.echo(f"{where}: internal error: {type(error).__name__}: {error}", err=True)
    typer.echo(f"{where}: {BUG_REPORT}", err=True)
    raise SystemExit(1) from None


def _fail(
    where: str, message: str, code: int, debug: bool, error: BaseException | None, hint: str = ""
) -> None:
    if debug and error is not None:
        traceback.print_exception(error)
    typer.echo(f"{where}: error: {message}", err=True)
    if hint:
        typer.echo(hint, err=True)
    raise SystemExit(code) from None


if __name__ == "__main__":
    main()
