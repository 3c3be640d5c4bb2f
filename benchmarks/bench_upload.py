"""Mission upload/read-back time and offboard stream timing (firmware_bridge.upload/offboard).

1. Upload + download of a mission of N items to the built-in vehicle (``hil.vehicle``, UDP on
   127.0.0.1, real time): flatuav's path (MAVSDK 4.x ``mission_raw``) against pymavlink driving
   the mission protocol by hand (MISSION_COUNT / REQUEST_INT / ITEM_INT / ACK, as MAVProxy does).
2. A 50 Hz setpoint schedule held for 5 s: :func:`flatuav.firmware_bridge.offboard.run_stream` (absolute
   schedule, sleep then spin) against the usual ``time.sleep(1 / 50)`` loop of the MAVSDK
   examples; lateness against the ideal schedule and the achieved rate.

Run: ``.venv/bin/python -m benchmarks.run --only upload --write BENCHMARKS.md``.
"""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "firmware"))


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _items(n: int):
    from export_plan_factory import HOME

    from flatuav.firmware_bridge.mission import MissionItem

    lat0, lon0 = int(HOME["lat_deg"] * 1e7), int(HOME["lon_deg"] * 1e7)
    items = [MissionItem(0, 3, 22, 1, 1, 0, 0, 0, float("nan"), lat0, lon0, 2.0)]
    for k in range(1, n):
        items.append(MissionItem(k, 3, 16, 0, 1, 0, 0.3, 0, 0, lat0 + 10 * k, lon0 + (k % 7) * 10, 2.0 + 0.01 * k))
    return items


def _mavsdk_round_trip(items, url: str) -> float:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    from flatuav.firmware_bridge.qgc_mavsdk import to_mavsdk_items

    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    sdk.add_any_connection(url)
    system = sdk.first_autopilot(10.0)
    plugin = MissionRaw(system)
    start = time.perf_counter()
    plugin.upload_mission(to_mavsdk_items(items))
    back = plugin.download_mission()
    elapsed = time.perf_counter() - start
    sdk.destroy()
    assert len(back) == len(items)
    return elapsed


def _pymavlink_round_trip(items, port: int) -> float:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245)
    conn.wait_heartbeat(timeout=10)
    m = conn.mav
    start = time.perf_counter()
    m.mission_count_send(1, 1, len(items), 0)
    while True:
        msg = conn.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=5)
        if msg is None:
            raise RuntimeError("pymavlink upload timed out")
        if msg.get_type() == "MISSION_ACK":
            break
        it = items[msg.seq]
        m.mission_item_int_send(1, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)  # fmt: skip
    m.mission_request_list_send(1, 1, 0)
    count = conn.recv_match(type="MISSION_COUNT", blocking=True, timeout=5).count
    got = 0
    for seq in range(count):
        m.mission_request_int_send(1, 1, seq, 0)
        if conn.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=5) is not None:
            got += 1
    m.mission_ack_send(1, 1, 0, 0)
    elapsed = time.perf_counter() - start
    conn.close()
    assert got == len(items)
    return elapsed


def _naive_stream(n: int, period: float) -> tuple[np.ndarray, np.ndarray]:
    sent = np.zeros(n)
    start = time.perf_counter()
    for i in range(n):
        sent[i] = time.perf_counter()
        time.sleep(period)
    return sent, start + np.arange(n) * period


def run() -> str:
    """The Markdown section for BENCHMARKS.md."""
    from flatuav.firmware_bridge.offboard import OffboardStream, jitter_stats, run_stream
    from flatuav.hil.vehicle import BuiltinVehicle, VehicleConfig

    rows = []
    for n in (20, 200, 1000):
        items = _items(n)
        times = {}
        for tool in ("mavsdk", "pymavlink"):
            port = _free_port()
            vehicle = BuiltinVehicle(VehicleConfig(api_local_port=0, gcs_local_port=None,
                                                   api_remote=("127.0.0.1", port))).start()  # fmt: skip
            try:
                times[tool] = (_mavsdk_round_trip(items, f"udpin://127.0.0.1:{port}") if tool == "mavsdk"
                               else _pymavlink_round_trip(items, port))  # fmt: skip
            finally:
                vehicle.stop()
        rows.append(f"| {n} | {times['mavsdk'] * 1e3:.0f} | {times['pymavlink'] * 1e3:.0f} |")

    n, period = 250, 0.02
    stream = OffboardStream(np.arange(n) * period, np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n))
    ours = run_stream(stream, lambda i: None)
    sent, sched = _naive_stream(n, period)
    naive = jitter_stats(sent, sched, period)
    drift_ours = ours.mean_interval_ms * (n - 1) - (n - 1) * period * 1e3
    drift_naive = naive.mean_interval_ms * (n - 1) - (n - 1) * period * 1e3
    return "\n".join([
        "Mission upload and offboard timing (firmware_bridge). Upload + download of N mission items to the built-in vehicle (real time, UDP 127.0.0.1), ms:",
        "",
        "| items | flatuav (MAVSDK 4.x mission_raw) | pymavlink, protocol by hand |",
        "|---:|---:|---:|",
        *rows,
        "",
        f"A 50 Hz schedule for {n * period:.0f} s (lateness against the ideal schedule):",
        "",
        "| loop | mean interval ms | interval std ms | lateness p99 ms | lateness max ms | drift after 5 s ms |",
        "|---|---:|---:|---:|---:|---:|",
        f"| flatuav `run_stream` (absolute schedule) | {ours.mean_interval_ms:.3f} | {ours.std_interval_ms:.3f} | "
        f"{ours.p99_late_ms:.3f} | {ours.max_late_ms:.3f} | {drift_ours:.1f} |",
        f"| `time.sleep(1/50)` loop | {naive.mean_interval_ms:.3f} | {naive.std_interval_ms:.3f} | "
        f"{naive.p99_late_ms:.3f} | {naive.max_late_ms:.3f} | {drift_naive:.1f} |",
    ])


if __name__ == "__main__":
    print(run())
