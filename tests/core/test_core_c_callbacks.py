"""A signal that arrives while C runs one of our callbacks (ctypes) or numba compiles is raised
once that code has returned; one that C swallows anyway is sent again when its exception is freed."""

from __future__ import annotations

import ctypes
import ctypes.util
import signal
import time

import pytest

from flatuav.cli import install_signal_handlers
from flatuav.errors import Interrupted, called_from_c, mark_handled

COMPARE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))


def _sort_in_c(compare, values) -> None:
    """libc's qsort calling ``compare`` back on this (the main) thread, as MAVSDK calls its log
    handler from calls made on the main thread."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    libc.qsort(values, len(values), ctypes.sizeof(ctypes.c_int), COMPARE(compare))


def _interrupt_arrives_after(compare) -> tuple[bool, list[int], list[str]]:
    """Sort in C with ``compare``; then whether the interrupt reached ordinary code, the values as
    C left them and the exceptions ctypes swallowed ("Exception ignored on calling ctypes
    callback")."""
    import sys

    swallowed: list[str] = []
    hook, sys.unraisablehook = sys.unraisablehook, lambda u: swallowed.append(type(u.exc_value).__name__)
    previous = install_signal_handlers()
    values = (ctypes.c_int * 4)(3, 1, 2, 0)
    try:
        try:
            _sort_in_c(compare, values)  # deferred: arrives as qsort returns
            for _ in range(50):  # up to 0.5 s of ordinary Python code for the interrupt to arrive
                time.sleep(0.01)
        except Interrupted as exc:
            mark_handled(exc)  # as the flatuav command does: else it is delivered again when freed
            assert exc.exit_code == 130
            return True, list(values), swallowed
        return False, list(values), swallowed
    finally:
        sys.unraisablehook = hook
        for number, handler in previous.items():
            signal.signal(number, handler)
        assert sys.getprofile() is None  # the deferral's hook is gone


_signalled: set[str] = set()


def _send_sigint_once(name: str) -> None:
    if name not in _signalled:
        _signalled.add(name)
        signal.raise_signal(signal.SIGINT)  # the handler runs here, inside the callback


@called_from_c
def _compare_marked(a, b) -> int:
    _send_sigint_once("marked")
    return a[0] - b[0]


def _compare_unmarked(a, b) -> int:  # (marking works on the code object: a separate function)
    _send_sigint_once("unmarked")
    return a[0] - b[0]


@pytest.mark.parametrize("marked", [True, False])
def test_sigint_inside_a_c_callback_is_delivered_after_it(marked: bool) -> None:
    _signalled.clear()
    arrived, values, swallowed = _interrupt_arrives_after(_compare_marked if marked else _compare_unmarked)
    if marked:  # deferred, the callback ran to its end, and the interrupt came right after
        assert arrived and values == [0, 1, 2, 3] and swallowed == []
    else:  # raised inside the callback, ctypes swallowed it; freed unhandled, it was sent again
        assert arrived and swallowed and set(swallowed) == {"Interrupted"}


@called_from_c
def _compare_then_weakset(a, b) -> int:
    _send_sigint_once("weakset")
    return a[0] - b[0]


def test_an_interrupt_due_as_a_weakset_callback_runs_waits_until_it_returned() -> None:
    """The first Python call after a deferral can be a weakref callback that C makes while an
    object is freed (``WeakSet``'s, in ``_weakrefset``); raised there, the interrupt was dropped
    with "Exception ignored" and a traceback on stderr (once in 60 demos interrupted in flight)."""
    import sys
    import weakref

    class Member:
        pass

    _signalled.clear()
    members: weakref.WeakSet = weakref.WeakSet()
    member = Member()
    members.add(member)
    swallowed: list[str] = []
    hook, sys.unraisablehook = sys.unraisablehook, lambda u: swallowed.append(type(u.exc_value).__name__)
    previous = install_signal_handlers()
    arrived = False
    try:
        try:
            _sort_in_c(_compare_then_weakset, (ctypes.c_int * 4)(3, 1, 2, 0))  # deferred until qsort returns
            del member  # WeakSet's callback: the first Python call after the deferral
            for _ in range(50):
                time.sleep(0.01)
        except Interrupted as exc:
            mark_handled(exc)
            arrived = True
    finally:
        sys.unraisablehook = hook
        for number, handler in previous.items():
            signal.signal(number, handler)
    assert arrived and swallowed == [] and len(members) == 0


SWALLOWED_SCRIPT = """
import ctypes, ctypes.util, signal, sys, time
from flatuav import cli
from flatuav.errors import Interrupted, mark_handled, quiet_about_swallowed_interrupts

QUIET = True
def compare(a, b):  # not marked: the interrupt is raised inside it and ctypes drops it
    if not sent:
        sent.append(1)
        signal.raise_signal(signal.SIGINT)
    return a[0] - b[0]

sent = []
cli.install_signal_handlers()
if QUIET:
    sys.unraisablehook = quiet_about_swallowed_interrupts(sys.unraisablehook)
COMPARE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))
values = (ctypes.c_int * 4)(3, 1, 2, 0)
try:
    ctypes.CDLL(ctypes.util.find_library("c")).qsort(values, 4, ctypes.sizeof(ctypes.c_int), COMPARE(compare))
    for _ in range(50):
        time.sleep(0.01)
    print("not interrupted")
except Interrupted as exc:
    mark_handled(exc)
    print("interrupted after the sort")
"""


def test_an_interrupt_that_c_drops_prints_nothing_and_still_arrives() -> None:
    """What ``flatuav.cli.main`` installs: no "Exception ignored ... Traceback" on stderr for an
    interrupt C dropped (the command's one line stays the only one); it is delivered again."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", SWALLOWED_SCRIPT], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.strip() == "interrupted after the sort", proc.stderr
    assert proc.stderr == ""
    unquiet = subprocess.run([sys.executable, "-c", SWALLOWED_SCRIPT.replace("QUIET = True", "QUIET = False")],
                             capture_output=True, text=True, timeout=60)  # fmt: skip
    assert "Exception ignored on calling ctypes callback function" in unquiet.stderr  # what it silences
    assert unquiet.stdout.strip() == "interrupted after the sort"


NUMBA_SCRIPT = """
import signal, sys, threading, time
import numba, numpy as np
from flatuav import cli
from flatuav.errors import Interrupted


class Located(Interrupted):  # where the handler raised it: the stack at its creation
    def __init__(self, signal_number):
        super().__init__(signal_number)
        frame, self.modules = sys._getframe(1), set()
        while frame is not None:
            self.modules.add((frame.f_globals.get("__name__") or "").partition(".")[0])
            frame = frame.f_back


cli.Interrupted = Located
cli.install_signal_handlers()
# The delay counts from inside the try: a loaded machine once held the main thread in
# Thread.start() for longer than the delay, and the interrupt came before the try.
in_the_loop = threading.Event()
def fire():
    in_the_loop.wait()
    time.sleep(float(sys.argv[1]))
    signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
threading.Thread(target=fire, daemon=True).start()
try:
    in_the_loop.set()
    for k in range(400):  # fresh functions: numba compiles each (about 0.1 s apiece)
        namespace = {}
        exec(f"def f{k}(x):\\n    s = 0.0\\n    for i in range(x.size):\\n        s += x[i] * {k}\\n"
             "    return s\\n", namespace)
        numba.njit(cache=False)(namespace[f"f{k}"])(np.ones(3))
    print("not interrupted")
except Located as exc:
    from flatuav.errors import mark_handled
    mark_handled(exc)
    print("raised inside", ", ".join(sorted(exc.modules & {"numba", "llvmlite"})) or "nothing unsafe")
"""


@pytest.mark.parametrize("delay_s", [0.2, 0.45, 0.7, 1.1])
def test_sigint_during_numba_compilation_is_raised_outside_numba(delay_s: float) -> None:
    """An interrupt raised inside numba's compiler can leave llvmlite's native objects owned twice
    (a double free at exit, seen in ``demo``): it is delivered once the compile is over, never
    inside numba or llvmlite code."""
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", NUMBA_SCRIPT, str(delay_s)], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "raised inside nothing unsafe"
