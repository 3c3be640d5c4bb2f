"""Flight logs: ULog and tlog to MCAP, one reader for every log, replay in Rerun.

Public API: :func:`open_log` (-> :class:`FlightLog`), :class:`logs.mcap_writer.LogWriter`,
:mod:`logs.px4_topics`.
"""

from logs.reader import FlightLog, TopicInfo, open_log

__all__ = ["FlightLog", "TopicInfo", "open_log"]
