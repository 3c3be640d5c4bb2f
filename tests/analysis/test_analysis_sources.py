"""The report from every source the reader takes: a ULog converted to MCAP (logs.ulog_to_mcap),
a synthetic ``ros2 bag``-style px4_msgs MCAP (written with mcap_ros2's own writer, not recorded;
/fmu/out/ topics, no flatuav metadata) and the simulator's MCAP (a plan flown by hil.paper_sim, written by
hil.sim_log)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from mcap_ros2.writer import Writer as Ros2Writer
from pyulog import ULog

from flatuav.analysis.report import make_report
from flatuav.logs.cdr import ros2msg_text
from flatuav.logs.px4_topics import PX4_FORMATS, camel_case
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, save_plan

SITL = "ulog/px4sih__mission_offboard.ulg"


@pytest.fixture(scope="module")
def direct(sitl_report):
    return json.loads(sitl_report[1].json.read_text())


def test_converted_ulog_reports_the_same_numbers(sample_data, tmp_path, direct):
    from flatuav.logs.ulog_to_mcap import convert_ulog

    mcap = tmp_path / "flight.mcap"
    convert_ulog(sample_data / SITL, mcap)
    make_report(mcap, tmp_path / "r.html", json_path=tmp_path / "s.json")
    conv = json.loads((tmp_path / "s.json").read_text())
    for key in ("duration_s", "flight_time_s", "distance_m", "max_tilt_deg", "max_height_m",
                "max_speed_m_s", "firmware", "vehicle"):
        assert conv["summary"][key] == pytest.approx(direct["summary"][key]), key
    assert conv["phases"] == direct["phases"]
    assert [v["value"] for v in conv["verdicts"]] == pytest.approx(
        [v["value"] for v in direct["verdicts"]])


def _ros_message(fields, data, i):
    msg = {}
    for _type, size, name in fields:
        if name.startswith("_padding"):
            continue
        if size:
            msg[name] = [data[f"{name}[{k}]"][i].item() for k in range(size)]
        else:
            msg[name] = data[name][i].item()
    return msg


def test_ros2_bag_mcap_of_px4_topics(sample_data, tmp_path, direct):
    topics = ("vehicle_attitude", "vehicle_local_position", "vehicle_status",
              "vehicle_land_detected")
    ulog = ULog(str(sample_data / SITL), message_name_filter_list=list(topics))
    path = tmp_path / "rosbag2.mcap"
    with path.open("wb") as f:
        writer = Ros2Writer(f)
        for name in topics:
            fields = PX4_FORMATS[name]
            schema = writer.register_msgdef(f"px4_msgs/msg/{camel_case(name)}",
                                            ros2msg_text(name, PX4_FORMATS))
            data = ulog.get_dataset(name).data
            step = 5 if len(data["timestamp"]) > 1000 else 1  # keep the test quick
            for i in range(0, len(data["timestamp"]), step):
                stamp_ns = int(data["timestamp"][i]) * 1000
                writer.write_message(f"/fmu/out/{name}", schema, _ros_message(fields, data, i),
                                     log_time=stamp_ns, publish_time=stamp_ns)
        writer.finish()
    an, _ = make_report(path, tmp_path / "r.html", json_path=tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    assert [p["name"] for p in doc["phases"]] == [p["name"] for p in direct["phases"]]
    assert doc["summary"]["flight_time_s"] == pytest.approx(direct["summary"]["flight_time_s"])
    assert doc["summary"]["max_height_m"] == pytest.approx(direct["summary"]["max_height_m"],
                                                           abs=0.05)
    assert doc["attitude"]["max_tilt_deg"] == pytest.approx(direct["attitude"]["max_tilt_deg"],
                                                            abs=3.0)
    assert any("vehicle_attitude_setpoint" in n for n in doc["notes"])  # not in this bag
    assert "Fig. 19" in (tmp_path / "r.html").read_text()


def test_simulator_mcap_of_a_flown_plan(tmp_path):
    from flatuav.hil.paper_sim import PaperSim, plan_setpoints
    from flatuav.hil.sim_log import write_run_mcap

    duration = 6.0
    t = np.arange(0.0, duration + 1e-9, 0.02)
    s = t / duration
    samples = {c: np.zeros(len(t)) for c in REQUIRED_COLUMNS}
    samples.update(t=t, x=5.0 * (10 * s**3 - 15 * s**4 + 6 * s**5),  # minimum-jerk 5 m north
                   vx=5.0 * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration,
                   ax=5.0 * (60 * s - 180 * s**2 + 120 * s**3) / duration**2,
                   z=np.full(len(t), -5.0))
    plan = Plan(samples=samples, task={"grip_point": [2.5, 0.0, -5.0], "grip_time_s": 3.0,
                                       "limits": {"speed_m_s": 4.0, "climb_rate_m_s": 2.0,
                                                  "descent_rate_m_s": 1.0}})
    plan_path = save_plan(plan, tmp_path / "PLAN.json")
    sim = PaperSim()
    setpoints, start = plan_setpoints(plan.samples)
    run = sim.run("smpid", setpoints, position_ned_m=start)
    log = write_run_mcap(tmp_path / "sim.mcap", run, sim.prm)
    an, files = make_report(log, tmp_path / "r.html", plan_path, json_path=tmp_path / "s.json")
    doc = json.loads(files.json.read_text())
    assert doc["plan"]["t0_reason"].startswith("log start")
    tr = doc["tracking"]
    assert tr["samples"] > 250
    # the simulated vehicle follows a gentle 5 m move: centimetres, and along the path
    assert tr["time_aligned_rms_m"] < 0.2
    assert tr["cross_track_max_m"] <= tr["time_aligned_max_m"] + 1e-9
    names = [v["name"] for v in doc["verdicts"]]
    assert names[:3] == ["roll deviation", "pitch deviation", "yaw deviation"]
    assert {"climb rate (-vz)", "descent rate (vz)", "speed |v|"} <= set(names)
    assert any("vehicle_status" in n for n in doc["notes"])


def test_tlog_of_the_same_flight_gets_phases_from_heartbeat(sample_data, tmp_path, direct):
    tlog = sample_data / "tlog/px4_sih_mission.tlog"  # PX4's GCS stream of the SITL flight
    make_report(tlog, tmp_path / "r.html", json_path=tmp_path / "s.json")
    doc = json.loads((tmp_path / "s.json").read_text())
    def main_phases(phases):  # long armed phases, repeats merged (heartbeats come at 1 Hz)
        names = [p["name"] for p in phases if p["armed"] and p["end_s"] - p["start_s"] > 2.0]
        return [n for i, n in enumerate(names) if i == 0 or names[i - 1] != n]

    assert main_phases(doc["phases"]) == main_phases(direct["phases"]) == [
        "Mission", "Offboard", "Land"]
    assert doc["window_reason"] == "Offboard phase"
    assert doc["summary"]["max_height_m"] == pytest.approx(direct["summary"]["max_height_m"], abs=0.6)
    assert doc["vehicle_choice"] == "vehicle: system 1 (PX4 quadrotor, component 1), the only vehicle"
