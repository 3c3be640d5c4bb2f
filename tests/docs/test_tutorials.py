"""Every ``docs-test: run`` block of the site runs, page by page, as a user would type it: one bash
per page in an empty folder (the repository's ``examples/`` linked in, as in a clone), blocks in
page order, each checked for its exit code, the files it says it writes and, where marked, the
output it shows (tests/docs/doc_blocks.py; docs/development.md, "Writing documentation").

What differs from a user's machine is listed in SUBSTITUTIONS, per page: the PX4 build, PX4's
instance number (a free one, as other runs share the machine) and where a real log is. Each
substitution must be used, so a renamed command cannot leave it behind.

``FLATUAV_WRITE_DOC_IMAGES=1`` (``make docs-images``) also stores the figures the blocks make in
docs/img. Cost (2 shared cores, loaded): realtime first-grasp 65-80 s, px4-sitl ~2.5 min, arm-mcu
~20 s, builtin-vehicle ~7 s; on idle CPU real-log ~45 s, paper-controllers ~16 s.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import doc_blocks as db  # noqa: E402

pytestmark = pytest.mark.timeout(1500)

RUN_PAGES = sorted({b.page for p in db.doc_pages() for b in db.command_blocks(p) if b.kind == "run"})
#: Pages whose commands run on the wall clock (flights through MAVSDK, PX4, simavr, the vehicle's
#: real time): realtime tests (tests/conftest.py); the others run with the CPU-bound tests.
WALL_CLOCK_PAGES = {"tutorials/campaign.md", "tutorials/first-grasp.md", "tutorials/px4-sitl.md", "tutorials/arm-mcu.md",
                    "reference/builtin-vehicle.md", "concepts/simulated-clock.md"}


def _rel(page: Path) -> str:
    return page.relative_to(db.DOCS).as_posix() if page.is_relative_to(db.DOCS) else page.name


def _px4_substitutions(tmp_path: Path, request: pytest.FixtureRequest) -> dict[str, str]:
    from flatuav.hil.bridge.px4_process import free_instance

    build = request.getfixturevalue("px4_build")
    # a build as PX4's own `make px4_sitl_default` leaves it: bin/px4-* symlinks to px4 (a copied
    # build, like the shared one, has them as small text files)
    mine = tmp_path / "PX4-Autopilot" / "build" / "px4_sitl_default"
    (mine / "bin").mkdir(parents=True)
    (mine / "bin" / "px4").symlink_to(build.resolve() / "bin" / "px4")
    for cmd in (build / "bin").glob("px4-*"):
        (mine / "bin" / cmd.name).symlink_to(cmd.resolve() if cmd.suffix == ".sh" else Path("px4"))
    (mine / "etc").symlink_to(build.resolve() / "etc")
    n = free_instance()
    return {"B=~/PX4-Autopilot/build/px4_sitl_default": f"B={mine}",
            "$B/bin/px4 -d": f"$B/bin/px4 -i {n} -d",
            "udpin://127.0.0.1:14540": f"udpin://127.0.0.1:{14540 + n}"}


def _real_log_substitutions(tmp_path: Path, request: pytest.FixtureRequest) -> dict[str, str]:
    ulogs = request.getfixturevalue("sample_data") / "ulog"
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "flight.ulg").symlink_to(ulogs / "px4sih__mission_offboard.ulg")
    (logs / "damaged.ulg").symlink_to(ulogs / "pxrs__corrupt_actuator_armed_wrong_size.ulg")
    mavlink = request.getfixturevalue("sample_data") / "mavlink"
    ardupilot = tmp_path / "ardupilot"
    ardupilot.mkdir()
    (ardupilot / "copter.tlog").symlink_to(mavlink / "phoenix__2018-09-17_16-44-06.tlog")
    (ardupilot / "copter.bin").symlink_to(mavlink / "apdiag__log_0036_mechanical_failure.bin")
    return {"~/logs": str(logs), "~/ardupilot": str(ardupilot)}


def _campaign_substitutions(tmp_path: Path, request: pytest.FixtureRequest) -> dict[str, str]:
    import socket

    with socket.socket() as s:  # the tutorial's scheduler on a free port, not Dask's 8786
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return {"8786": str(port)}


#: page -> function(tmp_path, request) -> {text shown: text run here}
SUBSTITUTIONS = {
    "tutorials/campaign.md": _campaign_substitutions,
    "tutorials/px4-sitl.md": _px4_substitutions,
    "tutorials/real-log.md": _real_log_substitutions,
}


def _script(blocks: list[db.Block], subs: dict[str, str], used: set[str], work: Path) -> str:
    parts = ["set -e -o pipefail", "mkdir -p .docs-test"]
    for n, block in enumerate(blocks):
        code = block.code
        for shown, here in subs.items():
            if shown in code:
                used.add(shown)
                code = code.replace(shown, here)
        if block.language == "python":
            (work / ".docs-test" / f"{n}.py").parent.mkdir(exist_ok=True)
            (work / ".docs-test" / f"{n}.py").write_text(code + "\n", encoding="utf-8")
            code = f'"{sys.executable}" .docs-test/{n}.py'
        elif block.language == "console":
            code = "\n".join(block.command_lines())
        expected = int(block.options().get("exit", "0"))
        parts.append(f"echo {n} > .docs-test/current")
        parts.append("set +e" if expected else ":")
        parts.append(f"{{\n{code}\n}} > .docs-test/{n}.out 2>&1")
        parts.append(f'rc=$?; set -e; [ "$rc" -eq {expected} ] || {{ echo "exit $rc, expected {expected}" '
                     f'>> .docs-test/{n}.out; exit 97; }}' if expected else ":")
    parts.append("echo done > .docs-test/current")
    return "\n".join(parts) + "\n"


def _stop(proc: subprocess.Popen) -> None:
    """End the page's shell and whatever it left in the background (its own session)."""
    for sig, wait_s in ((signal.SIGINT, 10), (signal.SIGTERM, 5), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                return
            time.sleep(0.2)


def _after(block: db.Block, n: int, work: Path) -> None:
    out = (work / ".docs-test" / f"{n}.out").read_text(errors="replace")
    for action, arg in block.actions():
        if action in ("image", "screenshot"):
            source, name = arg.split("=")
            path = work / source
            assert path.is_file(), f"{block.where}: the block should have written {source}"
            if action == "screenshot":
                from flatuav.analysis.browser import screenshot

                png = work / ".docs-test" / name
                screenshot(path.resolve().as_uri(), png, width=1200, height=1600)
                path = png
            data = path.read_bytes()
            assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, f"{block.where}: {source}"
            if os.environ.get("FLATUAV_WRITE_DOC_IMAGES") == "1":
                shutil.copy(path, db.DOCS / "img" / name)
        elif action == "output":
            shown = db.expected_output(block.page, block)
            assert shown is not None, f"{block.where}: 'output' needs a text block after it"
            missing = db.output_matches(shown.code, out)
            assert missing is None, (f"{shown.where}: the page shows a line the command does not "
                                     f"print (numbers masked): {missing!r}\n--- printed:\n{out}")
        else:
            raise AssertionError(f"{block.where}: unknown docs-test action {action!r}")


@pytest.mark.parametrize("page", [
    pytest.param(p, id=str(p.relative_to(db.REPO)),
                 marks=[pytest.mark.realtime] if _rel(p) in WALL_CLOCK_PAGES else [])
    for p in RUN_PAGES])
def test_page_runs_end_to_end(page: Path, tmp_path: Path, request: pytest.FixtureRequest) -> None:
    rel = _rel(page)
    subs = SUBSTITUTIONS[rel](tmp_path, request) if rel in SUBSTITUTIONS else {}
    work = tmp_path / "work"
    work.mkdir()
    for folder in ("examples", "firmware_bridge", "docs"):  # as in a clone of the repository
        (work / folder).symlink_to(db.REPO / folder)
    (work / ".docs-test").mkdir()
    runs = [b for b in db.command_blocks(page) if b.kind == "run"]
    used: set[str] = set()
    (work / ".docs-test" / "page.sh").write_text(_script(runs, subs, used, work))
    assert used == set(subs), f"{rel}: substitutions no block uses: {sorted(set(subs) - used)}"
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
               COLUMNS="100", TERM="dumb")
    budget = sum(float(b.options().get("timeout", 600)) for b in runs)
    proc = subprocess.Popen(["bash", ".docs-test/page.sh"], cwd=work, env=env,
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        rc = proc.wait(budget)
    except subprocess.TimeoutExpired:
        rc = None
    finally:
        _stop(proc)
    current = (work / ".docs-test" / "current").read_text().strip()
    if rc != 0 or current != "done":
        n = int(current) if current.isdigit() else len(runs) - 1
        out = (work / ".docs-test" / f"{n}.out").read_text(errors="replace")
        pytest.fail(f"{runs[n].where}: the block failed (page exit {rc}):\n{runs[n].code}\n"
                    f"--- its output (last 60 lines):\n" + "\n".join(out.splitlines()[-60:]))
    for n, block in enumerate(runs):
        _after(block, n, work)
