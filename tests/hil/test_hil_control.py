"""Controllers and closed loop (hil.controllers, hil.closed_loop, hil.paper_sim)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from flatuav.errors import InputError
from flatuav.hil import paper_sim as ps
from flatuav.hil.closed_loop import ClosedLoop, Setpoint
from flatuav.hil.controllers.gains import load_gains
from flatuav.hil.metrics_step import overshoot_pct, rise_time, settling_time


@pytest.fixture(scope="module")
def sim() -> ps.PaperSim:
    return ps.PaperSim()


@pytest.fixture(scope="module")
def fig10(sim):
    return ps.step_experiments(sim)


@pytest.fixture(scope="module")
def fig12(sim):
    return ps.sine_experiments(sim, disturbed=True)


@pytest.mark.parametrize("controller", ["smpid", "pid"])
def test_closed_loop_reaches_position_yaw_and_arm(controller):
    loop = ClosedLoop(controller=controller)
    loop.reset((0.0, 0.0, -5.0))
    target = Setpoint(position_ned_m=(2.0, -1.0, -6.0), yaw_rad=0.4, arm_angle_rad=0.3)
    for _ in range(20):
        state = loop.step(target, 1.0)
    assert np.allclose(state.position_ned_m, [2.0, -1.0, -6.0], atol=0.1)
    assert state.euler_rad[2] == pytest.approx(0.4, abs=0.01)
    assert state.arm_angle_rad == pytest.approx(0.3, abs=0.01)
    assert np.linalg.norm(state.velocity_ned_m_s) < 0.05
    assert state.t_s == pytest.approx(20.0)
    assert np.linalg.norm(state.quaternion_wxyz) == pytest.approx(1.0)


def test_step_is_independent_of_how_time_is_sliced():
    a, b = ClosedLoop(), ClosedLoop()
    sp = Setpoint(position_ned_m=(1.0, 0.0, -1.0), arm_angle_rad=0.2)
    for _ in range(50):
        a.step(sp, 0.004)  # 250 Hz ticks of the vehicle
    b.step(sp, 0.2)
    assert np.array_equal(a.x, b.x)


def test_hover_setpoint_holds_still():
    loop = ClosedLoop()
    loop.reset((3.0, 4.0, -10.0), yaw_rad=1.0)
    state = loop.step(Setpoint(position_ned_m=(3.0, 4.0, -10.0), yaw_rad=1.0), 5.0)
    assert np.allclose(state.position_ned_m, [3.0, 4.0, -10.0], atol=1e-6)
    # SM-PID's epsilon sgn(s) term (epsilon = 0.01 m/s^2) keeps switching around s = 0
    assert np.allclose(state.rotor_forces_n, loop.model.total_mass * loop.model.g / 4, rtol=2e-3)


def test_tilt_clamp_stops_position_integral():
    loop = ClosedLoop()
    loop.step(Setpoint(position_ned_m=(500.0, 0.0, 0.0)), 2.0)
    out = loop.output.values
    assert abs(out["pitch_d"]) == pytest.approx(loop.gains.max_tilt_rad)
    assert loop.cs[0] == 0.0  # x integral frozen while the tilt is clamped


def test_arm_torque_respects_limit():
    loop = ClosedLoop()
    loop.step(Setpoint(arm_angle_rad=1.5), 0.1)
    assert abs(loop.output.arm_torque_n_m) <= loop.vehicle.arm_max_torque_n_m + 1e-12


def test_bad_inputs_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="controller"):
        ClosedLoop(controller="lqr")
    with pytest.raises(InputError, match="whole multiple"):
        ClosedLoop(physics_rate_hz=1000, control_rate_hz=300)
    bad = tmp_path / "g.toml"
    bad.write_text("[position]\nkp = 'fast'\n")
    with pytest.raises(InputError, match=r"\[position\]\.kp must be a number"):
        load_gains(bad)


def test_step_metrics_on_a_known_response():
    t = np.linspace(0, 10, 10001)
    zeta, wn = 0.5, 2.0
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    assert overshoot_pct(y, 1.0) == pytest.approx(100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-3)
    assert 3.0 < settling_time(t, y, 1.0) < 4.5  # 4 / (zeta wn) = 4 s is the classical estimate
    assert 0.5 < rise_time(t, y, 1.0) < 1.0
    assert math.isnan(settling_time(t[:100], y[:100], 1.0))


def test_boundary_layer_option_changes_only_the_switching_term(sim):
    sp, target = ps.step_setpoints("altitude")
    sharp = sim.run("smpid", sp)
    soft = ps.PaperSim(gains=sim.gains.with_changes(sm_phi=0.5)).run("smpid", sp)
    diff = np.abs(sharp.column("altitude") - soft.column("altitude")).max()
    assert 0 < diff < 0.01  # epsilon = 0.01: the switching term is tiny


def test_paper_claims_on_our_plant(fig10, fig12):
    """Section 5.1's claims, checked on our plant with the shipped gains (hil/MODEL.md).

    Holds: SM-PID settles sooner in roll, pitch, yaw and altitude, and rejects the Figure 12
    disturbance better (pitch and x fluctuation). Does NOT hold: "the overshoot of PID is much
    larger" (roll and yaw overshoot more with SM-PID) and the arm tilt (same PID loop in both)
    settles slightly sooner under PID.
    """
    _runs, table = fig10
    for channel in ("roll", "pitch", "yaw", "altitude"):
        assert table[channel]["smpid"]["settling_time_s"] < table[channel]["pid"]["settling_time_s"], channel
    assert table["roll"]["smpid"]["overshoot_pct"] > table["roll"]["pid"]["overshoot_pct"]
    assert table["arm"]["smpid"]["settling_time_s"] > table["arm"]["pid"]["settling_time_s"]
    _runs12, t12 = fig12
    for name in ("pitch", "x", "altitude"):
        assert t12["smpid"][name]["rms"] < t12["pid"][name]["rms"], name


def test_smpid_is_a_pid_with_matched_gains_except_for_model_terms(fig10, fig12):
    """With the SM-PID's equivalent PID gains the step responses nearly coincide (the settling
    advantage above comes from the gains), while the arm disturbance is still rejected far better
    by the SM-PID (its equivalent control feeds the arm torque's reaction forward)."""
    _runs, table = fig10
    for channel in ("roll", "yaw", "altitude"):
        sm, matched = table[channel]["smpid"], table[channel]["pid_matched"]
        assert matched["settling_time_s"] == pytest.approx(sm["settling_time_s"], rel=0.05), channel
        assert matched["overshoot_pct"] == pytest.approx(sm["overshoot_pct"], abs=1.0), channel
    _runs12, t12 = fig12
    assert t12["smpid"]["pitch"]["rms"] < 0.5 * t12["pid_matched"]["pitch"]["rms"]


def test_paper_sim_cli_writes_figures_summary_and_logs(tmp_path):
    from flatuav.cli import main

    out = tmp_path / "ps"
    assert main(["paper-sim", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for name in ("fig10_steps.png", "fig11_arm_sine.png", "fig12_arm_sine_disturbed.png", "fig13_tracking.png"):
        assert (out / name).stat().st_size > 10_000
    row = summary["figure10"]["table"]["pitch"]["smpid"]
    series = summary["figure10"]["series"]["pitch"]["smpid"]
    assert row["paper_settling_time_s"] == 3.2
    # the table's settling time, recomputed from what the run's own log says: the attitude as the
    # mcap-ros2 decoder reads it, pitch by scipy's ZYX Euler angles, the 2 % band of the 0.2 rad
    # step found by a plain loop (not flatuav's settling_time, not the summary's series)
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from scipy.spatial.transform import Rotation

    with open(out / "logs" / "fig10_pitch_smpid.mcap", "rb") as fh:
        decoded = [m for *_, m in make_reader(fh, decoder_factories=[DecoderFactory()])
                   .iter_decoded_messages(topics=["/fmu/out/vehicle_attitude"])]
    t_log = np.array([m.timestamp for m in decoded]) * 1e-6
    quat_xyzw = np.array([[m.q[1], m.q[2], m.q[3], m.q[0]] for m in decoded])
    pitch = Rotation.from_quat(quat_xyzw).as_euler("ZYX")[:, 1]
    last_outside = max(i for i in range(len(pitch)) if abs(pitch[i] - 0.2) > 0.02 * 0.2)
    assert last_outside < len(pitch) - 1  # it did settle within the record
    settled_after_s = t_log[last_outside + 1] - t_log[0]
    assert row["settling_time_s"] == pytest.approx(settled_after_s, abs=1e-9)
    assert 2.0 < settled_after_s < 3.2  # measured 2.72 s (the paper's SM-PID: 3.2 s)
    assert len(summary["logs"]) == 5 * 3 + 3 + 3 + 8
    with open(out / summary["logs"][0], "rb") as fh:
        reader = make_reader(fh)
        counts: dict[str, int] = {}
        for _schema, channel, _msg in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    want = {"vehicle_attitude", "vehicle_attitude_setpoint", "vehicle_local_position", "trajectory_setpoint",
            "vehicle_angular_velocity", "actuator_motors", "arm_state"}
    assert {f"/fmu/out/{n}" for n in want} <= set(counts)
    assert counts["/fmu/out/vehicle_local_position"] == len(series["t_s"]) - 1


def test_attitude_keeps_priority_when_rotors_saturate():
    loop = ClosedLoop()
    loop.reset((0.0, 0.0, -5.0))
    state = loop.step(Setpoint(position_ned_m=(0.0, 0.0, -60.0), yaw_rad=1.0), 1.0)
    fmax = loop.vehicle.max_rotor_force_n
    assert state.rotor_forces_n.max() > 0.99 * fmax  # full climb: saturated
    assert state.euler_rad[2] == pytest.approx(1.0, abs=0.2)  # yet the yaw turn went through
    assert np.all(np.abs(state.euler_rad[0:2]) < 0.01)


def test_figure13_larger_initial_offset_takes_longer(sim):
    from flatuav.hil.paper_plan import paper_plan_samples

    _runs, table = ps.tracking_experiments(sim, paper_plan_samples())
    times = [table["smpid"][f"{off:g}"]["time_to_within_0.1m_s"] for off in ps.HEIGHT_OFFSETS_M]
    assert times == sorted(times) and times[-1] > times[0]
    for off in ps.HEIGHT_OFFSETS_M:
        assert table["smpid"][f"{off:g}"]["final_error_m"] < 0.02
        assert table["smpid"][f"{off:g}"]["rms_error_m"] < table["pid"][f"{off:g}"]["rms_error_m"]


def test_paper_sim_cli_bad_gains_file_is_one_line_error(tmp_path, capsys):
    from flatuav.cli import main

    bad = tmp_path / "gains.toml"
    bad.write_text("[position]\nkp = 1.0\n")
    assert main(["paper-sim", "--out", str(tmp_path / "o"), "--gains", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "gains.toml" in err and "ki" in err and "Traceback" not in err


def test_sim_log_fields_match_the_run(sim, tmp_path):
    from flatuav.frames import euler_to_quaternion
    from flatuav.hil.sim_log import BOOT_OFFSET_US, write_run_mcap
    from flatuav.logs import open_log

    sp, _target = ps.step_setpoints("pitch", duration_s=2.0)
    run = sim.run("smpid", sp)
    path = write_run_mcap(tmp_path / "run.mcap", run, sim.prm)
    log = open_log(path)
    pos = log.frame("vehicle_local_position")
    assert np.allclose(pos["z"].to_numpy(), run.states[:-1, 5], atol=1e-5)
    assert np.allclose(pos.index.to_numpy(), run.t_s[:-1] + BOOT_OFFSET_US * 1e-6)
    att = log.frame("vehicle_attitude")
    k = 40
    want = euler_to_quaternion(*run.states[k, 0:3])
    got = att[["q[0]", "q[1]", "q[2]", "q[3]"]].to_numpy()[k]
    assert np.allclose(got, want, atol=1e-6)
    sp_log = log.frame("vehicle_attitude_setpoint")
    assert np.allclose(sp_log["pitch_body"].to_numpy(), 0.2, atol=1e-6)  # the commanded step
    motors = log.frame("actuator_motors")
    fmax = sim.vehicle.max_rotor_force_n
    assert np.allclose(motors["control[0]"].to_numpy() * fmax, run.force_cmd[:, 0], rtol=1e-5)
    arm = log.frame("arm_state")
    assert np.allclose(arm["torque_nm"].to_numpy(), run.arm_torque, atol=1e-6)


def test_robustness_to_model_mismatch(sim, fig10):
    """The paper claims robustness to parameters: with a 50 % heavier arm and 30 % larger roll and
    pitch inertia than the controllers assume, SM-PID's pitch step overshoot grows less than the
    PID's, every loop still settles, and SM-PID still rejects the Figure 12 disturbance better."""
    table = ps.robustness_experiments(sim)
    _runs, nominal = fig10
    grow = {c: table["steps"]["pitch"][c]["overshoot_pct"] - nominal["pitch"][c]["overshoot_pct"]
            for c in ("smpid", "pid")}  # fmt: skip
    assert grow["smpid"] < grow["pid"]
    for channel, row in table["steps"].items():
        for ctrl, metrics in row.items():
            assert math.isfinite(metrics["settling_time_s"]), (channel, ctrl)
    assert table["figure12"]["smpid"]["pitch"]["rms"] < 0.5 * table["figure12"]["pid"]["pitch"]["rms"]
