"""The error hierarchy of flatuav and the exit code each error gives the ``flatuav`` command."""

from __future__ import annotations

__all__ = ["FlatuavError", "InputError", "Interrupted", "OutputError", "UploadFailed", "VehicleError", "called_from_c",
           "deliver_again_if_swallowed", "exception_chain", "interrupt_unsafe_frame", "mark_handled",
           "quiet_about_swallowed_interrupts"]


class FlatuavError(Exception):
    """Root of every error flatuav raises on purpose: one line, no traceback, ``exit_code``.

    Notes
    -----
    Exit codes of the ``flatuav`` command:

    | exit | meaning |
    |------|---------|
    | 0    | everything asked for was done |
    | 1    | a bug: an unexpected exception (its traceback is printed) |
    | 2    | bad input (:class:`InputError`): a file, field or option is wrong; nothing was started |
    | 3    | the vehicle or autopilot failed (:class:`VehicleError`, :class:`UploadFailed`) |
    | 4    | an output could not be written (:class:`OutputError`: disk full, I/O error, quota, its |
    |      | folder removed while running); no partial output is left, a streamed log is closed |
    | 130  | interrupted by SIGINT (Ctrl-C); finished outputs are kept, no partial one is left |
    | 143  | interrupted by SIGTERM; the same guarantees |
    """

    exit_code: int = 1


class InputError(FlatuavError, ValueError):
    """Bad user input: the message names what is wrong and where, in one line (exit 2).

    Its one argument is that message, e.g.
    ``"examples/x.toml: [limits].speed_m_s must be > 0, got -1"``.
    """

    exit_code: int = 2


class VehicleError(FlatuavError):
    """The vehicle, autopilot or simulator link failed at run time (exit 3)."""

    exit_code: int = 3


class UploadFailed(VehicleError):
    """A plan could not be uploaded to, or flown by, the vehicle (exit 3)."""

    exit_code: int = 3


class OutputError(FlatuavError):
    """An output could not be written at run time (exit 4): the file system said no after the
    command had started (disk full, I/O error, quota exceeded, the output's folder removed).

    The message names the output and the system's reason in one line, e.g.
    ``"-o log.mcap: cannot write it (No space left on device); nothing written"``. An output that
    cannot be written at all before any work starts (``/proc``, a read-only mount, a missing
    folder) is bad input instead (:class:`InputError`, exit 2).

    Parameters
    ----------
    message:
        The line to print (without ``error:``).
    errno:
        The ``errno`` of the underlying failure (``errno.ENOSPC`` ...), or None.
    """

    exit_code: int = 4

    def __init__(self, message: str, errno: int | None = None) -> None:
        super().__init__(message)
        self.errno = errno


class Interrupted(BaseException):
    """SIGINT or SIGTERM arrived: the command stops, keeps what it finished, exits 128 + signal.

    A ``BaseException`` (like ``KeyboardInterrupt``), so ``except Exception`` never swallows it (nor
    the command line's own handling); the ``flatuav`` command's signal handlers raise it for both signals.
    Code that must clean up on an interrupt catches it (or uses ``finally``) and re-raises.

    Parameters
    ----------
    signal_number:
        The signal that arrived (``signal.SIGINT`` = 2 or ``signal.SIGTERM`` = 15).

    Attributes
    ----------
    action:
        What the command did about the interrupt besides stopping, set by the code that handled
        it (e.g. ``"vehicle commanded to Hold (PX4 Hold mode) at 8.9 m above home"``); the
        ``flatuav`` command puts it on its one interrupt line. Empty: nothing beyond stopping.
    """

    def __init__(self, signal_number: int) -> None:
        import signal

        self.signal_number = int(signal_number)
        self.exit_code = 128 + self.signal_number
        self.action = ""
        super().__init__(signal.Signals(self.signal_number).name)


#: Code objects of Python functions that C libraries call back (see :func:`called_from_c`).
_C_CALLBACKS: set = set()


def called_from_c(function):
    """Mark ``function`` as a callback that a C library calls (MAVSDK's ctypes callbacks).

    An exception raised inside such a callback cannot leave it: ctypes prints it as "Exception
    ignored" and returns to C. A signal that arrives while the main thread runs one (MAVSDK logs
    synchronously from calls made on the main thread) would raise :class:`Interrupted` there and
    be lost, so the ``flatuav`` command's handler delivers it again once the callback is over
    (:func:`interrupt_unsafe_frame`).
    """
    _C_CALLBACKS.add(function.__code__)
    return function


#: Packages whose Python code keeps native objects in step with C state: an exception raised in
#: the middle can leave the two apart. Seen: SIGINT during ``demo``'s planning, inside numba's
#: compiler, left an llvmlite module that had been handed to C also owned by its Python wrapper,
#: and its ``__del__`` freed it a second time ("free(): double free detected", exit -6).
#: weakref's callbacks run from C while an object is freed, where an exception is dropped (the
#: redelivery of a swallowed interrupt, :func:`deliver_again_if_swallowed`, is one of them; a
#: ``WeakSet``'s callback, in ``_weakrefset``, printed "Exception ignored" once in 60 demos
#: interrupted in flight).
_DEFER_INTERRUPT_IN_PACKAGES = frozenset({"numba", "llvmlite", "weakref", "_weakrefset"})


def interrupt_unsafe_frame(frame):
    """The outermost frame around ``frame`` (a signal handler's frame argument) inside which an
    interrupt must not be raised, or None when it may be raised at ``frame``.

    That is a :func:`called_from_c` callback (ctypes would drop the exception), numba or
    llvmlite code (the compiler's native state), or a weakref callback (run from C, which drops
    it). The ``flatuav`` command's handler raises the interrupt at the first call after that
    frame has returned, outside every such frame.
    """
    unsafe = None
    while frame is not None:
        module = frame.f_globals.get("__name__") or ""
        if frame.f_code in _C_CALLBACKS or module.partition(".")[0] in _DEFER_INTERRUPT_IN_PACKAGES:
            unsafe = frame
        frame = frame.f_back
    return unsafe


#: Interrupts raised by the ``flatuav`` command's signal handler and not handled yet:
#: id -> (signal, the handler that raised it).
_UNHANDLED: dict[int, tuple[int, object]] = {}


def deliver_again_if_swallowed(exc: Interrupted, handler: object) -> Interrupted:
    """Track ``exc``, about to be raised by the signal handler ``handler``: should it be freed
    before :func:`mark_handled` saw it, some code swallowed it, and the signal is sent to the main
    thread again (to be raised wherever it lands next), as long as ``handler`` is still installed.

    An exception raised at an arbitrary bytecode can be dropped without a trace by C code that
    clears errors (``PyDict_GetItem`` around a ``__hash__``/``__eq__``, a ctypes callback). Seen
    twice in 535 interrupted demos: the signal vanished during planning and the demo flew on.
    """
    import weakref

    key = id(exc)
    _UNHANDLED[key] = (exc.signal_number, handler)
    weakref.finalize(exc, _deliver_again, key).atexit = False
    return exc


def quiet_about_swallowed_interrupts(previous_hook):
    """A ``sys.unraisablehook`` that prints nothing for an :class:`Interrupted` the ``flatuav``
    command's handler raised and C code then dropped (a ctypes callback, a weakref callback or a
    ``__del__``: Python reports those as "Exception ignored in ..." with a traceback), and hands
    every other unraisable exception to ``previous_hook``.

    Nothing is lost by the silence: once the dropped exception is freed, the signal is sent
    again (:func:`deliver_again_if_swallowed`) and the command ends with its one line.
    """

    def hook(unraisable) -> None:
        exc = unraisable.exc_value
        if isinstance(exc, Interrupted) and id(exc) in _UNHANDLED:
            return
        previous_hook(unraisable)

    return hook


def _deliver_again(key: int) -> None:
    import signal

    signal_number, handler = _UNHANDLED.pop(key, (None, None))
    if signal_number is not None and signal.getsignal(signal_number) is handler:
        import threading

        signal.pthread_kill(threading.main_thread().ident, signal_number)


def exception_chain(exc: BaseException | None):
    """``exc``, then what it was raised from or during (``__cause__``, else ``__context__``),
    each once."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        seen.add(id(exc))
        yield exc
        exc = exc.__cause__ or exc.__context__


def mark_handled(exc: BaseException | None) -> None:
    """The interrupt ``exc`` (and every one in its :func:`exception_chain`) reached code that
    deals with it: it is not to be delivered again when it is freed."""
    for link in exception_chain(exc):
        if isinstance(link, Interrupted):
            _UNHANDLED.pop(id(link), None)
