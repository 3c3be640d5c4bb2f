"""ArduPilot DataFlash logs (.bin, .log text dumps): read through pymavlink's DFReader as a
FlightLog, the same uORB topics as a ULog, convert, report, replay, damage.

Real logs of other people's ArduCopters (../shared/data/mavlink, MANIFEST.tsv: sources, licences,
counts); numbers are compared with the MANIFEST and with pymavlink's DFReader reading the same
file itself. Damaged copies are made in tmp (never in the repository).
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from pymavlink import DFReader

from flatuav import logs
from flatuav.cli import main
from flatuav.frames import quaternion_to_euler
from flatuav.logs.flight_modes import ARDUPILOT_NAV_STATE

REPO = Path(__file__).resolve().parents[2]
DOCS = REPO / "docs" / "reference" / "mavlink-and-ardupilot-logs.md"
BIN = ("apdiag__log_0036_mechanical_failure.bin", "apdiag__sample.bin",
       "bomav__00000-2021-12-02_13-34-15.bin", "diaven__sample01.bin", "dklatd__log171.bin")
TEXT = "aplogan__mechanical_fail.log"


def manifest(sample_data: Path) -> dict[str, dict[str, str]]:
    with (sample_data / "mavlink" / "MANIFEST.tsv").open() as handle:
        return {row["filename"]: row for row in csv.DictReader(handle, delimiter="\t")}


def manifest_counts(row: dict[str, str]) -> dict[str, int]:
    """``91530 msgs/37 types, ATT 2383, MODE 3, PARM 491`` -> counts."""
    what = row["what"]
    total, types = re.search(r"(\d+) msgs/(\d+) types", what).groups()
    out = {"msgs": int(total), "types": int(types)}
    out.update({k: int(v) for k, v in re.findall(r"\b(ATT|MODE|PARM) (\d+)", what)})
    return out


def dfreader_messages(path: Path) -> list:
    """Every message pymavlink's DFReader itself reads (its prints silenced)."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        reader = (DFReader.DFReader_text(str(path)) if path.suffix == ".log"
                  else DFReader.DFReader_binary(str(path)))
        out = []
        while (message := reader.recv_msg()) is not None:
            out.append(message)
    return out


@pytest.mark.parametrize("name", [*BIN, TEXT])
def test_counts_match_the_manifest_and_the_vehicle_is_named(sample_data, name):
    path = sample_data / "mavlink" / name
    row = manifest(sample_data)[name]
    counts = manifest_counts(row)
    log = logs.open_log(path)
    assert log.format == "dataflash"
    assert log.data.records == counts["msgs"]
    assert len(log.data.formats) == counts["types"]
    for message in ("ATT", "MODE", "PARM"):
        have = sum(t.count for t in log.topics if t.name == message)
        assert have == counts.get(message, 0), message
    firmware = re.search(r"fw (.*?) on|fw (.*?);", row["what"])
    version = next(g for g in firmware.groups() if g) if firmware else row["what"].split(";")[0]
    assert log.info["firmware"].startswith(version.split(" (")[0].removeprefix("fw ")), row["what"]
    assert log.info["vehicle"] == "ArduPilot Copter quadrotor"
    modes = set(re.search(r"modes ([A-Z_/]+)", row["what"]).group(1).split("/"))
    assert set(log.frame("vehicle_status")["flight_mode"]) == modes


@pytest.mark.parametrize("name", ["bomav__00000-2021-12-02_13-34-15.bin", TEXT])
def test_values_equal_dfreaders_own_reading(sample_data, name):
    path = sample_data / "mavlink" / name
    log = logs.open_log(path)
    theirs: dict[tuple[str, int], list] = defaultdict(list)
    for message in dfreader_messages(path):
        field = message.fmt.instance_field
        instance = int(getattr(message, field)) if field else 0
        theirs[(message.get_type(), instance)].append(message)
    if name == "bomav__00000-2021-12-02_13-34-15.bin":  # DFReader also drops the cut-off record
        assert any("truncated: the last record (MODE)" in p for p in log.problems)
    assert {k: len(v) for k, v in theirs.items()} == {(t.name, t.instance): t.count
                                                     for t in log.topics if t.name.isupper()}
    for key, messages in theirs.items():
        frame = log.frame(*key)
        for column in messages[0].fmt.columns:
            expected = [getattr(m, column) for m in messages]
            got = frame[column].tolist()
            if isinstance(expected[0], float):
                assert np.allclose(got, expected, equal_nan=True), (key, column)
            else:
                assert [str(v) for v in got] == [str(v) for v in expected], (key, column)
        if "TimeUS" in messages[0].fmt.columns:
            assert np.array_equal(frame.index.to_numpy() * 1e6, frame["TimeUS"].to_numpy())


def test_uorb_topics_in_px4_frames_and_units(sample_data):
    log = logs.open_log(sample_data / "mavlink" / "apdiag__sample.bin")
    att, raw = log.frame("vehicle_attitude"), log.frame("ATT")
    rpy = np.degrees(quaternion_to_euler(att[[f"q[{i}]" for i in range(4)]].to_numpy(float)))
    assert np.allclose(rpy[:, 0], raw["Roll"], atol=1e-3)  # ATT is in degrees, yaw 0..360
    assert np.allclose(np.mod(rpy[:, 2], 360), raw["Yaw"], atol=1e-3)
    rates, rate = log.frame("vehicle_angular_velocity"), log.frame("RATE")
    assert np.allclose(np.degrees(rates["xyz[1]"]), rate["P"], atol=1e-4)  # deg/s -> rad/s
    lpos, ekf = log.frame("vehicle_local_position"), log.frame("NKF1")
    assert np.array_equal(lpos["z"].to_numpy(), ekf["PD"].to_numpy(np.float32))
    assert lpos["ref_lat"].iloc[0] == pytest.approx(42.2923888)  # ORGN Type 0, the EKF origin
    # PSC of ArduCopter 3.6 is in cm (its FMTU says so): the setpoint is in m
    sp, psc = log.frame("vehicle_local_position_setpoint"), log.frame("PSC")
    assert log.context.unit("PSC", "TPX") == "cm"
    assert np.allclose(sp["x"], psc["TPX"] / 100, atol=1e-5)
    assert np.allclose(np.interp(sp.index, lpos.index, lpos["x"]), sp["x"], atol=1.5)
    imu = log.frame("sensor_accel", 1)  # IMU2 of this older log is instance 1
    assert np.median(imu["z"]) == pytest.approx(-9.8, abs=0.3)  # FRD: -g on z at rest
    status = log.frame("vehicle_status")
    assert {(m, n) for m, n in zip(status["flight_mode"], status["nav_state"], strict=True)} == {
        ("STABILIZE", 15), ("AUTO", 3), ("LAND", 18)}
    old = logs.open_log(sample_data / "mavlink" / "dklatd__log171.bin")  # ArduCopter 3.3
    volts = old.frame("battery_status")["voltage_v"].to_numpy()
    assert np.allclose(volts, old.frame("CURR")["Volt"].to_numpy() / 100, atol=1e-4)  # centivolts
    assert 14.0 < np.median(volts) < 17.0  # a 4S battery


def test_modes_as_pymavlink_names_them_and_as_the_docs_relate_them(sample_data):
    for name in ("apdiag__sample.bin", "dklatd__log171.bin", TEXT):
        path = sample_data / "mavlink" / name
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            reader = (DFReader.DFReader_text(str(path)) if path.suffix == ".log"
                      else DFReader.DFReader_binary(str(path)))
            theirs = [mode for mode, _t0, _t1 in reader.flightmode_list()]
        if theirs[0] == "UNKNOWN":  # DFReader's state before the first MODE record (the PARMs
            theirs = theirs[1:]     # written first); the first MODE holds from the log's start
        status = logs.open_log(path).frame("vehicle_status")
        ours = status["flight_mode"].tolist()
        ours = [m for i, m in enumerate(ours) if i == 0 or m != ours[i - 1]]
        assert ours == theirs, name
    # the docs' table of ArduPilot modes and their PX4 nav_state is the code's table
    rows = re.findall(r"^\| (Copter|Plane|Rover|Sub) \| (\w+) \| (-?\d+|none) ",
                      DOCS.read_text(), flags=re.M)
    documented = defaultdict(dict)
    for firmware, mode, nav in rows:
        if nav != "none":
            documented[firmware][mode] = int(nav)
    assert documented == ARDUPILOT_NAV_STATE


def test_report_figures_verdicts_and_the_grasp_outcome(sample_data, tmp_path, capsys):
    from flatuav.analysis.analyse import analyse
    from flatuav.analysis.report import figure_set, load_flight
    from flatuav.planning.plan_io import REQUIRED_COLUMNS, Plan, save_plan

    path = sample_data / "mavlink" / "apdiag__sample.bin"
    log = logs.open_log(path)
    status, lpos = log.frame("vehicle_status"), log.frame("vehicle_local_position")
    auto = status.index[status["flight_mode"].to_numpy() == "AUTO"]
    t0 = float(auto[0])
    t1 = float(status.index[np.searchsorted(status.index, t0, side="right")])
    plan_t = np.arange(0.0, t1 - t0, 0.1)  # the flown AUTO path itself, 0.3 m east
    samples = {c: np.zeros(len(plan_t)) for c in REQUIRED_COLUMNS}
    samples["t"] = plan_t
    for c in ("x", "y", "z", "vx", "vy", "vz"):
        samples[c] = np.interp(plan_t + t0, lpos.index, lpos[c].astype(float))
    samples["y"] += 0.3
    mid = len(plan_t) // 2
    plan = save_plan(Plan(samples=samples, frame="NED", task={
        "grip_point": [samples["x"][mid], samples["y"][mid], samples["z"][mid]],
        "grip_time_s": float(plan_t[mid]), "obstacles": [],
        "limits": {"speed_m_s": 20.0, "climb_rate_m_s": 10.0, "descent_rate_m_s": 10.0}}),
        tmp_path / "PLAN.json")
    from flatuav.planning.plan_io import load_plan

    # by default a flight in AUTO (PX4's Mission) is compared with the plan by geometry
    assert analyse(load_flight(path), load_plan(plan)).alignment.mode == "geometry"
    out, summary = tmp_path / "r.html", tmp_path / "r.json"
    assert main(["report", str(path), "--plan", str(plan), "--offset", str(t0), "--align",
                 "time", "-o", str(out), "--json", str(summary), "--figures",
                 str(tmp_path / "fig")]) == 0
    err = capsys.readouterr().err
    assert "grip" in err.lower()
    doc = json.loads(summary.read_text())
    assert doc["summary"]["vehicle"] == "ArduPilot Copter quadrotor, system 1"
    assert doc["summary"]["firmware"] == "ArduCopter V3.6.4 (6c4da9e3)"
    assert doc["tracking"]["time_aligned_rms_m"] == pytest.approx(0.3, abs=0.01)
    assert doc["tracking"]["per_axis_rms_m"][1] == pytest.approx(0.3, abs=0.01)
    # the grip point lies on the plan, 0.3 m east of the flown path: the centre passes within it
    assert 0.1 < doc["grasp"]["centre_closest"]["distance_m"] <= 0.31
    assert {v["name"] for v in doc["verdicts"]} >= {"roll deviation", "pitch deviation"}
    assert {p["name"] for p in doc["phases"]} == {"STABILIZE", "AUTO", "LAND"}
    for figure in ("fig16_attitude", "fig17_displacement", "fig18_speed", "fig19_trajectory"):
        assert (tmp_path / "fig" / f"apdiag__sample_{figure}.png").stat().st_size > 20_000
    # what Fig. 16 shows: the flown attitude and the setpoint, not "no vehicle_attitude"
    an = analyse(load_flight(path))
    fig16 = figure_set(an)[0][2]
    roll = fig16.axes[0]
    labels = {line.get_label(): line for line in roll.get_lines()}
    assert {"roll", "roll setpoint"} <= set(labels)
    drawn = np.asarray(labels["roll"].get_ydata(), float)
    assert np.isfinite(drawn).sum() > 500 and np.nanmax(np.abs(drawn)) > 1.0
    assert not any("no vehicle_attitude" in t.get_text() for t in roll.texts)
    from matplotlib.collections import PolyCollection

    shading = [c for c in roll.collections if isinstance(c, PolyCollection)]
    armed = [p for p in an.flight.phases if p.armed]
    assert len(shading) == 1 and len(shading[0].get_paths()) == len(armed)  # one box per phase
    assert {p.name for p in armed} == {"STABILIZE", "AUTO", "LAND"}


def test_no_attitude_logged_says_why(sample_data, tmp_path):
    path = sample_data / "mavlink" / "diaven__sample01.bin"
    assert main(["report", str(path), "-o", str(tmp_path / "r.html"), "--json",
                 str(tmp_path / "r.json")]) == 0
    notes = json.loads((tmp_path / "r.json").read_text())["notes"]
    assert any("LOG_BITMASK 148340 has the attitude bits" in n for n in notes)


def _cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flatuav", *argv], capture_output=True,
                          text=True, timeout=300, env={**os.environ, "COLUMNS": "200"})


def test_cut_off_and_damaged_logs_keep_every_whole_message(sample_data, tmp_path):
    source = sample_data / "mavlink" / "apdiag__sample.bin"
    data = source.read_bytes()
    whole = logs.open_log(source).data
    ends = np.sort(np.concatenate([t.offsets + t.fmt.length for t in whole.tables.values()]))
    cut = int(ends[len(ends) // 2]) + 5  # 5 bytes into the next record
    cut_path = tmp_path / "cut.bin"
    cut_path.write_bytes(data[:cut])
    log = logs.open_log(cut_path)
    assert log.data.records == int(np.sum(ends <= cut))  # every whole record, not one more
    assert len(log.problems) == 1
    assert log.problems[0].startswith(f"@{cut - 5} truncated: the last record (")
    assert "is cut short, 5 of " in log.problems[0]
    # garbage in the middle: the bytes are counted, reading resumes at the next record
    junk = b"\xa3\x95\xff" + bytes(range(200)) + b"\x00" * 300
    bad_path = tmp_path / "junk.bin"
    middle = int(ends[len(ends) // 3])
    bad_path.write_bytes(data[:middle] + junk + data[middle:])
    bad = logs.open_log(bad_path)
    assert bad.data.records == whole.records
    assert bad.problems == [f"@{middle} bytes skipped: not a whole DataFlash record (bad header or "
                            "damaged data); reading resumed at the next record header: "
                            f"{len(junk)} bytes"]
    # the one-line rule on the command line: no pymavlink print ("bad header 0x...") gets out
    for path, words in ((cut_path, "truncated"), (bad_path, "bytes skipped")):
        result = _cli("info", str(path))
        assert result.returncode == 0 and result.stderr == "", result.stderr[:500]
        assert words in result.stdout
    result = _cli("report", str(bad_path), "-o", str(tmp_path / "junk.html"))
    assert result.returncode == 0, result.stderr[-2000:]
    assert "bad header 0x" not in result.stderr and "Skipped" not in result.stderr
    assert "warning: damaged log: 1 part(s) skipped while reading, e.g. @" in result.stderr
    assert sum("warning: damaged log" in line for line in result.stderr.splitlines()) == 1


def test_compiled_scan_of_a_large_log_finds_what_the_python_scan_finds(sample_data):
    from flatuav.logs import dataflash_scan

    one = (sample_data / "mavlink" / "apdiag__sample.bin").read_bytes()
    log = logs.open_log(sample_data / "mavlink" / "apdiag__sample.bin")
    unknown = next(t for t in range(1, 255) if t not in {f.type_id for f in
                                                         log.data.formats.values()})
    junk = bytes([0xA3, 0x95, unknown]) + bytes(range(256)) * 3  # a header of an unknown type
    data = np.frombuffer(one * 3 + junk + one * 2 + one[:1000], dtype=np.uint8)  # 5.0 MB
    assert len(data) >= dataflash_scan.JIT_MIN_BYTES
    compiled = dataflash_scan.scan_records(data)  # numba, from 4 MB on
    plain = dataflash_scan._scan(data.tobytes(), np.where(np.arange(256) == 0x80, 89, -1))
    assert np.array_equal(compiled.offsets, plain[0]) and np.array_equal(compiled.types, plain[1])
    tables = log.data.tables.values()
    in_first_1000 = sum(int(np.sum(t.offsets + t.fmt.length <= 1000)) for t in tables)
    assert len(compiled.offsets) == 5 * 24837 + in_first_1000  # MANIFEST: 24837 records
    assert compiled.skipped == [(3 * len(one), len(junk))]
    assert compiled.truncated_at >= 5 * len(one) + len(junk)


def test_cut_off_text_log(sample_data, tmp_path):
    data = (sample_data / "mavlink" / TEXT).read_bytes()
    whole = logs.open_log(sample_data / "mavlink" / TEXT)
    cut = data.rfind(b"\n", 0, len(data) // 2) + 12  # 11 bytes into a line
    path = tmp_path / "cut.log"
    path.write_bytes(data[:cut])
    log = logs.open_log(path)
    lines = data[:cut].count(b"\n")
    assert 0 < log.data.records < whole.data.records
    assert log.data.records <= lines
    assert any("truncated: the last line is cut short (11 bytes" in p for p in log.problems)
    assert log.frame("vehicle_attitude").shape[0] > 100


def test_convert_writes_mcap_that_mcap_ros2_decodes_and_reads_back_the_same(sample_data,
                                                                            tmp_path, capsys):
    for name in ("bomav__00000-2021-12-02_13-34-15.bin", TEXT):
        path = sample_data / "mavlink" / name
        out = tmp_path / f"{name}.mcap"
        assert main(["convert", str(path), "-o", str(out), "-q"]) == 0
        printed = capsys.readouterr().out
        log = logs.open_log(path)
        assert f"{log.data.records} data messages" in printed
        decoded = defaultdict(list)
        with out.open("rb") as handle:  # Foxglove's own decoders (mcap, mcap_ros2), not flatuav's
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _schema, channel, _message, ros in reader.iter_decoded_messages():
                decoded[channel.topic].append(ros)
        att = decoded["/ardupilot/ATT"]
        assert len(att) == len(log.frame("ATT"))
        assert [m.roll for m in att] == log.frame("ATT")["Roll"].tolist()  # degrees, as logged
        if name.endswith(".bin"):
            assert len(decoded["/ardupilot/IMU/1"]) == len(log.frame("IMU", 1))
            assert decoded["/ardupilot/MSG"][0].message == log.frame("MSG")["Message"].iloc[0]
        converted = logs.open_log(out)
        assert converted.context == log.context and converted.info == log.info
        assert converted.parameters == log.parameters and converted.problems == log.problems
        assert converted.logged_messages == log.logged_messages
        names = {(t.name, t.instance) for t in log.topics}
        assert names == {(t.name, t.instance) for t in converted.topics}
        for key in sorted(names):
            a, b = log.frame(*key), converted.frame(*key)
            assert a.index.equals(b.index), key
            for column in a.columns:
                x, y = a[column].to_numpy(), b[column].to_numpy()
                if x.dtype == object or y.dtype.kind in "OUS":
                    assert [str(v) for v in x] == [str(v) for v in y], (key, column)
                else:
                    assert np.array_equal(x.astype(float), y.astype(float), equal_nan=True), \
                        (key, column)


def _rrd_rows(path: Path, verbosity: str = ""):
    """test_logs_replay's reading of a .rrd with the Rerun CLI (``rerun rrd print``)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("test_logs_replay_rows",
                                                  Path(__file__).parent / "test_logs_replay.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module._rrd_rows(path, verbosity)


def test_replay_shows_the_attitude_and_the_modes(sample_data, tmp_path, capsys):
    path = sample_data / "mavlink" / "apdiag__sample.bin"
    rrd = tmp_path / "a.rrd"
    assert main(["replay", str(path), "--save", str(rrd)]) == 0
    printed = capsys.readouterr().out
    assert "plots/attitude/roll: 728 samples" in printed
    rows, _ = _rrd_rows(rrd)
    assert rows["/plots/attitude/roll_sp"]["Scalars:scalars"] == 728  # ATT.DesRoll
    assert rows["/plots/mode/flight_mode"]["StateChange:state"] > 0
    _rows, text = _rrd_rows(rrd, "-vvv")
    assert "AUTO" in text and "LAND" in text


def test_folder_report_picks_dataflash_logs_but_not_other_text_logs(sample_data, tmp_path):
    from flatuav.analysis.report_cli import find_logs

    for name in ("apdiag__sample.bin", TEXT, "cleverml__2013-10-13_16-58-51.tlog"):
        (tmp_path / name).symlink_to(sample_data / "mavlink" / name)
    (tmp_path / "px4_console.log").write_text("INFO  [px4] startup script\n")
    assert [p.name for p in find_logs(tmp_path)] == [
        "apdiag__sample.bin", "aplogan__mechanical_fail.log", "cleverml__2013-10-13_16-58-51.tlog"]


def test_system_on_a_dataflash_log_is_its_own_sysid(sample_data, capsys):
    path = sample_data / "mavlink" / "bomav__00000-2021-12-02_13-34-15.bin"
    assert main(["info", str(path), "--system", "10"]) == 0  # SYSID_THISMAV 10
    capsys.readouterr()
    assert main(["info", str(path), "--system", "1"]) == 2
    assert "written by one vehicle, MAVLink system 10" in capsys.readouterr().err


@pytest.mark.parametrize("content", [b"\xa3\x95\x80" + bytes(20), b"FMT, nonsense\n" * 3])
def test_not_a_dataflash_log_is_one_line(tmp_path, capsys, content):
    path = tmp_path / ("x.bin" if content[0] == 0xA3 else "x.log")
    path.write_bytes(content)
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
