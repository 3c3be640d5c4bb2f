"""The output discipline: refuse inputs as outputs (by inode), never leave a half-written file."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from flatuav.errors import InputError
from flatuav.outputs import atomic_output, check_output_dir, check_output_file, written_outputs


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
    made = check_output_dir(tmp_path / "new" / "figures")
    assert made.is_dir()


def test_undecodable_file_names_give_a_printable_message(tmp_path: Path) -> None:
    bad = Path(os.fsdecode(bytes(tmp_path) + b"/\xff\xfe.json"))
    with pytest.raises(InputError) as err, atomic_output(bad, inputs=[bad]):
        pass
    str(err.value).encode("utf-8")  # printable: no lone surrogates
