"""The error hierarchy of flatuav and the exit code each error gives the ``flatuav`` command.

| exit | meaning |
|------|---------|
| 0    | everything asked for was done |
| 1    | a bug: an unexpected exception (its traceback is printed) |
| 2    | bad input (:class:`InputError`): a file, field or option is wrong; nothing was started |
| 3    | the vehicle or autopilot failed (:class:`VehicleError`, :class:`UploadFailed`) |
| 130  | interrupted (Ctrl-C) |
"""

from __future__ import annotations

__all__ = ["FlatuavError", "InputError", "UploadFailed", "VehicleError"]


class FlatuavError(Exception):
    """Root of every error flatuav raises on purpose: one line, no traceback, ``exit_code``."""

    exit_code: int = 1


class InputError(FlatuavError, ValueError):
    """Bad user input: the message names what is wrong and where, in one line (exit 2).

    Parameters
    ----------
    message:
        What is wrong, e.g. ``"examples/x.toml: [limits].speed_m_s must be > 0, got -1"``.
    """

    exit_code: int = 2


class VehicleError(FlatuavError):
    """The vehicle, autopilot or simulator link failed at run time (exit 3)."""

    exit_code: int = 3


class UploadFailed(VehicleError):
    """A plan could not be uploaded to, or flown by, the vehicle (exit 3)."""

    exit_code: int = 3
