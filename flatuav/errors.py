"""The one exception type for bad user input.

Every package raises :class:`InputError` (or a subclass) when a file, field or argument given by the
user is wrong. The console entry point turns it into a single line on stderr and exit code 2, with no
traceback. Anything else escaping a command is a bug and keeps its traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input: the message names what is wrong and where, in one line.

    Parameters
    ----------
    message:
        What is wrong, e.g. ``"examples/x.toml: [limits].speed_m_s must be > 0, got -1"``.
    """

    exit_code: int = 2
