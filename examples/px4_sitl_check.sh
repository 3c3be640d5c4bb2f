#!/bin/sh
# Real-PX4 check of `flatuav hil` (see examples/px4_sitl_check.py):
#   PX4_AUTOPILOT_DIR=~/PX4-Autopilot examples/px4_sitl_check.sh
# PX4 must be built first: (cd "$PX4_AUTOPILOT_DIR" && make px4_sitl_default)
set -eu
here="$(cd "$(dirname "$0")" && pwd)"
python="${PYTHON:-$here/../.venv/bin/python}"
cd "$here/.."
exec "$python" examples/px4_sitl_check.py "$@"
