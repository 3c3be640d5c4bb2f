"""Property-based damage: hypothesis overwrites a run of bytes of a real ULog / a converted MCAP,
or cuts it, and ``convert`` / ``info`` must salvage it or refuse it with one line.

Derandomized (the same examples every run); ``FLATUAV_FAULT_SWEEP=1`` draws 100 examples per
property instead of 4.
"""

from __future__ import annotations

import sys
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

sys.path.insert(0, str(Path(__file__).parent))

import faultkit  # noqa: E402

EXAMPLES = 100 if faultkit.SWEEP else 4
PROPERTY = settings(max_examples=EXAMPLES, derandomize=True, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@st.composite
def damage(draw) -> tuple[str, float, int, bytes]:
    """(kind, where as a fraction of the file, how many bytes, what to write)."""
    kind = draw(st.sampled_from(["overwrite", "cut", "cut+overwrite"]))
    where = draw(st.floats(min_value=0.0, max_value=0.999))
    length = draw(st.integers(min_value=1, max_value=64))
    fill = draw(st.binary(min_size=length, max_size=length))
    return kind, where, length, fill


def apply(data: bytes, spec: tuple[str, float, int, bytes]) -> bytes:
    kind, where, length, fill = spec
    pos = int(where * len(data))
    out = bytearray(data)
    if "overwrite" in kind:
        out[pos:pos + length] = fill[: len(out) - pos]
    if kind.startswith("cut"):
        out = out[: max(1, int(len(out) * (0.2 + 0.8 * where)))]
    return bytes(out)


def _check(name: str, data: bytes, folder: Path, capfd, goods, output: str | None = None) -> list[str]:
    """Run ``convert NAME -o OUTPUT`` (or ``info NAME``) on ``data`` in ``folder``; broken guarantees."""
    for old in folder.iterdir():
        old.unlink()
    (folder / name).write_bytes(data)
    argv = ["convert", str(folder / name), "-o", str(folder / output)] if output else ["info", str(folder / name)]
    case = faultkit.Case(id=f"property:{argv[0]}", command=argv[0], family="input", argv=[], expect="either",
                         damaged=True)
    prep = faultkit.Prepared(argv=argv, folder=folder, before=faultkit.snapshot(folder),
                             outputs=[folder / output] if output else [])
    outcome = faultkit.run_in_process(argv, capfd, 30.0)
    found = faultkit.problems(case, prep, outcome)
    if not found and outcome.code == 0 and output:
        seen = faultkit.run_in_process(["info", str(folder / output)], capfd, 30.0)
        got = faultkit.finite_duration_s(seen.out)
        want = faultkit.finite_duration_s(faultkit.run_in_process(["info", str(goods["mcap"])], capfd, 30.0).out)
        assert want is not None, "info of the intact MCAP printed no duration: the regex is out of date"
        if seen.code != 0:
            found.append(f"convert exited 0 but its MCAP does not read back (info exit {seen.code})")
        elif got is None:
            found.append("info of the salvaged MCAP printed no finite duration")
        elif got > want * 1.01 + 1.0:
            found.append(f"salvaged MCAP claims {got:.6g} s, the log lasts {want:.6g} s")
    return [f"flatuav {' '.join(argv)}: exit {outcome.code}: {faultkit.error_line(outcome.err)[:160]}: {p}"
            for p in found]


@PROPERTY
@given(spec=damage())
def test_damaged_ulog_converts_or_is_refused(spec, goods, tmp_path, capfd) -> None:
    found = _check("log.ulg", apply(goods["ulog"].read_bytes(), spec), tmp_path, capfd, goods, "out.mcap")
    assert not found, "\n".join(found)


@PROPERTY
@given(spec=damage())
def test_damaged_mcap_reads_or_is_refused(spec, goods, tmp_path, capfd) -> None:
    found = _check("log.mcap", apply(goods["mcap"].read_bytes(), spec), tmp_path, capfd, goods)
    assert not found, "\n".join(found)
