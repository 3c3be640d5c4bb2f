"""The consoles and progress bars of the CLI: bars only on a terminal, lines never wrapped in a pipe.
Piped (a script, CI, a log file), stderr carries status lines and at most one ``error:`` line.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

__all__ = ["progress_bar", "stderr_console", "stdout_console"]


def stderr_console() -> Console:
    """A console on stderr for status lines and bars (no highlighting; no wrapping when piped)."""
    from rich.console import Console

    console = Console(stderr=True, highlight=False)
    console.soft_wrap = not console.is_terminal
    return console


def stdout_console(**options: Any) -> Console:
    """A console on stdout for results (tables, ``wrote ...`` lines); ``options`` go to rich."""
    from rich.console import Console

    options.setdefault("highlight", False)
    return Console(**options)


def progress_bar(*columns: Any, console: Console, **options: Any) -> Progress:
    """A rich ``Progress`` drawn only when ``console`` is a terminal (disabled when piped).

    Parameters
    ----------
    columns:
        The bar's columns (rich ``ProgressColumn`` objects or format strings).
    console:
        Where to draw it (usually :func:`stderr_console`).
    options:
        Further ``Progress`` options (``transient``, ``disable`` to hide it on a terminal too, ...).
    """
    from rich.progress import Progress

    disable = bool(options.pop("disable", False)) or not console.is_terminal
    return Progress(*columns, console=console, disable=disable, **options)
