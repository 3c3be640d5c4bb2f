"""``flatuav report`` end to end on real PX4 logs (sample_data), through logs.open_log."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from flatuav.cli import main
from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, save_plan

SITL = "ulog/px4sih__mission_offboard.ulg"


def _pyulog(path: Path, topic: str) -> dict[str, np.ndarray]:
    return ULog(str(path), message_name_filter_list=[topic]).get_dataset(topic).data


def test_report_page_is_self_contained_with_four_figures(sitl_report):
    _, files, _ = sitl_report
    page = files.html.read_text()
    assert page.count('src="data:image/png;base64,') == 4
    assert "<script" not in page.lower()
    for attr in ('src="http', "src='http", 'href="http', "url(http", "@import"):
        assert attr not in page
    assert "Content-Security-Policy" in page
    for section in ("Fig. 16", "Fig. 17", "Fig. 18", "Fig. 19", "Logged messages", "Parameters",
                    "Armed by external command", "v1.14.3"):
        assert section in page


def test_figures_written_as_png_and_svg(sitl_report):
    _, files, out = sitl_report
    pngs = sorted((out / "figs").glob("*.png"))
    svgs = sorted((out / "figs").glob("*.svg"))
    assert [p.stem for p in pngs] == [p.stem for p in svgs]
    assert len(pngs) == 4
    for p in pngs:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for s in svgs:
        assert ET.parse(s).getroot().tag.endswith("svg")


def test_summary_matches_an_independent_pyulog_reading(sitl_report, sample_data):
    an, files, _ = sitl_report
    doc = json.loads(files.json.read_text())
    names = [p["name"] for p in doc["phases"] if p["armed"]]
    assert "Mission" in names and "Offboard" in names
    assert doc["window_reason"] == "Offboard phase"
    st = _pyulog(sample_data / SITL, "vehicle_status")
    t_arm = st["timestamp"][np.flatnonzero(st["arming_state"] == 2)[0]] / 1e6
    lpos = _pyulog(sample_data / SITL, "vehicle_local_position")
    t = lpos["timestamp"] / 1e6
    z0 = lpos["z"][np.flatnonzero(t >= t_arm)[0]]
    assert doc["summary"]["max_height_m"] == pytest.approx(float(np.max(z0 - lpos["z"])), abs=1e-4)
    land = _pyulog(sample_data / SITL, "vehicle_land_detected")
    tl, landed = land["timestamp"] / 1e6, land["landed"].astype(bool)
    takeoff = tl[np.flatnonzero(~landed)[0]]
    touchdown = tl[np.flatnonzero(landed & (tl > takeoff))[0]]
    assert doc["summary"]["flight_time_s"] == pytest.approx(touchdown - takeoff, abs=1e-6)


def _plan_from_log(sample_data: Path, east_offset_m: float, t_start: float, t_end: float,
                   frame: str = "NED") -> Plan:
    """A plan that is the flown Mission path itself, shifted east (independent of analysis/)."""
    lpos = _pyulog(sample_data / SITL, "vehicle_local_position")
    t = lpos["timestamp"] / 1e6
    plan_t = np.arange(0.0, t_end - t_start, 0.02)
    samples = {c: np.zeros(len(plan_t)) for c in REQUIRED_COLUMNS}
    samples["t"] = plan_t
    for c in ("x", "y", "z", "vx", "vy", "vz"):
        samples[c] = np.interp(plan_t + t_start, t, lpos[c].astype(float))
    samples["y"] = samples["y"] + east_offset_m
    mid = len(plan_t) // 2
    task = {"grip_point": [samples["x"][mid], samples["y"][mid], samples["z"][mid]],
            "grip_time_s": float(plan_t[mid]),
            "obstacles": [{"kind": "cylinder", "center": [8.0, 8.0], "radius_m": 1.0,
                           "z_min": -8.0, "z_max": 0.0}],
            "limits": {"speed_m_s": 20.0, "climb_rate_m_s": 10.0, "descent_rate_m_s": 10.0}}
    return Plan(samples=samples, frame=frame, task=task)


def _mission_window(sample_data: Path) -> tuple[float, float]:
    st = _pyulog(sample_data / SITL, "vehicle_status")
    ts, nav = st["timestamp"] / 1e6, st["nav_state"]
    i = np.flatnonzero(nav == 3)
    return float(ts[i[0]]), float(ts[i[-1]])


def test_tracking_recovers_a_known_offset_through_the_cli(sample_data, tmp_path, capsys):
    t0, t1 = _mission_window(sample_data)
    plan_path = save_plan(_plan_from_log(sample_data, 0.4, t0, t1), tmp_path / "PLAN.json")
    code = main(["report", str(sample_data / SITL), "--plan", str(plan_path), "--offset",
                 str(t0), "-o", str(tmp_path / "r.html"), "--json", str(tmp_path / "s.json")])
    assert code == 0, capsys.readouterr().err
    doc = json.loads((tmp_path / "s.json").read_text())
    tr = doc["tracking"]
    assert tr["time_aligned_rms_m"] == pytest.approx(0.4, abs=0.01)
    assert tr["per_axis_rms_m"][1] == pytest.approx(0.4, abs=0.01)
    assert tr["cross_track_max_m"] <= 0.4 + 0.01
    assert doc["window_reason"] == "plan window"
    verdicts = {v["name"]: v for v in doc["verdicts"]}
    assert verdicts["speed |v|"]["verdict"] == "PASS"
    assert verdicts["speed |v|"]["source"] == "PLAN.json task.limits.speed_m_s"
    assert "plan" in doc and doc["plan"]["t0_s"] == pytest.approx(t0)
    page = (tmp_path / "r.html").read_text()
    assert "cross-track" in page and "given offset" in page


def test_plan_not_overlapping_reports_and_a_plan_in_another_frame_is_refused(sample_data, tmp_path, capsys):
    t0, t1 = _mission_window(sample_data)
    plan_path = save_plan(_plan_from_log(sample_data, 0.0, t0, t1), tmp_path / "PLAN.json")
    assert main(["report", str(sample_data / SITL), "--plan", str(plan_path), "--offset", "5000",
                 "-o", str(tmp_path / "late.html"), "--json", str(tmp_path / "late.json")]) == 0
    late = json.loads((tmp_path / "late.json").read_text())
    assert late["tracking"] is None
    assert any("does not overlap the flight" in n for n in late["notes"])
    assert "does not overlap the flight" in (tmp_path / "late.html").read_text()
    # a plan in another frame is refused up front (no reader converts; it must not pass as NED)
    doc = json.loads(plan_path.read_text())
    doc["frame"] = "body"
    odd = tmp_path / "odd.json"
    odd.write_text(json.dumps(doc))
    assert main(["report", str(sample_data / SITL), "--plan", str(odd), "-o",
                 str(tmp_path / "odd.html"), "--json", str(tmp_path / "odd.json.out")]) == 2
    assert f"{odd}: frame is 'body', accepted: 'NED'" in capsys.readouterr().err
    assert not (tmp_path / "odd.html").exists()


def test_log_without_position_or_attitude_names_what_is_missing(sample_data, tmp_path):
    log = sample_data / "ulog/yulelog__trig_stats.ulg"  # a real ULog with no flight topics
    assert main(["report", str(log), "-o", str(tmp_path / "r.html"), "--json",
                 str(tmp_path / "s.json")]) == 0
    doc = json.loads((tmp_path / "s.json").read_text())
    text = " ".join(doc["notes"])
    for topic in ("vehicle_local_position", "vehicle_attitude", "vehicle_status"):
        assert topic in text
    assert doc["attitude"] is None and doc["velocity"] is None
    page = (tmp_path / "r.html").read_text()
    assert page.count("data:image/png;base64,") == 4  # figures degrade to notes, still drawn
    assert "no vehicle_local_position in this log" not in page  # the note is in the image


def test_not_a_log_is_one_line_and_exit_2(tmp_path, capsys):
    bogus = tmp_path / "notes.ulg"
    bogus.write_text("this is not a flight log\n")
    assert main(["report", str(bogus), "-o", str(tmp_path / "r.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "notes.ulg" in err and "Traceback" not in err
    assert not (tmp_path / "r.html").exists()
    assert main(["report", str(tmp_path / "missing.ulg"), "-o", str(tmp_path / "r.html")]) == 2


def test_a_truth_log_without_ground_truth_is_one_line_and_exit_2(sample_data, tmp_path, capsys):
    """--truth takes the plant's ground truth from another log of the flight (flatuav hil's MCAP
    beside PX4's ULog; the real pair is in tests/hil/test_px4_hil_real.py): a log without one,
    or folder mode, is refused before anything is written."""
    no_truth = sample_data / "ulog/yulelog__trig_stats.ulg"
    out = tmp_path / "r.html"
    assert main(["report", str(sample_data / SITL), "--truth", str(no_truth), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert f"--truth {no_truth}: no ground truth in it" in err and not out.exists()
    assert main(["report", str(sample_data / "ulog"), "--truth", str(no_truth), "-o",
                 str(tmp_path / "folder")]) == 2
    assert "--truth take one file" in capsys.readouterr().err


def test_folder_mode_reports_each_log_and_writes_an_index(sample_data, tmp_path, capsys):
    src = tmp_path / "logs"
    src.mkdir()
    for name in ("roboto__test.ulg", "foxmcap__test_ulog.ulg"):
        (src / name).symlink_to(sample_data / "ulog" / name)
    (src / "broken.ulg").write_bytes(b"ULog\x01\x12\x35\x01" + bytes(3))
    out = tmp_path / "out"
    # one unreadable log: every other one is reported, then exit 2 with a summary table
    assert main(["report", str(src), "-o", str(out), "-j", "2"]) == 2
    captured = capsys.readouterr()
    err = [line for line in captured.err.splitlines() if line.startswith("error:")]
    assert err == ["error: 1 of 3 logs not reported (1 unreadable, 0 failed): broken.ulg; the other 2 "
                   f"reports and index.html are in {out}"]
    rows = {line.split("│")[1].strip(): line.split("│")[2].strip()
            for line in captured.out.splitlines() if line.count("│") >= 3}
    assert rows["broken.ulg"] == "unreadable"
    assert rows["roboto__test.ulg"] == rows["foxmcap__test_ulog.ulg"] == "done"
    index = (out / "index.html").read_text()
    assert 'href="roboto__test_ulg.html"' in index and 'href="foxmcap__test_ulog_ulg.html"' in index
    assert "broken.ulg" in index and 'class="FAIL"' in index
    import pyarrow.parquet as pq

    logs = pq.read_table(out / "logs.parquet").to_pandas().set_index("log")  # beside index.html
    assert list(logs.index) == ["broken.ulg", "foxmcap__test_ulog.ulg", "roboto__test.ulg"]
    assert logs.loc["broken.ulg", "status"] == "unreadable" and logs.loc["broken.ulg", "error"]
    for stem in ("roboto__test_ulg", "foxmcap__test_ulog_ulg"):
        assert (out / f"{stem}.html").stat().st_size > 10_000
        doc = json.loads((out / f"{stem}.json").read_text())
        assert doc["log"].endswith(".ulg")
        row = logs.loc[doc["log"]]  # one row per log with its SUMMARY.json numbers
        assert row["report"] == f"{stem}.html" and row["status"] == "done"
        for key in ("duration_s", "flight_time_s", "max_tilt_deg", "distance_m"):
            assert row[f"summary.{key}"] == pytest.approx(doc["summary"][key], nan_ok=True)
        assert row["verdicts_failed"] == sum(v["verdict"] == "FAIL" for v in doc["verdicts"])
    # roboto's log has 1 ERROR, 5 WARNING, 8 INFO messages: errors first, then warnings
    page = (out / "roboto__test_ulg.html").read_text()
    section = page[page.index("<h2>Logged messages</h2>"):page.index("<h2>Parameters</h2>")]
    levels = re.findall(r'class="lvl-([A-Z]+)"', section)
    assert levels == ["ERROR"] + ["WARNING"] * 5 + ["INFO"] * 8
    assert "1 warnings or worse" not in section and "6 warnings or worse" in section


def test_damaged_log_reports_what_the_reader_skipped(sample_data, tmp_path):
    log = sample_data / "ulog/pxrs__corrupt_actuator_armed_wrong_size.ulg"
    # its writer left the tail as zero bytes, inside the message whose 3-byte header precedes them
    data = log.read_bytes()
    damaged_from = len(data.rstrip(b"\0")) - 3
    assert main(["report", str(log), "-o", str(tmp_path / "r.html"), "--json",
                 str(tmp_path / "s.json")]) == 0
    doc = json.loads((tmp_path / "s.json").read_text())
    reader_notes = [n for n in doc["notes"] if n.startswith("reader: ")]
    # the resyncing ULog walk: damage from that message to the end of the file
    assert any(f"@{damaged_from} damaged bytes skipped" in n and f": {len(data) - damaged_from} bytes" in n
               for n in reader_notes), reader_notes
    assert doc["summary"]["duration_s"] > 10  # the intact part before the damage is reported
    assert f"@{damaged_from}" in (tmp_path / "r.html").read_text()


def test_folder_mode_sends_a_large_log_to_its_worker_without_a_dask_warning(sample_data, tmp_path, capfd):
    """A 14.6 MB log embedded in the task graph made Dask print "UserWarning: Sending large graph
    of size 13.91 MiB" in the middle of the report's output; it is scattered to the worker now."""
    import warnings

    src = tmp_path / "logs"
    src.mkdir()
    (src / "flight.ulg").symlink_to(sample_data / "ulog" / "px4sih__mission_offboard.ulg")
    out = tmp_path / "out"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["report", str(src), "-o", str(out), "-j", "1"]) == 0
    captured = capfd.readouterr()
    assert not [w for w in caught if "large graph" in str(w.message)], [str(w.message) for w in caught]
    assert "large graph" not in captured.err and "Warning" not in captured.err, captured.err
    assert "flight.ulg" in (out / "index.html").read_text() and (out / "flight_ulg.html").is_file()
