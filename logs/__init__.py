"""Flight logs: ULog and tlog to MCAP, one reader for every log, replay in Rerun.

Public API: :func:`open_log` (-> :class:`FlightLog`), :class:`flatuav.logs.mcap_writer.LogWriter`,
:mod:`flatuav.logs.px4_topics`.
"""

from .reader import FlightLog, TopicInfo, open_log

__all__ = ["FlightLog", "TopicInfo", "open_log"]
