"""The ``flatuav`` commands' command lines: declared as typer's are (:func:`Option`,
:func:`Argument`), read, checked and explained (``--help``, the reference page) here.
"""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable
from pathlib import Path
from types import UnionType
from typing import Any

#: What a parameter's annotation may be, by the name :attr:`Parameter.kind` gives it.
KINDS = {str: "str", int: "int", float: "float", Path: "path", bool: "bool"}
_KIND_WORDS = {"int": "integer", "float": "float"}
_METAVARS = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "path": "PATH"}
#: The ``--help`` option's row, in every help page and the reference.
_HELP_ROW = ("--help", "Show this message and exit.")


class UsageError(Exception):
    """A command line that does not parse (exit code 2); ``command`` names the command."""

    exit_code = 2

    def __init__(self, message: str, command: str = "flatuav") -> None:
        super().__init__(message)
        self.command = command


class HelpShown(Exception):
    """``--help`` was given (or a group was called with no command): the help is printed, exit
    ``exit_code``."""

    def __init__(self, text: str, exit_code: int = 0) -> None:
        super().__init__(text)
        self.text = text
        self.exit_code = exit_code


class Parameter:
    """One declared option or argument (made by :func:`Option` / :func:`Argument`).

    Once its command is read (:attr:`Command.params`), ``name`` is the function parameter,
    ``opts`` its names on the command line (an argument's is its metavar), ``kind`` one of
    :data:`KINDS`' values (``"list"`` for a repeatable ``list[str]``), ``off`` the names that set
    a ``bool`` pair's ``False``.
    """

    __slots__ = ("default", "declared", "help", "is_argument", "name", "opts", "off", "kind")

    def __init__(self, default: Any, declared: tuple[str, ...], help: str, is_argument: bool) -> None:  # noqa: A002
        self.default = default
        self.declared = declared
        self.help = help
        self.is_argument = is_argument
        self.name = ""
        self.opts: list[str] = []
        self.off: list[str] = []
        self.kind = "str"

    def annotated(self, default: Any) -> Parameter:
        """This declaration as written inside ``Annotated[...]``: its first positional is a
        name, not the default, which is the function parameter's own (``...`` if none)."""
        names = self.declared
        if isinstance(self.default, str) and self.default.startswith("-"):
            names = (self.default, *names)
        default = ... if default is inspect.Parameter.empty else default
        return Parameter(default, names, self.help, self.is_argument)

    @property
    def required(self) -> bool:
        """True when the default is ``...``."""
        return self.default is ...

    @property
    def metavar(self) -> str:
        """``PATH``, ``INTEGER``, ... (an argument: its name in capitals)."""
        if self.is_argument:
            return self.name.upper()
        return _METAVARS.get(self.kind if self.kind != "list" else "str", "TEXT")

    def label(self) -> str:
        """The option as click names it in messages: ``'-o' / '--output'``."""
        return " / ".join(f"'{o}'" for o in self.opts)

    def bind(self, name: str, annotation: Any) -> None:
        """Resolve the names and the kind from the function parameter ``name: annotation``."""
        self.name = name
        self.kind = _kind(annotation, name)
        if self.is_argument:
            self.opts = [name.upper()]
            return
        dashed = "--" + name.replace("_", "-")
        if self.kind == "bool" and not self.declared:
            self.opts, self.off = [dashed], ["--no-" + name.replace("_", "-")]
        elif self.kind == "bool":  # "--x", "-x" or a pair "--x/--no-x"
            self.opts = [part.split("/", 1)[0] for part in self.declared]
            self.off = [part.split("/", 1)[1] for part in self.declared if "/" in part]
        else:
            self.opts = list(self.declared) or [dashed]

    def convert(self, value: str) -> Any:
        """One command-line value as the parameter's type (:class:`UsageError` if it is not)."""
        kind = "str" if self.kind == "list" else self.kind
        if kind == "path":
            return Path(value)
        if kind in ("int", "float"):
            try:
                return int(value) if kind == "int" else float(value)
            except ValueError:
                where = f"'{self.opts[0]}'" if self.is_argument else self.label()
                raise UsageError(f"Invalid value for {where}: {value!r} is not a valid "
                                 f"{_KIND_WORDS[kind]}.") from None
        return value


def Option(default: Any = ..., *names: str, help: str = "") -> Any:  # noqa: A002, N802
    """Declare an option: ``default`` (``...``: required), its names (``"-o", "--output"``; a
    bool pair ``"--x/--no-x"``), and its help text."""
    return Parameter(default, names, help, is_argument=False)


def Argument(default: Any = ..., *, help: str = "") -> Any:  # noqa: A002, N802
    """Declare a positional argument: ``default`` (``...``: required) and its help text."""
    return Parameter(default, (), help, is_argument=True)


def _kind(annotation: Any, name: str) -> str:
    if isinstance(annotation, UnionType) or typing.get_origin(annotation) is typing.Union:
        kept = [a for a in typing.get_args(annotation) if a is not type(None)]
        annotation = kept[0] if len(kept) == 1 else annotation
    if typing.get_origin(annotation) is list and typing.get_args(annotation) == (str,):
        return "list"
    if annotation in KINDS:
        return KINDS[annotation]
    raise TypeError(f"command parameter {name}: unsupported annotation {annotation!r}")


class Command:
    """A command: its function, its name and its declared parameters (read on first use)."""

    def __init__(self, name: str, function: Callable[..., Any]) -> None:
        self.name = name
        self.function = function
        self._parameters: list[Parameter] | None = None

    @property
    def help(self) -> str:
        """The function's docstring, dedented."""
        return inspect.cleandoc(self.function.__doc__ or "")

    @property
    def short_help(self) -> str:
        """The first line of :attr:`help`."""
        return self.help.split("\n", 1)[0]

    @property
    def params(self) -> list[Parameter]:
        """The declared parameters, in the function's order."""
        if self._parameters is None:
            hints = typing.get_type_hints(self.function, include_extras=True)
            found = []
            for name, parameter in inspect.signature(self.function).parameters.items():
                hint, declared = hints[name], parameter.default
                marks = [m for m in getattr(hint, "__metadata__", ()) if isinstance(m, Parameter)]
                if marks:  # `x: Annotated[T, Option("--x")] = default`: callable as a function
                    declared = marks[0].annotated(parameter.default)
                    hint = typing.get_args(hint)[0]
                if not isinstance(declared, Parameter):
                    raise TypeError(f"{self.name}: parameter {name} is not declared with "
                                    "Option() or Argument()")
                declared.bind(name, hint)
                found.append(declared)
            self._parameters = found
        return self._parameters

    def parse(self, args: list[str]) -> dict[str, Any]:
        """The function's keyword arguments from ``args`` (:class:`UsageError`, :class:`HelpShown`)."""
        where = f"flatuav {self.name}"
        try:
            return self._parse(list(args))
        except UsageError as exc:
            exc.command = where
            raise

    def _parse(self, args: list[str]) -> dict[str, Any]:
        params = self.params
        by_name: dict[str, tuple[Parameter, Any]] = {}
        for param in params:
            if param.is_argument:
                continue
            for opt in param.opts:
                by_name[opt] = (param, True if param.kind == "bool" else None)
            for opt in param.off:
                by_name[opt] = (param, False)
        values: dict[str, Any] = {}
        positional: list[str] = []
        options_end = False
        while args:
            arg = args.pop(0)
            if options_end or arg == "-" or not arg.startswith("-"):
                positional.append(arg)
                continue
            if arg == "--":
                options_end = True
                continue
            if arg == "--help":
                raise HelpShown(self.help_text())
            name, attached = (arg.split("=", 1) if arg.startswith("--") and "=" in arg
                              else (arg, None))
            if name not in by_name and not arg.startswith("--") and len(arg) > 2 \
                    and arg[:2] in by_name and by_name[arg[:2]][0].kind != "bool":
                name, attached = arg[:2], arg[2:]  # -oOUT.mcap
            if name not in by_name:
                raise UsageError(_no_such_option(name, by_name))
            param, flag_value = by_name[name]
            if param.kind == "bool":
                if attached is not None:
                    raise UsageError(f"Option '{name}' does not take a value.")
                values[param.name] = flag_value
                continue
            if attached is None:
                if not args:
                    raise UsageError(f"Option '{name}' requires an argument.")
                attached = args.pop(0)
            value = param.convert(attached)
            if param.kind == "list":
                values.setdefault(param.name, []).append(value)
            else:
                values[param.name] = value
        arguments = [p for p in params if p.is_argument]
        if len(positional) > len(arguments):
            extra = positional[len(arguments):]
            raise UsageError(f"Got unexpected extra argument{'s' * (len(extra) > 1)} "
                             f"({' '.join(extra)})")
        for param, value in zip(arguments, positional, strict=False):
            values[param.name] = param.convert(value)
        for param in params:
            if param.name in values:
                continue
            if param.required:
                what = "argument" if param.is_argument else "option"
                shown = f"'{param.opts[0]}'" if param.is_argument else param.label()
                raise UsageError(f"Missing {what} {shown}.")
            values[param.name] = list(param.default) if param.kind == "list" else param.default
        return values

    def usage(self) -> str:
        """``Usage: flatuav convert [OPTIONS] LOG``."""
        words = [f"flatuav {self.name}", "[OPTIONS]"]
        for param in self.params:
            if param.is_argument:
                words.append(param.metavar if param.required else f"[{param.metavar}]")
        return "Usage: " + " ".join(words)

    def help_text(self, width: int | None = None) -> str:
        """The ``--help`` page: usage, the docstring, the arguments and the options."""
        width = width or _width()
        out = [self.usage(), "", *_indent(self.help, width, 2), ""]
        arguments = [(p.metavar, _help_of(p)) for p in self.params if p.is_argument]
        if arguments:
            out += ["Arguments:", *_rows(arguments, width), ""]
        options = [(_option_names(p), _help_of(p)) for p in self.params if not p.is_argument]
        options.append(_HELP_ROW)
        out += ["Options:", *_rows(options, width)]
        return "\n".join(out) + "\n"


def _no_such_option(name: str, known: dict[str, Any]) -> str:
    import difflib

    close = difflib.get_close_matches(name, list(known), n=3)
    hint = f" Did you mean {close[0]}?" if len(close) == 1 else (
        f" (Possible options: {', '.join(close)})" if close else "")
    return f"No such option: {name}{hint}"


def _option_names(param: Parameter) -> str:
    """``-o, --output PATH``, ``-q, --quiet``, ``--lockstep / --no-lockstep``."""
    names = ", ".join(sorted(param.opts, key=lambda o: o.startswith("--")))
    if param.kind == "bool":
        return f"{names} / {', '.join(param.off)}" if param.off else names
    return f"{names} {param.metavar}"


def _help_of(param: Parameter) -> str:
    text = param.help
    if param.required:
        return f"{text}  [required]".strip()
    if param.kind == "bool" and param.off:
        return f"{text}  [default: {(param.opts if param.default else param.off)[0]}]".strip()
    if param.kind != "bool" and param.default is not None and param.default != []:
        return f"{text}  [default: {param.default}]".strip()
    return text


def _width() -> int:
    import shutil

    return max(60, min(shutil.get_terminal_size((100, 24)).columns, 120))


def _indent(text: str, width: int, by: int) -> list[str]:
    import textwrap

    lines = []
    for paragraph in text.split("\n\n"):
        lines += textwrap.wrap(" ".join(paragraph.split()), width - by, break_on_hyphens=False) or [""]
        lines.append("")
    return [(" " * by + line) if line else "" for line in lines[:-1]]


def _rows(rows: list[tuple[str, str]], width: int) -> list[str]:
    import textwrap

    left = min(max(len(name) for name, _ in rows), 30)
    out = []
    for name, text in rows:
        wrapped = textwrap.wrap(text, max(20, width - left - 4), break_on_hyphens=False) or [""]
        if len(name) > left:
            out.append(f"  {name}")
            out += [" " * (left + 4) + line for line in wrapped]
            continue
        out.append(f"  {name.ljust(left)}  {wrapped[0]}")
        out += [" " * (left + 4) + line for line in wrapped[1:]]
    return out


class App:
    """The ``flatuav`` command: a name, a help text and its subcommands in help order.

    Notes
    -----
    A command is a plain function whose parameters declare its command line, as typer's do
    (as the default, or inside ``Annotated[T, Option(...)] = default``, which keeps the function
    callable from Python with its real defaults)::

        def convert(
            log: Path = Argument(..., help="Input log."),
            output: Path = Option(..., "-o", "--output", help="Output .mcap file."),
            quiet: bool = Option(False, "--quiet", "-q", help="No progress bar."),
        ) -> None: ...

    The annotation gives the value's type (``str``, ``int``, ``float``, ``Path``, ``bool`` for a
    flag, ``list[str]`` for a repeatable option; ``X | None`` for an optional one). An option
    with no names is ``--name-with-dashes``; a ``bool`` one with no names is the pair
    ``--name/--no-name``. ``...`` as the default makes it required.

    Why not typer: typer and the click it bundles cost 40-50 ms of every command's start-up on a
    2-core machine, a quarter of a 0.4 MB log's whole ``flatuav convert`` (issue 20); this module
    imports only what numpy imports anyway. Messages follow click's wording (``Missing option
    '-o' / '--output'.``, ``No such option: --bogus``, ``Invalid value for '--speed': 'abc' is not
    a valid float.``); the help and :func:`reference_markdown` read the same declarations.
    """

    def __init__(self, name: str, help: str) -> None:  # noqa: A002
        self.name = name
        self.help_line = help
        self.commands: dict[str, Command] = {}

    def command(self, name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        """Decorator: add ``function`` as the subcommand ``name``."""
        def add(function: Callable[..., Any]) -> Callable[..., Any]:
            self.commands[name] = Command(name, function)
            return function
        return add

    def help_text(self, width: int | None = None) -> str:
        """``flatuav --help``: the usage, the help line and every subcommand's first line."""
        width = width or _width()
        rows = [(name, command.short_help) for name, command in self.commands.items()]
        return "\n".join([f"Usage: {self.name} [OPTIONS] COMMAND [ARGS]...", "",
                          *_indent(self.help_line, width, 2), "", "Options:",
                          *_rows([_HELP_ROW], width), "",
                          "Commands:", *_rows(rows, width)]) + "\n"

    def run(self, argv: list[str]) -> Any:
        """Parse ``argv`` (``["convert", "LOG", ...]``) and call the command's function.

        Raises :class:`UsageError` or :class:`HelpShown` (no command at all: exit 2).
        """
        if not argv:
            raise HelpShown(self.help_text(), exit_code=2)
        first = argv[0]
        if first == "--help":
            raise HelpShown(self.help_text())
        if first.startswith("-"):
            raise UsageError(f"No such option: {first}")
        command = self.commands.get(first)
        if command is None:
            import difflib

            close = difflib.get_close_matches(first, list(self.commands), n=1)
            hint = f" Did you mean '{close[0]}'?" if close else ""
            raise UsageError(f"No such command '{first}'.{hint}")
        return command.function(**command.parse(argv[1:]))


def reference_markdown(app: App) -> str:
    """Markdown of every subcommand (``## `flatuav NAME```, usage, arguments, options) for the
    site's command line reference (the page has its own title), from the same declarations as
    the help."""
    out: list[str] = []
    for name, command in app.commands.items():
        out += [f"## `{app.name} {name}`", "", command.help, "", "**Usage**:", "", "```console",
                f"$ {command.usage()[len('Usage: '):]}", "```", ""]
        arguments = [p for p in command.params if p.is_argument]
        if arguments:
            out += ["**Arguments**:", ""]
            out += [f"* `{p.metavar}`: {_help_of(p)}" for p in arguments]
            out.append("")
        out += ["**Options**:", ""]
        out += [f"* `{_option_names(p)}`: {_help_of(p)}" for p in command.params
                if not p.is_argument]
        out += [f"* `{_HELP_ROW[0]}`: {_HELP_ROW[1]}", ""]
    return "\n".join(out)
