"""``open_log(path) -> FlightLog``: pick the reader of a ULog, MCAP, tlog or DataFlash file from its
content (each format's reader is imported only when a file of that format is opened).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from flatuav.errors import InputError

if TYPE_CHECKING:
    from .flight_log import FlightLog

#: DataFlash binary logs start with a FMT record: 0xA3 0x95, message type 0x80.
DATAFLASH_MAGIC = b"\xa3\x95\x80"
FORMATS = ".ulg, .mcap, .tlog, .bin (ArduPilot DataFlash) or .log (DataFlash text dump)"


def open_log(path: str | Path, system: int | None = None) -> FlightLog:
    """Open a flight log: ``.ulg``, ``.mcap``, ``.tlog``, DataFlash ``.bin`` / ``.log`` (by content,
    then by suffix).

    Parameters
    ----------
    path:
        The file.
    system:
        ``--system N``: the MAVLink system read as the vehicle of a tlog (or of its MCAP); default
        the lowest system id that is a vehicle. A log one vehicle wrote itself (ULog, DataFlash)
        accepts only its own system id.

    Raises
    ------
    InputError
        Missing, empty or unrecognised file; ``system`` not a vehicle of the log.
    """
    from .vehicles import check_own_system

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: file not found")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a log file")
    with path.open("rb") as handle:
        head = handle.read(8)
    if not head:
        raise InputError(f"{path}: empty file")
    suffix = path.suffix.lower()
    if head.startswith(b"ULog"):
        from .ulog_log import UlogFlightLog

        log: FlightLog = UlogFlightLog.open(path)
    elif head.startswith(b"\x89MCAP"):
        from .mcap_log import McapFlightLog

        return McapFlightLog.open(path, system)
    elif head.startswith(DATAFLASH_MAGIC) or (suffix == ".log" and is_dataflash_text(path)):
        from .dataflash import DataflashFlightLog

        log = DataflashFlightLog.open(path)
    elif suffix == ".tlog":
        from .tlog import TlogFlightLog

        return TlogFlightLog.open(path, system)
    elif suffix in (".ulg", ".ulog"):
        raise InputError(f"{path}: not a ULog file (no 'ULog' magic in the 16-byte header)")
    elif suffix == ".mcap":
        raise InputError(f"{path}: not an MCAP file (no MCAP magic)")
    elif suffix == ".bin":
        raise InputError(f"{path}: not an ArduPilot DataFlash log (no FMT record at the start: "
                         "expected bytes A3 95 80)")
    elif suffix == ".log":
        raise InputError(f"{path}: not a DataFlash text log (no 'FMT,' line in its first 8000 "
                         "bytes)")
    else:
        raise InputError(f"{path}: unrecognised log format (expected {FORMATS})")
    check_own_system(log, system)
    return log


def is_dataflash_text(path: Path) -> bool:
    """A DataFlash text dump (``.log``, e.g. from Mission Planner): a ``FMT,`` line near the start
    (pymavlink's ``DFReader_is_text_log`` test, read as bytes so a binary file cannot fail it)."""
    with path.open("rb") as handle:
        return b"FMT," in handle.read(8000)


def log_kind(path: Path) -> str:
    """``ulog``, ``mcap``, ``dataflash``, ``tlog`` or ``""`` (unknown) from a file's content/suffix."""
    with path.open("rb") as handle:
        head = handle.read(8)
    if head.startswith(b"ULog"):
        return "ulog"
    if head.startswith(b"\x89MCAP"):
        return "mcap"
    if head.startswith(DATAFLASH_MAGIC) or (path.suffix.lower() == ".log"
                                            and is_dataflash_text(path)):
        return "dataflash"
    return "tlog" if path.suffix.lower() == ".tlog" else ""
