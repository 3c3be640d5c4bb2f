"""``open_log(path) -> FlightLog``: pick the reader of a ULog, MCAP or tlog file from its content.

Each format's reader is imported only when a file of that format is opened.
"""

from __future__ import annotations

from pathlib import Path

from flatuav.errors import InputError

from .flight_log import FlightLog


def open_log(path: str | Path) -> FlightLog:
    """Open a ``.ulg``, ``.mcap`` or ``.tlog`` flight log (by content, then by suffix).

    Raises
    ------
    InputError
        Missing, empty or unrecognised file.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a log file")
    with path.open("rb") as handle:
        head = handle.read(8)
    if not head:
        raise InputError(f"{path}: empty file")
    if head.startswith(b"ULog"):
        from .ulog_log import UlogFlightLog

        return UlogFlightLog.open(path)
    if head.startswith(b"\x89MCAP"):
        from .mcap_log import McapFlightLog

        return McapFlightLog.open(path)
    suffix = path.suffix.lower()
    if suffix == ".tlog":
        from .tlog import TlogFlightLog

        return TlogFlightLog.open(path)
    if suffix in (".ulg", ".ulog"):
        raise InputError(f"{path}: not a ULog file (no 'ULog' magic in the 16-byte header)")
    if suffix == ".mcap":
        raise InputError(f"{path}: not an MCAP file (no MCAP magic)")
    raise InputError(f"{path}: unrecognised log format (expected .ulg, .mcap or .tlog)")
