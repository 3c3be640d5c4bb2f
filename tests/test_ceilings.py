"""Resource ceilings (flatuav.validate.CEILINGS) and the plan's frame, as a user meets them.

Absurd limits in a task TOML, and PLAN.json files with one far sample, a huge duration, too many
samples or another frame, used to drive planning/export to many GiB (one run was OOM-killed) or to
be flown as NED. Each must now be one line naming the field and the ceiling, exit 2, before any
memory is allocated. Peak memory of a few former killers is measured in a child process.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flatuav.cli import main
from flatuav.planning.plan_io import REQUIRED_COLUMNS
from flatuav.validate import CEILINGS

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "paper_grasp.toml"
HOME = {"lat_deg": 47.397742, "lon_deg": 8.545594, "alt_m": 488.0}
SMALL_LOG = "ulog/pyulog__sample_log_small.ulg"


def _spec(tmp_path: Path, key: str, value: str) -> Path:
    """The shipped example in mode "paper" (no path optimisation: fast) with one [limits] value."""
    lines = []
    for line in EXAMPLE.read_text().splitlines():
        if line.startswith("mode ="):
            line = 'mode = "paper"\ngrip_tolerance_m = 0.2'
        if line.startswith(("n_control_points", "smoothing", "rest_derivatives", "grip_tolerance")):
            continue  # options of mode "optimize"
        if line.startswith(f"{key} ="):
            line = f"{key} = {value}"
        lines.append(line)
    path = tmp_path / f"{key}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _plan_doc(n: int = 101, duration_s: float = 4.0, **overrides) -> dict:
    """A small valid PLAN.json document (straight climb-and-go, NED, with a home)."""
    t = np.linspace(0.0, duration_s, n)
    cols = {c: np.zeros(n) for c in REQUIRED_COLUMNS}
    cols.update(t=t, x=t, z=-2.0 - 0.1 * t, vx=np.ones(n), vz=np.full(n, -0.1))
    doc = {"format": "flatuav-plan", "version": 1, "frame": "NED", "rate_hz": n / duration_s,
           "samples": {k: v.tolist() for k, v in cols.items()}, "task": {"home": HOME}}
    doc.update(overrides)
    return doc


def _one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    assert "Traceback" not in err[0]
    return err[0]


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("speed_m_s", "1e-9", r"above the ceiling of 600 s: \[limits\]\.speed_m_s = 1e-09 is too small"),
        ("jerk_m_s3", "1e-9", r"above the ceiling of 600 s: \[limits\]\.jerk_m_s3 = 1e-09 is too small"),
        ("speed_m_s", "1e300", r"\[limits\]\.speed_m_s must be <= 1e\+06, got 1e\+300"),
        ("accel_m_s2", "1e300", r"\[limits\]\.accel_m_s2 must be <= 1e\+06, got 1e\+300"),
    ],
)
def test_absurd_limits_are_one_line_naming_the_field_and_the_ceiling(tmp_path, capsys, key, value,
                                                                     expected):
    out = tmp_path / "PLAN.json"
    assert main(["plan", str(_spec(tmp_path, key, value)), "-o", str(out)]) == 2
    assert re.search(expected, _one_error_line(capsys))
    assert not out.exists()


def _write(tmp_path: Path, doc: dict, name: str = "P.json") -> Path:
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def _far_sample(tmp_path: Path) -> tuple[Path, str]:
    doc = _plan_doc()
    doc["samples"]["x"][50] = 1e9
    return _write(tmp_path, doc), (r"the distance of sample 50 \(x, y, z\) from the NED origin is 1e\+09 m, "
                                   r"above the ceiling of 10000 m")


def _long(tmp_path: Path) -> tuple[Path, str]:
    doc = _plan_doc()
    doc["samples"]["t"][-1] = 1e12
    return _write(tmp_path, doc), r"the plan's duration \(t\[-1\] - t\[0\]\) is 1e\+12 s, above the ceiling of 600 s"


def _many_samples(tmp_path: Path) -> tuple[Path, str]:
    doc = _plan_doc()
    doc["samples"]["t"] = "@"  # placeholder: the long column is written as text, not via a list
    text = json.dumps(doc).replace('"@"', "[" + "0," * CEILINGS.plan_samples + "0]")
    path = tmp_path / "P.json"
    path.write_text(text)
    return path, rf"samples\.t \(number of samples\) is {CEILINGS.plan_samples + 1}, above the ceiling of {CEILINGS.plan_samples}"


def _huge_file(tmp_path: Path) -> tuple[Path, str]:
    """10^8 samples cannot fit in the size ceiling: a sparse file that large is refused unread."""
    path = tmp_path / "P.json"
    with path.open("wb") as f:
        f.truncate(CEILINGS.plan_file_bytes + 1)
    return path, rf"the file's size is {CEILINGS.plan_file_bytes + 1} bytes, above the ceiling"


def _enu(tmp_path: Path) -> tuple[Path, str]:
    path = _write(tmp_path, _plan_doc(frame="ENU"))
    return path, rf"{path}: frame is 'ENU', accepted: 'NED'"


PLANS = {"far-sample": _far_sample, "duration": _long, "samples": _many_samples,
         "file-size": _huge_file, "frame-ENU": _enu}


def _reader_args(reader: str, plan: Path, tmp_path: Path, sample_data: Path) -> list[str]:
    log = str(sample_data / SMALL_LOG)
    return {
        "export": ["export", str(plan), "--mission", str(tmp_path / "M.plan"), "--offboard",
                   str(tmp_path / "O.csv")],
        "upload": ["upload", str(plan), "--connect", "udpin://127.0.0.1:14999", "--timeout", "1"],
        "servo": ["servo", str(plan), "--simulate"],
        "replay": ["replay", log, "--plan", str(plan), "--save", str(tmp_path / "r.rrd")],
        "report": ["report", log, "--plan", str(plan), "-o", str(tmp_path / "r.html")],
    }[reader]


@pytest.mark.parametrize("case", list(PLANS))
def test_plan_files_past_a_ceiling_are_refused_by_export(tmp_path, capsys, sample_data, case):
    plan, expected = PLANS[case](tmp_path)
    before = plan.stat().st_size
    assert main(_reader_args("export", plan, tmp_path, sample_data)) == 2
    assert re.search(expected, _one_error_line(capsys))
    assert not (tmp_path / "M.plan").exists() and not (tmp_path / "O.csv").exists()
    assert plan.stat().st_size == before


@pytest.mark.parametrize(("reader", "frame"), [("export", "ENU"), ("export", "ned"), ("export", 3),
                                             ("upload", "ENU"), ("servo", "ENU"), ("replay", "ENU"),
                                             ("report", "ENU")])
def test_every_reader_refuses_a_plan_not_in_ned(tmp_path, capsys, sample_data, reader, frame):
    plan = _write(tmp_path, _plan_doc(frame=frame))
    assert main(_reader_args(reader, plan, tmp_path, sample_data)) == 2
    line = _one_error_line(capsys)
    assert f"{plan}: frame is {frame!r}, accepted: 'NED'" in line
    assert not any(p.suffix in (".plan", ".csv", ".rrd", ".html") for p in tmp_path.iterdir())


KILLERS = {  # argv, the refusal
    "plan accel 1e-9": (lambda tmp: ["plan", str(_spec(tmp, "accel_m_s2", "1e-9")), "-o",
                                     str(tmp / "PLAN.json")],
                        r"the plan's duration is .* s, above the ceiling of 600 s: "
                        r"\[limits\]\.accel_m_s2 = 1e-09 is too small"),
    "export far sample": (lambda tmp: ["export", str(_far_sample(tmp)[0]), "--offboard",
                                       str(tmp / "O.csv")],
                          r"sample 50 .* is 1e\+09 m, above the ceiling of 10000 m"),
}


@pytest.mark.parametrize("killer", list(KILLERS))
def test_former_memory_killers_stay_small(tmp_path, killer):
    """Peak RSS of the child far below a GiB, and a one-line refusal. VmHWM (KiB) of
    /proc/self/status, not ru_maxrss: Linux carries ru_maxrss across exec, from pytest's fork."""
    argv, expected = KILLERS[killer]
    code = ("import sys\nfrom flatuav.cli import main\n"
            f"rc = main({argv(tmp_path)!r})\n"
            "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0].split()[1]\n"
            "print('maxrss_kib', hwm)\n"
            "sys.exit(rc)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2, run.stderr[-2000:]
    rss_kib = int(run.stdout.split("maxrss_kib")[-1])
    assert rss_kib < 512 * 1024, f"{killer}: {rss_kib / 1024:.0f} MiB"
    err = run.stderr.strip().splitlines()
    assert len(err) == 1 and re.search(expected, err[0]), err
