"""The output discipline: refuse inputs as outputs (by inode), never leave a half-written file."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from flatuav.errors import InputError, Interrupted
from flatuav.outputs import (
    StagedOutput,
    atomic_output,
    begin_command,
    check_output_dir,
    check_output_file,
    kept_outputs,
    output_set,
    printable,
    staged_output,
    stop_reason,
    written_outputs,
)


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_success_replaces_the_target_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "plan.json"
    target.write_text("old")
    with atomic_output(target) as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".json" and tmp != target
        tmp.write_text("new")
        assert target.read_text() == "old"  # nothing visible until the block succeeds
    assert target.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json"]
    assert written_outputs()[-1] == target


@pytest.mark.parametrize("failure", [RuntimeError("writer broke"), KeyboardInterrupt(), SystemExit(3)])
def test_failure_or_interrupt_keeps_the_old_file_and_removes_the_partial(tmp_path: Path,
                                                                         failure: BaseException) -> None:
    target = tmp_path / "out.mcap"
    target.write_bytes(b"earlier flight")
    with pytest.raises(type(failure)), atomic_output(target) as tmp:
        tmp.write_bytes(b"half")
        raise failure
    assert target.read_bytes() == b"earlier flight"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap"]


@pytest.mark.parametrize("alias", ["same", "hardlink", "symlink", "dotted"])
def test_an_input_is_never_an_output(tmp_path: Path, alias: str) -> None:
    source = tmp_path / "spec.toml"
    source.write_text("x = 1")
    target = {
        "same": source,
        "dotted": tmp_path / "." / "spec.toml",
        "hardlink": tmp_path / "other_name.toml",
        "symlink": tmp_path / "link.toml",
    }[alias]
    if alias == "hardlink":
        os.link(source, target)
    elif alias == "symlink":
        target.symlink_to(source)
    with pytest.raises(InputError, match="is the input"), atomic_output(target, inputs=[source]):
        pytest.fail("the block must not run")
    assert source.read_text() == "x = 1"


def test_folder_problems_are_one_line_input_errors(tmp_path: Path) -> None:
    a_file = tmp_path / "f.txt"
    a_file.write_text("")
    with pytest.raises(InputError, match="does not exist"):
        check_output_file(tmp_path / "missing" / "x.json")
    with pytest.raises(InputError, match="is a folder"):
        check_output_file(tmp_path)
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_output_file(a_file / "x.json")
    with pytest.raises(InputError, match="is a file, expected a folder"):
        check_output_dir(a_file)
    with pytest.raises(InputError, match="does not exist"):
        check_output_dir(tmp_path / "new" / "figures")  # only the folder itself is made
    assert not (tmp_path / "new").exists()
    made = check_output_dir(tmp_path / "figures")
    assert made.is_dir()


def test_undecodable_file_names_give_a_printable_message(tmp_path: Path) -> None:
    bad = Path(os.fsdecode(bytes(tmp_path) + b"/\xff\xfe.json"))
    with pytest.raises(InputError) as err, atomic_output(bad, inputs=[bad]):
        pass
    str(err.value).encode("utf-8")  # printable: no lone surrogates


def test_an_output_set_publishes_files_and_folders_together(tmp_path: Path) -> None:
    figures = tmp_path / "figures"
    figures.mkdir()
    (figures / "keep.txt").write_text("mine")
    (tmp_path / "a.json").write_text("old a")
    with output_set() as outs:
        outs.file(tmp_path / "a.json", "-o").write_text("new a")
        staging = outs.folder(figures, "--figures")
        (staging / "fig.png").write_bytes(b"png")
        (staging / "sub").mkdir()
        (staging / "sub" / "x.svg").write_text("svg")
        assert (tmp_path / "a.json").read_text() == "old a" and not (figures / "fig.png").exists()
    assert (tmp_path / "a.json").read_text() == "new a"
    assert _names(figures) == ["fig.png", "keep.txt", "sub"]  # merged: other files kept
    assert (figures / "sub" / "x.svg").read_text() == "svg"
    assert _names(tmp_path) == ["a.json", "figures"]  # no temporary left


def test_the_interrupt_line_says_how_many_files_a_folder_output_received(tmp_path: Path) -> None:
    """A folder in the "kept ..." list says what of it is this command's (not the files that
    were there before), so ``kept out/`` does not read as if the folder were the output."""
    begin_command()
    (tmp_path / "old.txt").write_text("earlier")
    with output_set() as outs:
        staging = outs.folder(tmp_path, "--out")
        (staging / "a.png").write_bytes(b"a")
        (staging / "b.png").write_bytes(b"b")
    assert kept_outputs() == [f"{tmp_path} (folder: 2 files written into it)"]


@pytest.mark.parametrize("failure", [RuntimeError("renderer broke"), Interrupted(2)])
def test_an_output_set_that_fails_leaves_nothing(tmp_path: Path, failure: BaseException) -> None:
    (tmp_path / "a.json").write_text("old a")
    with pytest.raises(type(failure)), output_set() as outs:
        outs.file(tmp_path / "a.json", "-o").write_text("half")
        (outs.folder(tmp_path / "new_figures", "--figures") / "fig.png").write_bytes(b"half")
        raise failure
    assert _names(tmp_path) == ["a.json"] and (tmp_path / "a.json").read_text() == "old a"


def test_two_outputs_of_one_command_may_not_be_the_same_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="--servo .*a.csv is also --offboard"), output_set() as outs:
        outs.file(tmp_path / "a.csv", "--offboard")
        outs.file(tmp_path / "." / "a.csv", "--servo")
    assert _names(tmp_path) == []


def test_an_unwritable_place_is_refused_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"^--save /proc/x\.rrd: cannot write it"):
        with atomic_output(Path("/proc/x.rrd"), what="--save"):
            pytest.fail("the block must not run")
    with pytest.raises(InputError, match="cannot write it"), output_set() as outs:
        outs.file(tmp_path / "ok.json", "-o")
        outs.file(Path("/proc/x.json"), "--json")
    assert _names(tmp_path) == []


def test_a_staged_recording_replaces_the_old_log_only_once_published(tmp_path: Path) -> None:
    old = tmp_path / "run.mcap"
    old.write_bytes(b"yesterday's flight")
    with pytest.raises(OSError), staged_output(old) as staged:  # e.g. the port is taken
        staged.path.write_bytes(b"new header")
        raise OSError("address in use")
    assert old.read_bytes() == b"yesterday's flight" and _names(tmp_path) == ["run.mcap"]
    with pytest.raises(Interrupted), staged_output(old) as staged:  # Ctrl-C mid-run: kept
        staged.path.write_bytes(b"today")
        staged.publish()
        raise Interrupted(2)
    assert old.read_bytes() == b"today" and _names(tmp_path) == ["run.mcap"]


def test_names_that_are_not_utf8_print_as_escapes_and_temporaries_are_utf8(tmp_path: Path) -> None:
    bad = Path(os.fsdecode(bytes(tmp_path) + b"/\xff.json"))
    assert printable(bad).endswith("/\\xff.json")
    with atomic_output(bad) as tmp:
        os.fsdecode(tmp).encode("utf-8")  # a writer that needs a text path (Rerun) gets one
        tmp.write_text("{}")
    assert os.listdir(os.fsencode(tmp_path)) == [b"\xff.json"]


def test_stop_reasons_name_the_signal_or_the_error() -> None:
    assert stop_reason(None) == "end of run"
    assert stop_reason(KeyboardInterrupt()) == "interrupted by SIGINT"
    assert stop_reason(Interrupted(15)) == "interrupted by SIGTERM"
    assert stop_reason(OSError("link down")) == "stopped by an error: link down"


def test_leftovers_of_a_killed_run_are_removed_when_the_same_output_is_written_again(tmp_path: Path,
                                                                                    capfd) -> None:  # fmt: skip
    # kill -9 runs no handler, so a killed run's hidden temporary stays; the next run of the same
    # output removes it (and says so), but never one of a process that still runs
    import subprocess

    child = subprocess.Popen(["true"])
    child.wait()
    dead = child.pid
    alive = os.getppid()
    stale_file = tmp_path / f".plan.partial-{dead}.json"
    stale_file.write_text("half")
    live_file = tmp_path / f".plan.partial-{alive}.json"
    live_file.write_text("still being written")
    other = tmp_path / f".other.partial-{dead}.json"  # another output's: not ours to touch
    other.write_text("x")
    with atomic_output(tmp_path / "plan.json") as tmp:
        tmp.write_text("{}")
    assert not stale_file.exists() and live_file.exists() and other.exists()
    assert (tmp_path / "plan.json").read_text() == "{}"
    err = capfd.readouterr().err
    assert err.startswith("warning: removed ") and f"(process {dead}) that was killed" in err
    assert len(err.strip().splitlines()) == 1

    stale_dir = tmp_path / f".figs.partial-{dead}"
    stale_dir.mkdir()
    (stale_dir / "a.png").write_bytes(b"x")
    stale_rec = tmp_path / f".sim.partial-{dead}.mcap"
    stale_rec.write_bytes(b"x")
    with output_set() as outs:
        (outs.folder(tmp_path / "figs") / "b.png").write_bytes(b"y")
    staged = StagedOutput(tmp_path / "sim.mcap")
    assert not stale_dir.exists() and not stale_rec.exists() and (tmp_path / "figs" / "b.png").exists()
    staged.discard()


def test_files_opened_on_another_thread_while_outputs_are_registered(tmp_path: Path) -> None:
    """The audit hook that names a failed output runs on whichever thread opens a file: a Dask
    event handler writing attempts.jsonl while the campaign's thread made its outputs raised
    "dictionary changed size during iteration" (2 of 200 records lost). Both at once, with the
    interpreter switching threads as often as it can, lose nothing."""
    import sys
    import threading

    begin_command()
    (tmp_path / "outs").mkdir()
    (tmp_path / "other").mkdir()
    errors: list[BaseException] = []
    done = threading.Event()

    def open_files() -> None:
        k = 0
        while not done.is_set():
            try:
                with open(tmp_path / "other" / f"{k % 50}.txt", "w") as fh:
                    fh.write("x")
            except BaseException as exc:  # noqa: BLE001 - handed to the test
                errors.append(exc)
                return
            k += 1

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)
    opener = threading.Thread(target=open_files, daemon=True)
    opener.start()
    try:
        for k in range(500):
            with atomic_output(tmp_path / "outs" / f"{k}.txt") as tmp:
                tmp.write_text(str(k))
    finally:
        done.set()
        opener.join(10)
        sys.setswitchinterval(interval)
    assert errors == []
    assert len(list((tmp_path / "outs").iterdir())) == 500
