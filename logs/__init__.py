"""Flight logs: ULog, MAVLink tlog and ArduPilot DataFlash to MCAP, one reader for every log, replay
in Rerun (PX4 NED / FRD). API: :func:`open_log` (-> :class:`FlightLog`), :class:`flatuav.logs.mcap_writer.LogWriter`,
:mod:`flatuav.logs.px4_topics`; each name loads on first use (``flatuav convert`` needs few)."""

from typing import TYPE_CHECKING

from flatuav.lazy import attach

__all__ = ["FlightLog", "LogMessage", "ParameterChange", "TopicInfo", "open_log"]
__getattr__, __dir__ = attach(__name__, __file__)

if TYPE_CHECKING:
    from .flight_log import FlightLog, LogMessage, ParameterChange, TopicInfo
    from .reader import open_log
