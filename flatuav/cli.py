"""The ``flatuav`` console script: it assembles the subcommands each package registers.

Each package exposes ``register(app: typer.Typer) -> None`` in its ``cli`` module; this module only
collects them and maps :class:`flatuav.errors.InputError` (and the usual file errors) to a one-line
message and exit code 2.
"""

from __future__ import annotations

import importlib
import sys
import tomllib

import typer
from rich.console import Console
from rich.markup import escape

from flatuav.errors import InputError

#: Packages whose ``cli.register`` adds subcommands, in help order.
COMMAND_PACKAGES = ("planning", "hil", "firmware_bridge", "logs", "analysis", "flatuav.demo")

app = typer.Typer(
    name="flatuav",
    help="Plan, fly and analyse UAV aerial-manipulation experiments (frames: PX4 local NED).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)




@app.callback()
def _root() -> None:
    """Plan, fly and analyse UAV aerial-manipulation experiments (frames: PX4 local NED)."""


_registered = False


def _register_all() -> None:
    global _registered
    if _registered:
        return
    _registered = True
    for package in COMMAND_PACKAGES:
        module = importlib.import_module(package if package.startswith("flatuav.") else f"{package}.cli")
        module.register(app)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the process exit code."""
    _register_all()
    err = Console(stderr=True, highlight=False, soft_wrap=True)

    def fail(message: str, code: int = 2) -> int:
        # The message is user data (file names, "[table].field"): never parse it as markup.
        err.print(f"[bold red]error:[/] {escape(message)}")
        return code
    try:
        app(args=argv, standalone_mode=False)
    except InputError as exc:
        return fail(str(exc), exc.exit_code)
    except FileNotFoundError as exc:
        return fail(f"file not found: {exc.filename or exc}")
    except IsADirectoryError as exc:
        return fail(f"is a directory, expected a file: {exc.filename or exc}")
    except PermissionError as exc:
        return fail(f"permission denied: {exc.filename or exc}")
    except tomllib.TOMLDecodeError as exc:
        return fail(f"malformed TOML: {exc}")
    except KeyboardInterrupt:
        err.print("interrupted")
        return 130
    except SystemExit as exc:  # typer.Exit / click usage errors
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    except Exception as exc:
        # Usage errors of the (vendored) click inside typer: they know how to show themselves.
        if hasattr(exc, "show") and isinstance(getattr(exc, "exit_code", None), int):
            exc.show()
            return exc.exit_code
        if type(exc).__name__ == "Abort":
            return 1
        raise
    return 0


def run() -> None:
    """Entry for ``python -m flatuav``."""
    sys.exit(main())


if __name__ == "__main__":
    run()
