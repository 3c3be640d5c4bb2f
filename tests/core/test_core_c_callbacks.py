"""A signal that arrives while C runs one of our callbacks (ctypes) is not lost: the flatuav
command's handler delivers it again once the callback is over."""

from __future__ import annotations

import ctypes
import ctypes.util
import signal
import time

import pytest

from flatuav.cli import install_signal_handlers
from flatuav.errors import Interrupted, called_from_c

COMPARE = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))


def _sort_in_c(compare) -> list[int]:
    """libc's qsort calling ``compare`` back on this (the main) thread, as MAVSDK calls its log
    handler from calls made on the main thread."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    values = (ctypes.c_int * 4)(3, 1, 2, 0)
    libc.qsort(values, len(values), ctypes.sizeof(ctypes.c_int), COMPARE(compare))
    return list(values)


def _interrupt_arrives_after(compare) -> tuple[bool, list[int], list[str]]:
    """Sort in C with ``compare``; then whether the interrupt reached ordinary code, the sorted
    values and the exceptions ctypes swallowed ("Exception ignored on calling ctypes callback")."""
    import sys

    swallowed: list[str] = []
    hook, sys.unraisablehook = sys.unraisablehook, lambda u: swallowed.append(type(u.exc_value).__name__)
    previous = install_signal_handlers()
    try:
        values = _sort_in_c(compare)
        try:
            for _ in range(50):  # up to 0.5 s of ordinary Python code for the interrupt to arrive
                time.sleep(0.01)
        except Interrupted as exc:
            assert exc.exit_code == 130
            return True, values, swallowed
        return False, values, swallowed
    finally:
        sys.unraisablehook = hook
        for number, handler in previous.items():
            signal.signal(number, handler)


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
    else:  # raised inside the callback: ctypes swallowed it (the MAVSDK log handler, before)
        assert not arrived and swallowed == ["Interrupted"]
