"""Every command that writes refuses an input as an output (same inode, hard link, symlink, ./x)
and a file where a folder is wanted (or the reverse) with one line and exit 2, leaving the input
byte-identical and no temporary behind; an interrupted writer leaves no partial output."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from flatuav.cli import main
from flatuav.errors import Interrupted

SMALL_ULOG = "ulog/foxmcap__test_ulog.ulg"  # 372 KB real PX4 log


@pytest.fixture()
def plan_json(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A file standing for PLAN.json: outputs are checked before any input is read."""
    path = tmp_path_factory.mktemp("plan") / "PLAN.json"
    path.write_text('{"format": "flatuav-plan", "a user\'s": "plan"}')
    return path


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _alias(source: Path, kind: str) -> Path:
    """``source`` under another name that is still the same file."""
    if kind == "same":
        return source
    if kind == "dotted":
        return source.parent / "." / source.name
    other = source.parent / f"alias_{kind}{source.suffix}"
    if kind == "hardlink":
        os.link(source, other)
    else:
        other.symlink_to(source)
    return other


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], *needles: str) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, err
    return err


@pytest.mark.parametrize("kind", ["same", "hardlink", "symlink", "dotted"])
@pytest.mark.parametrize("flag", ["--mission", "--offboard", "--servo", "--waypoints", "--mission-json"])
def test_export_never_writes_over_its_plan(plan_json: Path, tmp_path: Path, flag: str, kind: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    plan = tmp_path / "P.json"
    shutil.copy(plan_json, plan)
    target = _alias(plan, kind)
    before = _snapshot(tmp_path)
    _refused(["export", str(plan), flag, str(target)], capsys, flag, "is the input")
    assert _snapshot(tmp_path) == before  # input byte-identical, nothing else written


def test_plan_refuses_its_spec_and_file_folder_mixups(tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]) -> None:
    from flatuav.examples import example_path

    spec = tmp_path / "S.toml"
    shutil.copy(example_path("paper_grasp"), spec)
    (tmp_path / "FILE").write_text("not a folder")
    before = _snapshot(tmp_path)
    _refused(["plan", str(spec), "-o", str(_alias(spec, "hardlink"))], capsys, "-o", "is the input")
    before = _snapshot(tmp_path)
    _refused(["plan", str(spec), "-o", str(tmp_path / "P.json"), "--plot", str(tmp_path / "FILE")],
             capsys, "--plot", "is a file, expected a folder")
    _refused(["plan", str(spec), "-o", str(tmp_path)], capsys, "is a folder, expected a file")
    _refused(["plan", str(spec), "-o", str(tmp_path / "missing" / "P.json")], capsys,
             "does not exist")
    assert _snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["FILE", "S.toml", "alias_hardlink.toml"]


def test_report_refuses_the_log_and_the_plan_as_outputs(sample_data: Path, plan_json: Path,
                                                        tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "X.ulg"
    shutil.copy(sample_data / SMALL_ULOG, log)
    plan = tmp_path / "P.json"
    shutil.copy(plan_json, plan)
    link = _alias(log, "symlink")
    before = _snapshot(tmp_path)
    _refused(["report", str(log), "-o", str(log)], capsys, "-o", "is the input")
    _refused(["report", str(log), "--json", str(link), "-o",
              str(tmp_path / "r.html")], capsys, "--json", "is the input")
    _refused(["report", str(log), "--plan", str(plan), "-o", str(plan)], capsys, "is the input")
    _refused(["report", str(log), "-o", str(tmp_path / "r.html"), "--figures", str(plan)],
             capsys, "--figures", "is a file, expected a folder")
    assert _snapshot(tmp_path) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["P.json", "X.ulg", "alias_symlink.ulg"]


def test_convert_replay_demo_and_paper_sim_refuse_in_one_line(sample_data: Path, tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str],
                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "X.ulg"
    shutil.copy(sample_data / SMALL_ULOG, log)
    (tmp_path / "FILE").write_text("x")
    before = _snapshot(tmp_path)
    _refused(["convert", str(log), "-o", str(_alias(log, "hardlink"))], capsys, "is the input")
    before = _snapshot(tmp_path)
    _refused(["replay", str(log), "--save", "/proc/x.rrd"], capsys, "--save /proc/x.rrd",
             "cannot write it")
    _refused(["replay", str(log), "--save", str(tmp_path / "missing" / "x.rrd")], capsys,
             "does not exist")
    monkeypatch.setenv("PATH", str(tmp_path / "no-viewer-here"))
    _refused(["replay", str(log), "--spawn"], capsys, "--spawn: no Rerun viewer")
    _refused(["demo", "--out", str(tmp_path / "FILE")], capsys, "--out", "expected a folder")
    _refused(["paper-sim", "--out", str(tmp_path / "FILE")], capsys, "--out", "expected a folder")
    assert _snapshot(tmp_path) == before
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_an_interrupted_convert_leaves_no_partial_mcap(sample_data: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from flatuav.logs import ulog_to_mcap

    out = tmp_path / "a.mcap"
    out.write_bytes(b"an earlier conversion")
    real, calls = ulog_to_mcap.plausible_stamps_us, []

    def interrupted_midway(*args, **kwargs):  # Ctrl-C arrives after the first topic's batch
        calls.append(1)
        if len(calls) > 1:
            raise Interrupted(2)
        return real(*args, **kwargs)

    monkeypatch.setattr(ulog_to_mcap, "plausible_stamps_us", interrupted_midway)
    assert main(["convert", str(sample_data / SMALL_ULOG), "-o", str(out), "-q"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: interrupted by SIGINT: nothing was written; no partial output left"]
    assert out.read_bytes() == b"an earlier conversion"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.mcap"]


def test_names_that_are_not_utf8(sample_data: Path, tmp_path: Path,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    here = os.fsencode(tmp_path)
    log = Path(os.fsdecode(here + b"/\xff.ulg"))
    shutil.copy(sample_data / SMALL_ULOG, log)
    out = Path(os.fsdecode(here + b"/\xfe.mcap"))
    assert main(["convert", str(log), "-o", str(out), "-q"]) == 0  # a valid log just works
    assert "wrote " in capsys.readouterr().out
    assert main(["info", str(out)]) == 0
    assert "\\xfe.mcap (mcap)" in capsys.readouterr().out
    missing = os.fsdecode(here + b"/\xfdgone.ulg")
    for argv in (["convert", missing, "-o", str(tmp_path / "x.mcap")], ["info", missing],
                 ["report", missing, "-o", str(tmp_path / "r.html")]):
        err = _refused(argv, capsys, "\\xfdgone.ulg")
        err.encode("utf-8")
    assert sorted(os.listdir(here)) == [b"\xfe.mcap", b"\xff.ulg"]  # no partial output
