"""Names shared by the converters (writers) and the MCAP reader: metadata, extra channels, schemas.

MCAP produced by ``flatuav convert`` from a ULog:

* topics ``/fmu/out/<uorb_name>`` (instance ``n > 0``: ``/fmu/out/<uorb_name><n>``), schema
  ``px4_msgs/msg/<CamelCase>`` (ros2msg), CDR; channel metadata ``px4.uorb_name``,
  ``px4.instance``, ``px4.format``; log_time = publish_time = ULog ``timestamp`` (µs since boot)
  * 1000, or shifted to UTC with ``--utc``;
* metadata records (all values strings; typed values as Python ``repr``):
  ``ulog.header`` (file version, start timestamp, flags, appended offsets, time base),
  ``ulog.info`` / ``ulog.info_types``, ``ulog.info_multiple`` (JSON lists),
  ``ulog.parameters`` / ``ulog.parameter_types`` (initial values),
  ``ulog.parameters_default.<n>`` (default parameters of bit n: 0 system, 1 current setup),
  ``ulog.formats`` (the ULog ``F`` definitions, JSON), ``flatuav.conversion`` (source file, size,
  problems report, counts);
* channels ``/ulog/parameter_changes`` (``flatuav_msgs/msg/ParameterChange``),
  ``/ulog/logged_messages`` (``flatuav_msgs/msg/LoggedMessage``; ``tagged`` false for ``L``),
  ``/ulog/dropouts`` (``flatuav_msgs/msg/Dropout``).

MCAP recorded by ``flatuav sim`` / ``flatuav hil`` (streamed, flushed about once a second): a
metadata record ``flatuav.recording`` (``recorder``, ``started_utc``, ``complete = "false"``) right
after the header, and at a clean close a second one with ``complete = "true"``, ``stopped_utc``
and ``stop_reason`` (e.g. ``end of run``, ``interrupted by SIGINT``). Only the first one in a file
means the recorder died before closing it (killed, crashed, power lost): every flushed chunk is
still readable, and readers say "incomplete recording".

MCAP from a MAVLink ``.tlog``: one channel per message type ``/mavlink/<MESSAGE_NAME>``, message
encoding ``mavlink``, no schema (payload = the raw MAVLink packet bytes, v1 or v2), log_time =
the tlog's µs UTC timestamp * 1000; metadata ``mavlink.tlog``.
"""

from __future__ import annotations

PARAMETER_CHANGES_TOPIC = "/ulog/parameter_changes"
LOGGED_MESSAGES_TOPIC = "/ulog/logged_messages"
DROPOUTS_TOPIC = "/ulog/dropouts"
MAVLINK_PREFIX = "/mavlink/"

PARAMETER_CHANGE_SCHEMA = "flatuav_msgs/msg/ParameterChange"
LOGGED_MESSAGE_SCHEMA = "flatuav_msgs/msg/LoggedMessage"
DROPOUT_SCHEMA = "flatuav_msgs/msg/Dropout"

EXTRA_SCHEMAS: dict[str, str] = {
    PARAMETER_CHANGE_SCHEMA: (
        "uint64 timestamp  # us since boot (pyulog: last data timestamp before the change)\n"
        "string name\n"
        "string type       # int32_t or float\n"
        "float64 value     # exact for int32 and float32\n"
    ),
    LOGGED_MESSAGE_SCHEMA: (
        "uint64 timestamp  # us since boot\n"
        "uint8 level       # ULog/syslog level as the ASCII digit: 48 '0' EMERGENCY .. 55 '7' DEBUG\n"
        "bool tagged       # true for a tagged ('C') message\n"
        "uint16 tag\n"
        "string text\n"
    ),
    DROPOUT_SCHEMA: (
        "uint64 timestamp  # us since boot (pyulog: last data timestamp before the dropout)\n"
        "uint16 duration_ms\n"
    ),
}

META_HEADER = "ulog.header"
META_INFO = "ulog.info"
META_INFO_TYPES = "ulog.info_types"
META_INFO_MULTIPLE = "ulog.info_multiple"
META_PARAMETERS = "ulog.parameters"
META_PARAMETER_TYPES = "ulog.parameter_types"
META_PARAMETERS_DEFAULT = "ulog.parameters_default."
META_FORMATS = "ulog.formats"
META_CONVERSION = "flatuav.conversion"
META_TLOG = "mavlink.tlog"
META_RECORDING = "flatuav.recording"

#: ULog log level digit -> name (pyulog's ``log_level_str``).
LOG_LEVELS = {48: "EMERGENCY", 49: "ALERT", 50: "CRITICAL", 51: "ERROR", 52: "WARNING",
              53: "NOTICE", 54: "INFO", 55: "DEBUG"}
