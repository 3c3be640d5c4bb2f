"""The ``flatuav`` console script: it assembles the subcommands each package registers."""

from __future__ import annotations

import errno
import functools
import signal
import sys
from importlib import import_module

from .commandline import App, HelpShown, UsageError
from .errors import (
    FlatuavError,
    Interrupted,
    deliver_again_if_swallowed,
    exception_chain,
    interrupt_unsafe_frame,
    mark_handled,
    quiet_about_swallowed_interrupts,
)

#: The module of each package that adds its own subcommands (its ``COMMANDS`` names them, its
#: ``register(app, only)`` adds them), in help order (the chain: plan, fly, log, analyse,
#: campaign, demo). A command's own module is imported only when that command is added.
COMMAND_PACKAGES = ("flatuav.planning.cli", "flatuav.hil.cli", "flatuav.firmware_bridge.cli",
                    "flatuav.logs.cli", "flatuav.analysis.cli", "flatuav.campaign.cli",
                    "flatuav.demo")


def _new_app() -> App:
    """The ``flatuav`` app with no subcommand yet."""
    return App("flatuav", "Plan, fly and analyse UAV aerial-manipulation experiments (frames: "
                          "PX4 local NED).")


@functools.cache
def whole_app() -> App:
    """The ``flatuav`` app with every package's subcommands (also ``flatuav.cli.app``)."""
    whole = _new_app()
    for package in COMMAND_PACKAGES:
        import_module(package).register(whole)
    return whole


def __getattr__(name: str) -> object:
    if name == "app":  # built on first use: `flatuav convert` builds an app of its own command
        return whole_app()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _fail(message: str, code: int) -> int:
    """Print ``error: message`` on stderr as plain text (user data is never parsed as markup);
    bytes of a file name that are not UTF-8 print as ``\\xff``."""
    text = message.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    print(f"error: {text}", file=sys.stderr, flush=True)
    return code


def _path_text(name: object) -> str:
    """A file name as printable text (names that are not UTF-8 keep their bytes as escapes)."""
    import os

    text = os.fsdecode(name) if isinstance(name, bytes | str) else str(name)
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


class _DeferredInterrupt:
    """A signal that arrived inside a frame where :class:`Interrupted` must not be raised
    (:func:`~flatuav.errors.interrupt_unsafe_frame`): a profile hook on the main thread raises it
    at the first call once that frame has returned, outside every unsafe frame.

    A profile hook, not a timer: numba compiling for seconds leaves Python code only for
    microseconds between functions, which a re-sent signal would keep missing.
    """

    def __init__(self, signal_number: int, unsafe_frame: object) -> None:
        self.signal_number = signal_number
        self.unsafe_frame = unsafe_frame
        self.previous_profile = sys.getprofile()
        sys.setprofile(self._on_event)

    def _on_event(self, frame: object, event: str, _arg: object) -> None:
        if self.unsafe_frame is not None:
            if event == "return" and frame is self.unsafe_frame:
                self.unsafe_frame = None  # the next event checks where it happens
            return
        if event not in ("call", "c_call"):  # raised at a return, a result (a new file's
            return  # descriptor) would be lost; before a call, nothing has happened yet
        self.unsafe_frame = interrupt_unsafe_frame(frame)  # C may have called the callback again
        if self.unsafe_frame is None:
            sys.setprofile(self.previous_profile)
            raise deliver_again_if_swallowed(Interrupted(self.signal_number), _raise_interrupted)


def _raise_interrupted(signal_number: int, frame: object) -> None:
    pending = getattr(sys.getprofile(), "__self__", None)
    pending = pending if isinstance(pending, _DeferredInterrupt) else None
    unsafe = interrupt_unsafe_frame(frame)
    if unsafe is not None:
        if pending is None:  # (a second signal meanwhile: the first one counts)
            _DeferredInterrupt(signal_number, unsafe)
        return
    if pending is not None:  # a deferred one is overtaken: its hook must not raise again mid-unwind
        sys.setprofile(pending.previous_profile)
    raise deliver_again_if_swallowed(Interrupted(signal_number), _raise_interrupted)


def _interrupted_message(exc: Interrupted) -> str:
    """One line: which signal, what was done about it (``exc.action``, e.g. the vehicle's Hold) and
    what was kept (every finished output; no partial one exists)."""
    from .outputs import kept_outputs

    kept = kept_outputs()
    what = f"kept {', '.join(kept)}" if kept else "nothing was written"
    action = f"{exc.action}; " if getattr(exc, "action", "") else ""
    return f"interrupted by {exc}: {action}{what}; no partial output left"


def _interrupt_in_chain(exc: BaseException) -> Interrupted | None:
    """The :class:`Interrupted` an exception was raised from (``__cause__`` / ``__context__``), if any."""
    return next((link for link in exception_chain(exc) if isinstance(link, Interrupted)), None)


def install_signal_handlers() -> dict[int, object]:
    """SIGINT and SIGTERM raise :class:`~flatuav.errors.Interrupted`; return the handlers replaced.

    Only the main thread can install handlers; elsewhere (``main`` called from a worker thread)
    nothing changes and an empty dict is returned.
    """
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for signal_number in (signal.SIGINT, signal.SIGTERM):
        previous[signal_number] = signal.signal(signal_number, _raise_interrupted)
    return previous


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; return the process exit code (see :mod:`flatuav.errors`).

    SIGINT and SIGTERM end a command with 130 / 143 and one line naming what was kept.

    Notes
    -----
    Each package's ``cli.register(app)`` adds its commands; command modules import their heavy work
    only when the command runs. Errors map to one line on stderr and the exit codes in
    :mod:`flatuav.errors`.
    """
    previous_handlers = install_signal_handlers()
    previous_hook = sys.unraisablehook  # an interrupt dropped by C is sent again, not printed
    sys.unraisablehook = quiet_about_swallowed_interrupts(previous_hook)
    for stream in (sys.stdout, sys.stderr):  # a non-UTF-8 file name never ends in a traceback
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass
    try:
        return _run(argv)
    except Exception as exc:  # raised while an interrupt unwound: numba wraps it in a SystemError,
        interrupt = _interrupt_in_chain(exc)  # and one inside a third-party module's import (mavsdk's
        if interrupt is None:  # `except PackageNotFoundError`) became a NameError
            raise
        mark_handled(exc)
        print(f"error: {_interrupted_message(interrupt)}", file=sys.stderr, flush=True)
        return interrupt.exit_code
    finally:
        sys.unraisablehook = previous_hook
        for signal_number, handler in previous_handlers.items():
            signal.signal(signal_number, handler)


@functools.cache
def _one_command(name: str) -> App | None:
    """An app holding only the command ``name`` (None if there is none): importing every
    command's module is most of the start-up, so ``flatuav convert ...`` imports its own alone.
    The help and unknown commands use :func:`whole_app`."""
    for package in COMMAND_PACKAGES:
        module = import_module(package)
        if name in module.COMMANDS:
            alone = _new_app()
            module.register(alone, only=name)
            return alone
    return None


def _command_app(argv: list[str]) -> App:
    """The app of ``argv``'s command alone when it names one, else :func:`whole_app` (for the
    help, no command, or an unknown one)."""
    if argv and not argv[0].startswith("-"):
        alone = _one_command(argv[0])
        if alone is not None:
            return alone
    return whole_app()


def _run(argv: list[str] | None) -> int:
    from .outputs import begin_command

    begin_command()
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        result = _command_app(args).run(args)
    except Interrupted as exc:
        mark_handled(exc)
        print(f"error: {_interrupted_message(exc)}", file=sys.stderr, flush=True)
        return exc.exit_code
    except FlatuavError as exc:
        return _fail(str(exc), exc.exit_code)
    except OSError as exc:
        return _os_error(exc)
    except ValueError as exc:  # tomllib is imported only by the commands that read TOML
        tomllib = sys.modules.get("tomllib")
        if tomllib is None or not isinstance(exc, tomllib.TOMLDecodeError):
            raise
        return _fail(f"malformed TOML: {exc}", 2)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr, flush=True)
        return 130
    except HelpShown as shown:  # --help, or no command at all (exit 2, as click's groups)
        print(shown.text, end="", flush=True)
        return shown.exit_code
    except UsageError as exc:  # one line, naming where the help is
        return _fail(f"{exc} (see '{exc.command} --help')", exc.exit_code)
    except SystemExit as exc:
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    return result if isinstance(result, int) else 0


def _os_error(exc: OSError) -> int:
    """One line for an ``OSError`` that reached the command line: a write failure of an output
    (:func:`flatuav.outputs.write_failure`) exits 4, a path the user gave that is wrong exits 2."""
    from .outputs import write_failure

    failure = write_failure(exc)
    if failure is not None:
        return _fail(str(failure), failure.exit_code)
    if isinstance(exc, FileNotFoundError):
        return _fail(f"file not found: {exc.filename or exc}", 2)
    if isinstance(exc, IsADirectoryError):
        return _fail(f"is a directory, expected a file: {exc.filename or exc}", 2)
    if isinstance(exc, NotADirectoryError):
        return _fail(f"not a directory: {exc.filename or exc}", 2)
    if isinstance(exc, PermissionError):
        return _fail(f"permission denied: {exc.filename or exc}", 2)
    if isinstance(exc, FileExistsError):  # mkdir of an output folder whose name is a file
        return _fail(f"exists and is not a folder: {_path_text(exc.filename)}", 2)
    if exc.filename is None:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):  # stdout redirected
            return _fail(f"cannot write ({exc.strerror}): the standard output or a file no output "  # to a full disk
                         "option names; nothing else was written", 4)
        raise exc  # a socket or device error: not a path the user gave
    return _fail(f"{_path_text(exc.filename)}: {exc.strerror or exc}", 2)


def run() -> None:
    """Entry point of the ``flatuav`` console script and ``python -m flatuav``.

    Once :func:`main` has its exit code, the atexit handlers run (Rerun's flush to a viewer or
    file, logging's) and the process ends with :func:`os._exit`, skipping the interpreter's
    teardown. That teardown took 0.3 s after a ``report`` and once aborted a finished command with
    "Fatal Python error: PyThreadState_Get" (exit -6, a C extension's thread still running). A
    SIGINT or SIGTERM that arrives after the command ended exits at once with the command's own
    code, instead of turning a finished run into a death by signal, and says so on one line
    (``flatuav CMD: SIGINT arrived after the command had finished; exit 0 as it ended``).

    The handler for that is installed *before* :func:`main`, which puts it back when it returns:
    a signal in between (main restoring its handlers, its return) is held and answered the same
    way; installed after main, that gap let one SIGINT in 30 end a finished ``replay`` with
    Python's ``KeyboardInterrupt`` and exit -2.
    """
    import atexit
    import os

    exit_code: int | None = None
    held: list[int] = []

    def exit_now(signal_number: int | None = None, _frame: object = None) -> None:
        if exit_code is None:  # main() has put this handler back but not returned yet
            if signal_number is not None:
                held.append(signal_number)
            return
        if signal_number is not None:  # the user sees that the run was over, not cut short
            command = " ".join(["flatuav", *sys.argv[1:2]])
            print(f"{command}: {signal.Signals(signal_number).name} arrived after the command had finished; "
                  f"exit {exit_code} as it ended", file=sys.stderr)  # fmt: skip
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a closed pipe (`flatuav info | head`) or stream
                pass
        os._exit(exit_code)

    for signal_number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signal_number, exit_now)  # main() replaces these while the command runs
    try:
        exit_code = main()
    except Interrupted as exc:  # came in main()'s own last lines, before it put exit_now back
        mark_handled(exc)
        print(f"error: {_interrupted_message(exc)}", file=sys.stderr, flush=True)
        exit_code = exc.exit_code
    if held:
        exit_now(held[0])
    try:
        atexit._run_exitfuncs()  # CPython's own exit path; each handler's exception is printed
    finally:
        exit_now()


if __name__ == "__main__":
    run()
