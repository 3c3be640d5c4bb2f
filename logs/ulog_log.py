"""FlightLog of a PX4 ULog file, on top of :class:`flatuav.logs.ulog_file.UlogFile` (lazy decoding)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .conventions import LOG_LEVELS
from .flight_log import FlightLog, LogMessage, ParameterChange, TopicInfo, rate_hz
from .timestamps import PLAUSIBLE_SPAN_US, spikes
from .ulog_file import UlogFile


class UlogFlightLog(FlightLog):
    """A ULog opened for reading; ``ulog_file`` gives the raw index and pyulog object."""

    ulog_file: UlogFile

    @classmethod
    def open(cls, path: Path) -> UlogFlightLog:
        """Index the ULog (one pass over the message headers); decode nothing yet."""
        ulog_file = UlogFile(path)
        ulog = ulog_file.ulog
        topics = []
        first, last = [], []
        latest = np.uint64(int(ulog.start_timestamp) + PLAUSIBLE_SPAN_US)
        for dataset in ulog_file.datasets:
            stamps = dataset.timestamps  # damaged ones (implausible, spikes) left out of the span
            stamps = stamps[(stamps <= latest) & ~spikes(stamps)] if len(stamps) else stamps
            lo, hi = (float(stamps.min()), float(stamps.max())) if len(stamps) else (0.0, 0.0)
            if len(stamps):
                first.append(lo)
                last.append(hi)
            topics.append(TopicInfo(dataset.name, dataset.multi_id, dataset.count,
                                    rate_hz(dataset.count, lo, hi),
                                    dataset.name, dataset.name))
        log = cls(path=Path(path), format="ulog", topics=topics)
        log.ulog_file = ulog_file
        log.parameters = dict(ulog.initial_parameters)
        log.changed_parameters = [ParameterChange(time_us / 1e6, name, value)
                                  for time_us, name, value in ulog.changed_parameters]
        log.logged_messages = ulog_logged_messages(ulog)
        log.info = dict(ulog.msg_info_dict)
        log.info["start_timestamp_us"] = ulog.start_timestamp
        log.duration_s = (max(last) - min(first)) / 1e6 if first else 0.0
        log.problems = [str(p) for p in ulog_file.problems]
        return log

    def _columns(self, topic: str, instance: int) -> dict[str, np.ndarray]:
        dataset = self.ulog_file.dataset(topic, instance)
        array = self.ulog_file.decode(dataset)
        bools = {f.field_name for f in dataset.subscription.field_data if f.type_str == "bool"}
        return {name: (array[name].astype(bool) if name in bools else array[name])
                for name in array.dtype.names}


def ulog_logged_messages(ulog) -> list[LogMessage]:
    """Logged (``L``) and tagged (``C``) messages of a pyulog object, sorted by time."""
    rows = [(m.timestamp, m.log_level, -1, m.message) for m in ulog.logged_messages]
    for tag, items in ulog.logged_messages_tagged.items():
        rows.extend((m.timestamp, m.log_level, int(tag), m.message) for m in items)
    rows.sort(key=lambda r: r[0])
    return [LogMessage(float(time_us) / 1e6, LOG_LEVELS.get(level, "UNKNOWN"), tag, text)
            for time_us, level, tag, text in rows]
