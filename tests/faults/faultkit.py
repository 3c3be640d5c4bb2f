"""The CLI-wide fault harness: every subcommand's profile, the case matrix, the runner and the checks.

A case is one ``flatuav`` command line built from a subcommand's good invocation with one fault in
it (a damaged input, an absurd value, a bad output path). :func:`run_case` runs it in-process under
a watchdog and :func:`check` asserts what a user is promised (docs/reference/exit-codes.md).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import re
import resource
import shutil
import signal
import socket
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

#: ``FLATUAV_FAULT_SWEEP=1``: the long opt-in sweep (more seeds, every spec field, both signals).
SWEEP = os.environ.get("FLATUAV_FAULT_SWEEP", "") not in ("", "0")
#: Base seed of every random choice (byte flips, truncation points, signal moments).
SEED = int(os.environ.get("FLATUAV_FAULT_SEED", "14"))
#: A command may use at most this much more address space than the test process (the issue's
#: "no input can make a command use more than a few GiB"); past it numpy raises MemoryError.
MEMORY_HEADROOM_BYTES = 4 << 30

TRACEBACK = "Traceback (most recent call last)"
INTERRUPT_LINE = re.compile(r"^error: interrupted by SIG(INT|TERM)\b")
#: Words of a damage report (salvaged inputs may exit 0 but must say what was skipped).
DAMAGE_WORDS = re.compile(r"damag|corrupt|truncat|skipp|salvag|recover|invalid|incomplete|unreadable",
                          re.IGNORECASE)
NOTHING_SKIPPED = re.compile(r"nothing skipped", re.IGNORECASE)


# ----------------------------------------------------------------------------------------------
# argv tokens: inputs and outputs are symbolic until a case folder materialises them
# ----------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class In:
    """An input file of ``kind`` (see :data:`INPUT_KINDS`), copied into the case folder as ``name``."""

    kind: str
    name: str


@dataclass(frozen=True)
class Out:
    """An output the command writes: a file, or a folder when ``folder`` is true."""

    name: str
    folder: bool = False


@dataclass(frozen=True)
class Port:
    """A free local port (UDP or TCP), chosen when the case runs; ``remote`` gives ``127.0.0.1:N``."""

    proto: str = "udp"
    remote: bool = False


@dataclass(frozen=True)
class Pty:
    """The slave side of a fresh pseudo-terminal: a serial port on which no MCU ever answers."""


Token = str | In | Out | Port | Pty


@dataclass
class Profile:
    """How one subcommand is driven: its good command line and what each path option is."""

    name: str
    argv: list[Token]
    #: path options/arguments the profile does not put in ``argv`` but knows: opt -> In/Out
    extra_paths: dict[str, In | Out] = field(default_factory=dict)
    #: path options that are neither read as a file nor written (documented why)
    other_paths: dict[str, str] = field(default_factory=dict)
    #: seconds after which the watchdog interrupts an in-process run (SIGINT semantics)
    watchdog_s: float = 6.0
    #: the good command runs longer than the watchdog (a simulation, a demo flight)
    runs_long: bool = False
    #: options whose negative values are meaningful (signed quantities)
    signed: frozenset[str] = frozenset()
    #: options for which 0 is meaningless and must be refused (exit 2)
    positive: frozenset[str] = frozenset()
    #: options for which 1e300 is absurd and must be refused (exit 2)
    bounded: frozenset[str] = frozenset()
    #: options whose huge value legitimately means "wait / run that long" (watchdog ends them)
    waits: frozenset[str] = frozenset()
    #: string options carrying comma-separated numbers: opt -> a good value
    vectors: dict[str, str] = field(default_factory=dict)
    #: CI: how many of this command's cases that may do the whole work run (seeded picks)
    work_ci: int = 3


def path_params(profile: Profile) -> dict[str, In | Out | str]:
    """Every path option of ``profile``'s command line (from argv and the extras), by its flag."""
    found: dict[str, In | Out | str] = {}
    tokens = profile.argv
    for i, tok in enumerate(tokens):
        if isinstance(tok, In | Out):
            flag = tokens[i - 1] if i > 0 and isinstance(tokens[i - 1], str) and tokens[i - 1].startswith("-") \
                else "<arg>"
            found[flag] = tok
    found.update(profile.extra_paths)
    found.update(profile.other_paths)
    return found


#: The good campaign spec: closed-loop runs of the packaged example, its gain varied. Forty, so
#: that the watchdog (8 s) always interrupts it while it flies: with one run the command ended at
#: 8.5 s on a loaded machine, the watchdog's SIGINT came in its last moments and it exited 0.
CAMPAIGN_SPEC = """[campaign]
task = "paper_grasp"
backend = "closed-loop"
runs = 40

[vary]
"gains.pos_kp" = { uniform = [1.5, 1.7] }
"""

# Profiles: the good invocation of each subcommand, as cheap as it can be while doing real work.
PROFILES: dict[str, Profile] = {p.name: p for p in [
    Profile("plan", ["plan", In("spec", "spec.toml"), "-o", Out("PLAN.json")],
            extra_paths={"--csv": Out("plan.csv"), "--plot": Out("plots", folder=True)},
            watchdog_s=40.0, work_ci=1),
    Profile("paper-sim", ["paper-sim", "--out", Out("papersim", folder=True), "--no-logs",
                          "--vehicle", In("vehicle", "vehicle.toml"), "--gains", In("gains", "gains.toml"),
                          "--plan", In("plan", "PLAN.json")],
            watchdog_s=3.0, runs_long=True, work_ci=1),
    Profile("sim", ["sim", "--lockstep", "--duration", "0.3", "--no-gcs", "--api-port", Port("udp"),
                    "--api-remote", Port("udp", remote=True), "--gcs-port", Port("udp"),
                    "-o", Out("sim.mcap"), "--vehicle", In("vehicle", "vehicle.toml"),
                    "--gains", In("gains", "gains.toml")],
            watchdog_s=8.0,
            # port 0 is documented: the OS picks a free port (tests, several vehicles)
            positive=frozenset({"--speed", "--duration"}),
            bounded=frozenset({"--api-port", "--gcs-port", "--speed", "--loss"}),
            waits=frozenset({"--duration"}),
            vectors={"--home": "47.397742,8.545594,488.0"}),
    Profile("hil", ["hil", "--connect-timeout", "0.2", "--port", Port("tcp"), "-o", Out("hil.mcap"),
                    "--vehicle", In("vehicle", "vehicle.toml")],
            other_paths={"--px4": "a PX4 build or source tree to start; tested as a missing path"},
            watchdog_s=5.0,
            signed=frozenset({"--arm-angle"}),
            positive=frozenset({"--imu-rate", "--gps-rate", "--duration"}),  # --port 0: any free port
            bounded=frozenset({"--instance", "--port", "--imu-rate", "--gps-rate", "--arm-angle",
                               "--accel-noise", "--gyro-noise", "--speed", "--seed"}),
            waits=frozenset({"--connect-timeout", "--duration"}),
            vectors={"--home": "47.397742,8.545594,488.0", "--mag": "0.21,0.015,0.43",
                     "--accel-bias": "0,0,0", "--gyro-bias": "0,0,0"}),
    Profile("export", ["export", In("plan", "PLAN.json"), "--mission", Out("mission.plan"),
                       "--servo", Out("servo.csv"), "--offboard", Out("offboard.csv"),
                       "--waypoints", Out("waypoints.txt"), "--mission-json", Out("MISSION.json"),
                       "--calibration", In("calibration", "calibration.toml"),
                       "--vehicle", In("vehicle", "vehicle.toml")],
            extra_paths={"--fence": In("fence", "fence.plan")},
            watchdog_s=10.0,
            positive=frozenset({"--acceptance-radius", "--tolerance"}),
            bounded=frozenset({"--servo-number", "--acceptance-radius"}),
            vectors={"--home": "47.397742,8.545594,488.0"}),  # the example plan's own task.home
    Profile("upload", ["upload", In("plan", "PLAN.json"), "--connect", Port("udp"), "--timeout", "1",
                       "--vehicle", In("vehicle", "vehicle.toml")],
            extra_paths={"--fence": In("fence", "fence.plan"), "--anchored-plan": Out("anchored.json")},
            watchdog_s=5.0,
            positive=frozenset({"--timeout", "--speed", "--acceptance-radius", "--tolerance"}),
            bounded=frozenset({"--speed", "--acceptance-radius"}),
            waits=frozenset({"--timeout"})),
    Profile("servo", ["servo", In("plan", "PLAN.json"), "--port", Pty(), "--boot-wait", "0.2",
                      "--calibration", In("calibration", "calibration.toml")],
            watchdog_s=5.0,
            positive=frozenset({"--baud"}),
            bounded=frozenset({"--baud"}),
            waits=frozenset({"--boot-wait", "--hold"}),
            vectors={"--set": "1500,1500,1000"}),
    Profile("convert", ["convert", In("ulog", "log.ulg"), "-o", Out("log.mcap")], watchdog_s=20.0),
    Profile("info", ["info", In("ulog", "log.ulg")], watchdog_s=20.0),
    Profile("replay", ["replay", In("ulog", "log.ulg"), "--plan", In("plan", "PLAN.json"),
                       "--save", Out("replay.rrd")],
            extra_paths={"--blueprint": Out("layout.rbl"), "--screenshot-to": Out("shot.png")},
            watchdog_s=30.0, signed=frozenset({"--plan-start", "--at"}), work_ci=2),
    Profile("report", ["report", In("ulog", "log.ulg"), "-o", Out("REPORT.html"), "--json", Out("SUMMARY.json")],
            extra_paths={"--plan": In("plan", "PLAN.json"), "--figures": Out("figures", folder=True),
                         "--pdf": Out("report.pdf"), "--truth": In("mcap", "truth.mcap")},
            watchdog_s=40.0, signed=frozenset({"--offset"}), work_ci=1),
    Profile("campaign", ["campaign", In("campaign", "campaign.toml"), "-o", Out("campaign", folder=True),
                         "--workers", "1"],
            other_paths={"--px4": "a PX4 build on the workers (backend px4); refused for closed-loop"},
            watchdog_s=8.0, runs_long=True, work_ci=1, bounded=frozenset({"--workers",
                                                                          "--require-success"})),
    Profile("demo", ["demo", "--out", Out("demo", folder=True), "--spec", In("spec", "spec.toml"),
                     "--speed", "4"],
            other_paths={"--px4": "a PX4 build or source tree to fly on; tested as a missing path"},
            watchdog_s=3.0, runs_long=True, work_ci=1,
            positive=frozenset({"--speed"}), bounded=frozenset({"--speed"})),
]}

#: Extra good inputs a command reads instead of its profile's first one (same slot, other format).
ALTERNATE_INPUTS: dict[str, list[str]] = {"convert": ["tlog"], "info": ["mcap", "tlog"], "report": ["mcap"],
                                          "servo": ["servo_csv"], "replay": ["mcap"]}


# ----------------------------------------------------------------------------------------------
# good inputs and their damaged variants
# ----------------------------------------------------------------------------------------------

def sample_ulog_dir() -> Path:
    """Real sample ULogs: ``$FLATUAV_SAMPLE_DATA/ulog`` (default /work/shared/data, read-only)."""
    env = os.environ.get("FLATUAV_SAMPLE_DATA")
    root = Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "data"
    return root


#: The small real logs the matrix damages (bytes; the read-only originals are never touched).
SMALL_ULOG = "ulog/foxmcap__test_ulog.ulg"        # 364 KB, PX4 v1.15 flight, 95 topic instances
TINY_ULOG = "ulog/yulelog__short_list.ulg"        # 891 B
BIG_ULOG = "ulog/px4sih__mission_offboard.ulg"    # 14 MB: long enough to interrupt a convert
MEDIUM_ULOG = "ulog/frrs__battery_brownout.ulg"  # 3.2 MB: two converts of it overlap
TLOG = "tlog/px4_sih_mission.tlog"


def tiny_png() -> bytes:
    """A valid 1x1 PNG (the wrong-type input where a log or a TOML is wanted)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    raw = zlib.compress(b"\x00\xff\x00\x00")
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 1, 1, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", raw) + chunk(b"IEND", b""))


def wrong_type_for(kind: str, goods: dict[str, Path]) -> Path:
    """A well-formed file of another type: a TOML where a log is wanted, a PNG where a TOML is."""
    if kind in ("ulog", "mcap", "tlog", "plan", "servo_csv"):
        return goods["spec"]
    return goods["png"]


def damaged_bytes(data: bytes, how: str, seed: int) -> bytes:
    """``data`` truncated at a seeded point, or with a seeded run of bytes overwritten.

    ``how``: ``"truncated"`` (cut at a point in the middle 80 %), ``"flipped"`` (one to 50
    bytes XOR 0xFF... at seeded offsets, the issue's "50 random bytes overwritten").
    """
    rng = random.Random(f"{seed}:{how}:{len(data)}")
    if how == "truncated":
        return data[: rng.randint(max(1, len(data) // 10), max(1, len(data) * 9 // 10))]
    out = bytearray(data)
    for _ in range(rng.choice([1, 8, 50])):
        pos = rng.randrange(len(out))
        out[pos] = rng.randrange(256) if rng.random() < 0.5 else out[pos] ^ 0xFF
    return bytes(out)


#: a file-name prefix that is not valid UTF-8 (byte 0xff, as os.fsdecode gives it to argv)
NON_UTF8_PREFIX = os.fsdecode(b"\xff\xfe-")

INPUT_FAULTS = ("missing", "empty", "directory", "wrong-type", "truncated", "flipped")


def materialise_input(goods: dict[str, Path], kind: str, fault: str | None, dest: Path, seed: int) -> None:
    """Write the input ``kind`` (good, or with ``fault``) at ``dest``."""
    if fault == "missing":
        return
    if fault == "empty":
        dest.write_bytes(b"")
    elif fault == "directory":
        dest.mkdir()
    elif fault == "wrong-type":
        shutil.copyfile(wrong_type_for(kind, goods), dest)
    elif fault in ("truncated", "flipped"):
        dest.write_bytes(damaged_bytes(goods[kind].read_bytes(), fault, seed))
    elif kind not in goods:  # an optional input with no good sample (a fence): only its faults run
        raise KeyError(kind)
    else:
        shutil.copyfile(goods[kind], dest)
    if dest.is_file():
        dest.chmod(0o644)


# ----------------------------------------------------------------------------------------------
# cases
# ----------------------------------------------------------------------------------------------

@dataclass
class Case:
    """One command line with one fault, and what its outcome must be."""

    id: str
    command: str
    family: str                      # input | value | output | spec | interrupt | batch
    argv: list[Token]
    #: "fail": must exit 2 (bad input refused); "error": any non-zero; "either": 0 (complete) or a
    #: clean failure; a watchdog interrupt is accepted only when ``may_run_long``
    expect: str = "either"
    may_run_long: bool = False
    #: input slots that carry a fault: name -> (kind, fault)
    faults: dict[str, tuple[str, str]] = field(default_factory=dict)
    #: files created before the run (name -> bytes), e.g. an earlier output that must survive
    before: dict[str, bytes] = field(default_factory=dict)
    #: salvageable damage: exit 0 must come with a damage report
    damaged: bool = False
    #: edit applied to a good input before the run: name -> callable(bytes) -> bytes
    edits: dict[str, Callable[[bytes], bytes]] = field(default_factory=dict)
    seed: int = SEED
    #: run in CI even when it may do the whole work (a case the issue names)
    always_ci: bool = False


def _replace_opt(argv: list[Token], opt: str, value: Token) -> list[Token]:
    out = list(argv)
    if opt in out:
        out[out.index(opt) + 1] = value
    else:
        out += [opt, value]
    return out


def _inputs(argv: list[Token]) -> list[tuple[int, In]]:
    return [(i, t) for i, t in enumerate(argv) if isinstance(t, In)]


def input_cases(profile: Profile, seeds: int) -> list[Case]:
    """Every input slot (argv and extras) x missing/empty/directory/wrong-type/truncated/flipped."""
    cases = []
    slots = [(i, tok, None) for i, tok in _inputs(profile.argv)]
    slots += [(None, tok, opt) for opt, tok in profile.extra_paths.items() if isinstance(tok, In)]
    for index, tok, opt in slots:
        for fault in INPUT_FAULTS:
            if fault in ("truncated", "flipped") and tok.kind == "fence":
                continue  # no good fence sample to damage; its other faults run
            for k in range(seeds if fault in ("truncated", "flipped") else 1):
                argv = list(profile.argv) if opt is None else [*profile.argv, opt, tok]
                seed = SEED + k
                where = opt or ("<arg>" if index is None else _flag_of(profile.argv, index))
                cases.append(Case(
                    id=f"{profile.name}:input:{where}={tok.kind}:{fault}" + (f":s{seed}" if fault in
                                                                             ("truncated", "flipped") else ""),
                    command=profile.name, family="input", argv=argv,
                    expect="either" if fault in ("truncated", "flipped") else "fail",
                    may_run_long=profile.runs_long, faults={tok.name: (tok.kind, fault)},
                    damaged=fault in ("truncated", "flipped"), seed=seed))
    for alt in ALTERNATE_INPUTS.get(profile.name, []):
        index, tok = _inputs(profile.argv)[0]
        suffix = {"mcap": ".mcap", "tlog": ".tlog", "servo_csv": ".csv"}[alt]
        alt_tok = In(alt, Path(tok.name).stem + suffix)
        argv = list(profile.argv)
        argv[index] = alt_tok
        for fault in ("empty", "truncated", "flipped"):
            for k in range(seeds if fault != "empty" else 1):
                seed = SEED + k
                cases.append(Case(
                    id=f"{profile.name}:input:<arg>={alt}:{fault}" + (f":s{seed}" if fault != "empty" else ""),
                    command=profile.name, family="input", argv=argv,
                    expect="fail" if fault == "empty" else "either", may_run_long=profile.runs_long,
                    faults={alt_tok.name: (alt, fault)}, damaged=fault != "empty", seed=seed))
    if _inputs(profile.argv):
        # a file name that is not UTF-8 (bytes 0xff...): read like any other, or refused in one line
        index, tok = _inputs(profile.argv)[0]
        argv = list(profile.argv)
        argv[index] = In(tok.kind, NON_UTF8_PREFIX + tok.name)
        cases.append(Case(id=f"{profile.name}:input:{_flag_of(profile.argv, index)}={tok.kind}:non-utf8-name",
                          command=profile.name, family="input", argv=argv, expect="either",
                          may_run_long=profile.runs_long, always_ci=profile.name in ("convert", "report")))
    for opt, _why in profile.other_paths.items():
        cases.append(Case(id=f"{profile.name}:input:{opt}:missing", command=profile.name, family="input",
                          argv=[*profile.argv, opt, "no-such-folder"], expect="fail"))
    return cases


def _flag_of(argv: list[Token], index: int) -> str:
    prev = argv[index - 1] if index > 0 else None
    return prev if isinstance(prev, str) and prev.startswith("-") else "<arg>"


VALUES = ("nan", "inf", "-inf", "0", "-1", "1e300")


def numeric_options(command) -> list[tuple[str, str]]:
    """(flag, "int"|"float") of every numeric option of a command (discovered from its
    declarations, :class:`flatuav.commandline.Command`, not listed)."""
    found = []
    for param in command.params:
        if param.kind in ("int", "float") and not param.is_argument:
            long = [o for o in param.opts if o.startswith("--")]
            found.append(((long or param.opts)[0], param.kind))
    return found


def value_expectation(profile: Profile, opt: str, kind: str, value: str) -> tuple[str, bool]:
    """(expect, may_run_long) for ``opt value`` by the rules in the module docstring of the tests."""
    if value in ("nan", "inf", "-inf"):
        return "fail", False
    if kind == "int" and value == "1e300":
        return "fail", False  # not an integer
    if value == "-1":
        return ("either", False) if opt in profile.signed else ("fail", False)
    if value == "0":
        return ("fail", False) if opt in profile.positive else ("either", False)
    # 1e300
    if opt in profile.bounded:
        return "fail", False
    return "either", opt in profile.waits or profile.runs_long


def value_cases(profile: Profile, command) -> list[Case]:
    """Every numeric option x NaN, +-inf, 0, -1, 1e300; every number vector with one bad component."""
    cases = []
    for opt, kind in numeric_options(command):
        for value in VALUES:
            expect, long = value_expectation(profile, opt, kind, value)
            cases.append(Case(id=f"{profile.name}:value:{opt}={value}", command=profile.name, family="value",
                              argv=_replace_opt(profile.argv, opt, value), expect=expect,
                              may_run_long=long or profile.runs_long))
    for opt, good in profile.vectors.items():
        parts = good.split(",")
        bad = [",".join(["nan", *parts[1:]]), ",".join(["inf", *parts[1:]]), ",".join(["1e300", *parts[1:]]),
               ",".join(parts[:-1]), ",".join([*parts, "1"]), "x," + ",".join(parts[1:])]
        if opt == "--home":
            bad += ["91," + ",".join(parts[1:]), parts[0] + ",181," + parts[2]]
        for value in bad:
            cases.append(Case(id=f"{profile.name}:value:{opt}={value}", command=profile.name, family="value",
                              argv=_replace_opt(profile.argv, opt, value), expect="fail"))
    return cases


def output_cases(profile: Profile) -> list[Case]:
    """Every output x = an input, in a missing folder, unwritable, file/folder swapped, earlier file kept."""
    cases = []
    outs = [(opt, tok) for opt, tok in path_params(profile).items() if isinstance(tok, Out)]
    ins = [tok for tok in path_params(profile).values() if isinstance(tok, In)]
    for opt, tok in outs:
        base = list(profile.argv) if tok in profile.argv else [*profile.argv, opt, tok]
        pid = f"{profile.name}:output:{opt}"

        def mk(kind: str, value: Token, expect: str = "fail", before: dict | None = None,
               faults: dict | None = None, argv: list[Token] | None = None,
               pid: str = pid, tok: Out = tok, base: list[Token] = base) -> Case:
            return Case(id=f"{pid}:{kind}", command=profile.name, family="output",
                        argv=argv or [value if t == tok else t for t in base], expect=expect,
                        before=before or {}, faults=faults or {})
        for inp in ins:
            if inp in base:
                cases.append(mk(f"is-input-{inp.kind}", inp))
        cases.append(mk("missing-folder", f"no-such-folder/{tok.name}"))
        if not profile.runs_long:
            cases.append(mk("non-utf8-name", Out(NON_UTF8_PREFIX + tok.name, tok.folder), expect="either"))
            cases[-1].always_ci = profile.name == "convert"  # the example
        cases.append(mk("under-proc", f"/proc/flatuav-fault/{tok.name}"))      # unwritable even for root
        cases.append(mk("file-as-folder", f"a-file/{tok.name}", before={"a-file": b"not a folder\n"}))
        if tok.folder:
            cases.append(mk("is-a-file", "a-file", before={"a-file": b"not a folder\n"}))
        else:
            cases.append(mk("is-a-folder", "a-folder", before={"a-folder/": b""}))
        if ins and not profile.runs_long:
            # an earlier output of that name survives a failed run (its first input is empty)
            first = _inputs(base)[0][1] if _inputs(base) else ins[0]
            earlier = b"EARLIER OUTPUT: must survive a failed run\n"
            cases.append(mk("earlier-kept-on-failure", tok,
                            expect="fail", before={} if tok.folder else {tok.name: earlier},
                            faults={first.name: (first.kind, "empty")}))  # an empty input is always refused
    if profile.name in ("sim", "hil"):
        # a failed start must leave the previous log as it was (issue class 3)
        tok = next(t for t in profile.argv if isinstance(t, Out))
        earlier = b"EARLIER FLIGHT LOG: must survive a failed start\n"
        if profile.name == "sim":
            cases.append(Case(id="sim:output:-o:earlier-kept-port-busy", command="sim", family="output",
                              argv=list(profile.argv), expect="error", before={tok.name: earlier},
                              faults={"<port>": ("port", "busy")}))
        else:
            cases.append(Case(id="hil:output:-o:earlier-kept-no-px4", command="hil", family="output",
                              argv=list(profile.argv), expect="error", before={tok.name: earlier}))
    return cases


def spec_field_cases(sweep: bool) -> list[Case]:
    """Numeric fields of the task TOML (its [limits] first) x absurd values, through ``plan``."""
    import tomllib

    from flatuav.examples import example_path
    spec = tomllib.loads(example_path("paper_grasp").read_text())
    fields = []
    for section, table in spec.items():
        for key, value in table.items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                fields.append((section, key))
    if not sweep:  # CI: the limits (the examples) and the output rate (sample count)
        fields = [f for f in fields if f[0] == "limits"] + [("task", "output_rate_hz")]
    values = ["nan", "inf", "-inf", "0", "-1", "1e300", "1e-9"]
    cases = []
    for section, key in fields:
        for value in values:
            if not sweep and section == "limits" and value in ("1e300", "1e-9") \
                    and key not in ("speed_m_s", "accel_m_s2"):
                continue  # CI: the two absurd-limit examples; the sweep does every limit
            def edit(data: bytes, section=section, key=key, value=value) -> bytes:
                return set_toml_number(data, section, key, value)
            expect = spec_expectation(section, key, value)
            cases.append(Case(id=f"plan:spec:[{section}].{key}={value}", command="plan", family="spec",
                              argv=list(PROFILES["plan"].argv), expect=expect, edits={"spec.toml": edit}))
    return cases


#: Task-TOML fields whose 0 / -1 / 1e-9 / 1e300 must be refused (exit 2), beyond NaN and +-inf
#: (always refused). Every other value may be planned or refused in one line ("either").
SPEC_REFUSE: dict[tuple[str, str] | str, frozenset[str]] = {
    "limits": frozenset({"0", "-1", "1e-9"}),           # a limit of 1e-9 asks for an endless plan
    ("task", "output_rate_hz"): frozenset({"0", "-1", "1e300"}),   # 1e300 Hz: the sample ceiling
    ("task", "grip_tolerance_m"): frozenset({"0", "-1"}),
    ("path", "degree"): frozenset({"0", "-1", "1e-9", "1e300"}),
    ("path", "n_control_points"): frozenset({"0", "-1", "1e-9", "1e300"}),
    ("path", "rest_derivatives"): frozenset({"-1", "1e-9", "1e300"}),
    ("path", "smoothing"): frozenset({"-1"}),
    ("clearance", "margin_m"): frozenset({"-1"}),
    ("home", "lat_deg"): frozenset({"1e300"}),
    ("home", "lon_deg"): frozenset({"1e300"}),
    ("home", "alt_m"): frozenset({"1e300"}),
    "profile": frozenset({"1e300"}),
}


def spec_expectation(section: str, key: str, value: str) -> str:
    """"fail" when ``[section] key = value`` must be refused, else "either" (see :data:`SPEC_REFUSE`)."""
    if value in ("nan", "inf", "-inf"):
        return "fail"
    refused = SPEC_REFUSE.get((section, key), SPEC_REFUSE.get(section, frozenset()))
    return "fail" if value in refused else "either"


def set_toml_number(data: bytes, section: str, key: str, value: str) -> bytes:
    """``data`` (TOML) with ``[section] key`` set to ``value`` (TOML spells nan/inf the same)."""
    text = data.decode()
    lines = text.splitlines(keepends=True)
    current = None
    for i, line in enumerate(lines):
        stripped = line.strip()
        header = re.match(r"^\[([A-Za-z_][\w.-]*)\]\s*(#.*)?$", stripped)
        if header:  # a table header, not a line of an array of numbers
            current = header.group(1)
        elif current == section and re.match(rf"{re.escape(key)}\s*=", stripped):
            comment = line[line.index("#"):] if "#" in line else "\n"
            lines[i] = f"{key} = {value}  {comment}" if comment != "\n" else f"{key} = {value}\n"
            return "".join(lines).encode()
    raise KeyError(f"[{section}].{key}")


def plan_field_cases() -> list[Case]:
    """PLAN.json edits every reader must refuse: another frame, a sample at 1e9 m, NaN, a huge rate."""
    def js(fn):
        def edit(data: bytes) -> bytes:
            doc = json.loads(data)
            fn(doc)
            return json.dumps(doc).encode()
        return edit

    def far(doc):
        doc["samples"]["x"][len(doc["samples"]["x"]) // 2] = 1e9

    def nan(doc):
        doc["samples"]["z"][3] = float("nan")

    edits = {"frame=ENU": js(lambda d: d.__setitem__("frame", "ENU")),
             "sample-x=1e9": js(far),
             "sample-z=NaN": js(nan),
             "duration_s=1e300": js(lambda d: d.__setitem__("duration_s", 1e300)),
             "rate_hz=0": js(lambda d: d.__setitem__("rate_hz", 0.0)),
             "version=99": js(lambda d: d.__setitem__("version", 99))}
    cases = []
    for command in ("export", "upload", "servo", "replay", "report", "paper-sim"):
        profile = PROFILES[command]
        argv = list(profile.argv)
        if In("plan", "PLAN.json") not in argv:
            argv += ["--plan", In("plan", "PLAN.json")]
        for name, edit in edits.items():
            cases.append(Case(id=f"{command}:spec:PLAN.json:{name}", command=command, family="spec", argv=argv,
                              expect="fail", edits={"PLAN.json": edit}))
    return cases


def batch_cases() -> list[Case]:
    """``report DIR`` with unreadable logs among good ones must exit non-zero (issue class 8)."""
    return [Case(id="report:batch:folder-with-damaged-logs", command="report", family="batch",
                 argv=["report", In("logdir", "logs"), "-o", Out("reports", folder=True), "-j", "1"],
                 expect="error")]


def all_cases(subcommands: dict, sweep: bool = SWEEP) -> list[Case]:
    """The in-process matrix in a stable order: the whole of it when ``sweep``, else the CI part.

    The CI part is every case that must be refused (a refusal costs milliseconds once the command
    checks before it works) plus ``Profile.work_ci`` seeded picks per subcommand among the cases that may
    do the whole work (seconds each).
    """
    seeds = 4 if sweep else 1
    cases: list[Case] = []
    for name, profile in PROFILES.items():
        cases += input_cases(profile, seeds)
        cases += value_cases(profile, subcommands[name])
        cases += output_cases(profile)
    cases += spec_field_cases(sweep)
    cases += plan_field_cases()
    cases += batch_cases()
    if sweep:
        return cases
    rng = random.Random(SEED)
    work: dict[str, list[Case]] = {}
    for case in cases:
        if case.expect == "either" and not case.always_ci:
            work.setdefault(case.command, []).append(case)
    picked = {id(c) for name, group in work.items()
              for c in rng.sample(group, min(PROFILES[name].work_ci, len(group)))}
    return [c for c in cases if c.expect != "either" or c.always_ci or id(c) in picked]


# ----------------------------------------------------------------------------------------------
# running a case in-process
# ----------------------------------------------------------------------------------------------

@dataclass
class Outcome:
    """What a user saw: exit code, stdout, stderr, and what the harness noticed."""

    code: int | None
    out: str
    err: str
    escaped: str | None = None      # an exception that left flatuav.cli.main (a traceback)
    watchdog: bool = False          # still running at the watchdog: it was interrupted (SIGINT)
    hung: bool = False              # did not end after the interrupt either
    seconds: float = 0.0


class Hung(BaseException):
    """The command did not end within the grace time after its watchdog interrupt."""


def free_port(proto: str) -> int:
    """A port nothing listens on right now (bind port 0, read it, close)."""
    kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_in_use(proto: str, port: int) -> bool:
    """True when a socket of this machine is bound to ``port`` (UDP) or listens on it (TCP), read
    from /proc/net (binding the port to find out could take it from the process being waited for)."""
    listen = "0A"  # TCP_LISTEN in include/net/tcp_states.h; a bound UDP socket is 07 (TCP_CLOSE)
    for table in (f"/proc/net/{proto}", f"/proc/net/{proto}6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            fields = row.split()
            if int(fields[1].rsplit(":", 1)[1], 16) == port and (proto == "udp" or fields[3] == listen):
                return True
    return False


@dataclass
class Prepared:
    """A case materialised in its folder: the argv, and what exists before the run."""

    argv: list[str]
    folder: Path
    before: dict[str, str]           # relative path -> sha256 (or "<dir>")
    outputs: list[Path]              # declared outputs of this command line
    keep_open: list = field(default_factory=list)   # sockets / pty fds held during the run


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def snapshot(folder: Path) -> dict[str, str]:
    """Every file and folder under ``folder`` (relative path -> sha256, folders -> "<dir>")."""
    found = {}
    for path in sorted(folder.rglob("*")):
        rel = str(path.relative_to(folder))
        found[rel] = "<dir>" if path.is_dir() else sha256(path) if path.is_file() else "<other>"
    return found


def prepare(case: Case, goods: dict[str, Path], folder: Path) -> Prepared:
    """Create the case's inputs in ``folder`` and return the concrete argv."""
    argv: list[str] = []
    outputs: list[Path] = []
    keep: list = []
    for name, content in case.before.items():
        path = folder / name.rstrip("/")
        path.parent.mkdir(parents=True, exist_ok=True)
        if name.endswith("/"):
            path.mkdir(exist_ok=True)
        else:
            path.write_bytes(content)
    for tok in case.argv:
        if isinstance(tok, In):
            dest = folder / tok.name
            if not dest.exists() and not dest.is_symlink():
                kind, fault = case.faults.get(tok.name, (tok.kind, None))
                if kind == "logdir":
                    make_log_folder(goods, dest)
                else:
                    materialise_input(goods, kind, fault, dest, case.seed)
                if tok.name in case.edits:
                    dest.write_bytes(case.edits[tok.name](dest.read_bytes()))
            argv.append(str(dest))
        elif isinstance(tok, Out):
            argv.append(str(folder / tok.name))
            outputs.append(folder / tok.name)
        elif isinstance(tok, Port):
            if "<port>" in case.faults:  # the port is busy: hold it bound during the run
                kind = socket.SOCK_DGRAM if tok.proto == "udp" else socket.SOCK_STREAM
                s = socket.socket(socket.AF_INET, kind)
                s.bind(("127.0.0.1", 0))
                if tok.proto == "tcp":
                    s.listen()
                keep.append(s)
                port = s.getsockname()[1]
            else:
                port = free_port(tok.proto)
            argv.append(f"127.0.0.1:{port}" if tok.remote else
                        f"udpin://127.0.0.1:{port}" if argv and argv[-1] == "--connect" else str(port))
        elif isinstance(tok, Pty):
            master, slave = os.openpty()
            keep += [master, slave]
            argv.append(os.ttyname(slave))
        elif isinstance(tok, str) and not os.path.isabs(tok) and "/" in tok and not tok.startswith("-") \
                and "://" not in tok:
            argv.append(str(folder / tok))   # a bad output path relative to the case folder
        else:
            argv.append(tok)
    return Prepared(argv=argv, folder=folder, before=snapshot(folder), outputs=outputs, keep_open=keep)


def make_log_folder(goods: dict[str, Path], dest: Path) -> None:
    """A folder of logs for ``report DIR``: two good ones, an empty one and a truncated one."""
    dest.mkdir()
    shutil.copyfile(goods["ulog"], dest / "good1.ulg")
    shutil.copyfile(goods["tiny_ulog"], dest / "good2.ulg")
    (dest / "empty.ulg").write_bytes(b"")
    (dest / "truncated.ulg").write_bytes(goods["ulog"].read_bytes()[:200])
    for p in dest.iterdir():
        p.chmod(0o644)


def run_in_process(argv: list[str], capfd, watchdog_s: float, grace_s: float = 10.0) -> Outcome:
    """Run ``flatuav argv`` through :func:`flatuav.cli.main` with stdout/stderr captured at the fd.

    A SIGALRM watchdog interrupts the command after ``watchdog_s`` exactly as Ctrl-C would
    (:class:`~flatuav.errors.Interrupted` for SIGINT); if it has not ended ``grace_s`` later the
    run is abandoned as hung. The address space is capped at :data:`MEMORY_HEADROOM_BYTES` above
    the test process's, so an input that makes a command allocate tens of GiB fails here instead
    of taking the machine down.
    """
    from flatuav.cli import main
    from flatuav.errors import Interrupted

    state = {"fired": 0}

    def alarm(_signum, _frame):
        state["fired"] += 1
        if state["fired"] == 1:
            signal.setitimer(signal.ITIMER_REAL, grace_s)
            raise Interrupted(signal.SIGINT)
        raise Hung()

    capfd.readouterr()
    old_alarm = signal.signal(signal.SIGALRM, alarm)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    limit = _address_space() + MEMORY_HEADROOM_BYTES
    if hard == resource.RLIM_INFINITY or limit < hard:
        resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    start = time.monotonic()
    code: int | None = None
    escaped = None
    hung = False
    try:
        signal.setitimer(signal.ITIMER_REAL, watchdog_s)
        try:
            code = main(argv)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
    except Hung:
        hung = True
    except Interrupted as exc:  # the watchdog fired outside main's handlers (before or after them)
        escaped = f"Interrupted({exc}) escaped flatuav.cli.main"
    except SystemExit as exc:
        escaped = f"SystemExit({exc.code!r}) escaped flatuav.cli.main"
    except BaseException as exc:  # noqa: BLE001 - the point: anything leaving main is a traceback
        import traceback
        escaped = "".join(traceback.format_exception(exc))
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
        signal.signal(signal.SIGALRM, old_alarm)
    seconds = time.monotonic() - start
    captured = capfd.readouterr()
    return Outcome(code=code, out=captured.out, err=captured.err, escaped=escaped,
                   watchdog=state["fired"] >= 1, hung=hung, seconds=seconds)


def _address_space() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


# ----------------------------------------------------------------------------------------------
# the guarantees
# ----------------------------------------------------------------------------------------------

def error_lines(err: str) -> list[str]:
    """The non-empty lines of stderr (stderr is not a TTY here: no progress bar belongs in it)."""
    return [line for line in err.splitlines() if line.strip()]


def named_in(rel: str, text: str) -> bool:
    """Whether ``text`` names the file ``rel`` (its name; a non-UTF-8 prefix may print as escapes)."""
    name = Path(rel).name
    return name.removeprefix(NON_UTF8_PREFIX) in text


def is_marked(line: str, command: str) -> bool:
    """A stderr line that says what it is: the error, a warning, or the command's own status line."""
    return line.startswith(("error: ", "warning: ", f"flatuav {command}: ", f"flatuav {command} "))


def error_line(err: str) -> str:
    """The line a user reads as the error: the last ``error:`` line, else the last line of stderr."""
    lines = error_lines(err)
    errors = [line for line in lines if line.startswith("error: ")]
    return errors[-1] if errors else (lines[-1] if lines else "")


def problems(case: Case, prep: Prepared, outcome: Outcome) -> list[str]:
    """Every broken guarantee of ``outcome`` (empty: the case passes). Each problem is one line."""
    found: list[str] = []
    lines = error_lines(outcome.err)
    first = error_line(outcome.err)
    if outcome.hung:
        found.append("hung: still running after the interrupt and its grace time")
    if outcome.escaped:
        found.append("exception escaped main: " + outcome.escaped.strip().splitlines()[-1][:200])
    if TRACEBACK in outcome.out or TRACEBACK in outcome.err:
        found.append("traceback printed: " + last_traceback_line(outcome.out + outcome.err))
    code = outcome.code
    if code is None:
        return found
    interrupted = outcome.watchdog and code in (130, 143)
    if outcome.watchdog and not case.may_run_long:
        found.append(f"still running after {outcome.seconds:.1f} s (watchdog interrupted it; "
                     f"expected {'a refusal' if case.expect == 'fail' else 'an end'} before)")
    if outcome.watchdog and code not in (130, 143):
        found.append(f"exit {code} after SIGINT (expected 130)")
    if case.expect == "fail" and not interrupted and code != 2:
        found.append(f"exit {code}, expected 2 (bad input refused)" + (f": {first[:160]}" if first else ""))
    if case.expect == "error" and code == 0:
        found.append("exit 0 although something failed")
    if code != 0:
        errors = [line for line in lines if line.startswith("error: ")]
        unmarked = [line for line in lines if not is_marked(line, case.command)]
        if len(errors) != 1:
            found.append(f"{len(errors)} 'error:' lines on stderr, expected one: " + " | ".join(lines)[:300])
        elif lines[-1] != errors[0]:
            found.append(f"the error line is not the last line on stderr: {' | '.join(lines)[-300:]}")
        if unmarked:
            found.append(f"{len(unmarked)} unmarked line(s) on a non-TTY stderr besides the error "
                         f"(progress bar, wrapped or stray text): " + " | ".join(unmarked)[:300])
        if interrupted and errors and not INTERRUPT_LINE.match(errors[-1]):
            found.append(f"interrupt line is not 'error: interrupted by SIG...': {errors[-1][:160]}")
        if errors and len(errors[-1]) > 400:
            found.append(f"error line is {len(errors[-1])} characters long")
    after = snapshot(prep.folder)
    partial = [p for p in after if ".partial" in Path(p).name]
    if partial:
        found.append(f"partial output left: {', '.join(partial)}")
    outputs = {str(p.relative_to(prep.folder)) for p in prep.outputs if prep.folder in p.parents}
    inside = lambda rel: any(rel == o or rel.startswith(o + "/") for o in outputs)  # noqa: E731
    for rel, digest in prep.before.items():
        now = after.get(rel)
        if now == digest:
            continue
        if inside(rel) and code == 0:
            continue  # an output replaced by a complete run
        if inside(rel) and interrupted and named_in(rel, outcome.err):
            continue  # replaced and named in the interrupt line
        what = "input" if not inside(rel) else "earlier output"
        found.append(f"{what} {rel} {'deleted' if now is None else 'changed'} by a run that exited {code}")
    new = [rel for rel in after if rel not in prep.before and ".partial" not in rel]
    for rel in new:
        top = rel.split("/")[0]
        if code == 0:
            if not inside(rel) and after[rel] != "<dir>":
                found.append(f"wrote {rel}, which is not one of its outputs")
            continue
        named = named_in(rel, outcome.err) or named_in(top, outcome.err)
        if after[rel] == "<dir>" and not any(r.startswith(rel + "/") for r in new):
            continue  # an empty folder the command created (harmless, nothing half-written)
        if not named:
            found.append(f"output {rel} left behind by a run that exited {code}, not named on stderr")
    if code == 0:
        for out in prep.outputs:
            if not out.exists():
                found.append(f"exit 0 but {out.name} was not written")
            elif out.is_file() and out.stat().st_size == 0:
                found.append(f"exit 0 but {out.name} is empty")
        if case.damaged and _needs_damage_report(case) and not DAMAGE_WORDS.search(outcome.out + outcome.err):
            found.append("exit 0 on a damaged input without a damage report")
    return found


def record(case_id: str, family: str, argv: list[str], code: int | None, seconds: float, first_line: str,
           found: list[str], note: str = "") -> None:
    """Append one case's result to ``$FLATUAV_FAULT_REPORT`` (JSON lines), when that is set."""
    target = os.environ.get("FLATUAV_FAULT_REPORT")
    if not target:
        return
    row = {"id": case_id, "family": family, "argv": argv, "code": code, "seconds": round(seconds, 2),
           "stderr": first_line[:300], "problems": found, "note": note}
    with open(target, "a") as f:
        f.write(json.dumps(row) + "\n")


def _needs_damage_report(case: Case) -> bool:
    """Truncated logs must be reported (a byte flip may land in data and leave a valid log)."""
    return any(kind in ("ulog", "mcap", "tlog") and fault == "truncated" for kind, fault in case.faults.values())


def last_traceback_line(text: str) -> str:
    tail = text[text.rfind(TRACEBACK):].strip().splitlines()
    return tail[-1][:200] if tail else ""


def finite_duration_s(text: str) -> float | None:
    """The duration ``info`` prints (``duration  33.82 s``), or None."""
    m = re.search(r"duration\s*│?\s*([0-9.eE+]+)\s*s", text)
    return float(m.group(1)) if m else None


def isfinite(x: float) -> bool:
    return math.isfinite(x)
