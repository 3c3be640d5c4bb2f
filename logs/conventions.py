"""Names shared by the converters (writers) and the MCAP reader: metadata, extra channels, schemas.
The MCAP layout they make (topics, metadata, time base; frames as PX4's) is documented in
docs/reference/file-formats.md.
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
#: Metadata of an MCAP converted from an ArduPilot DataFlash log (:mod:`flatuav.logs.dataflash`).
META_DATAFLASH = "dataflash.log"
#: Metadata of a streamed recording (``flatuav sim`` / ``hil``): written with ``complete = "false"``
#: (plus ``recorder``, ``started_utc``) right after the header, and again at a clean close with
#: ``complete = "true"``, ``stopped_utc`` and ``stop_reason``. Only the first one in a file means the
#: recorder died before closing it: every flushed chunk is still readable ("incomplete recording").
META_RECORDING = "flatuav.recording"

#: ULog log level digit -> name (pyulog's ``log_level_str``).
LOG_LEVELS = {48: "EMERGENCY", 49: "ALERT", 50: "CRITICAL", 51: "ERROR", 52: "WARNING",
              53: "NOTICE", 54: "INFO", 55: "DEBUG"}
