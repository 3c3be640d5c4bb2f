"""Shared validation: every bad number, port, host or home gives one line naming the option."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flatuav.errors import InputError
from flatuav.validate import (
    CEILINGS,
    check_ceiling,
    finite,
    geodetic_home,
    host_port,
    in_range,
    integer,
    mavsdk_url,
    parse_home,
    port,
    positive,
    resolve_host,
    url_host,
    vector3,
)

BAD_NUMBERS = [math.nan, math.inf, -math.inf, "nan", "1e400", "x", None]


@pytest.mark.parametrize("value", BAD_NUMBERS)
def test_non_finite_values_are_refused_with_the_option_named(value: object) -> None:
    with pytest.raises(InputError, match="--speed") as err:
        finite(value, "--speed", "x real time")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(("value", "ok"), [(0.0, False), (1e-9, True), (4.0, True), (4.0001, False),
                                           (-1.0, False), (1e300, False)])
def test_in_range_open_and_closed_bounds(value: float, ok: bool) -> None:
    if ok:
        assert in_range(value, "[limits].speed_m_s", 0.0, 4.0, "m/s", low_open=True) == value
    else:
        with pytest.raises(InputError, match=r"\[limits\]\.speed_m_s must be > 0 and <= 4 \(m/s\)"):
            in_range(value, "[limits].speed_m_s", 0.0, 4.0, "m/s", low_open=True)


@pytest.mark.parametrize("value", [0, -1, 65536, True, 3.5])
def test_ports_outside_1_to_65535_are_refused(value: object) -> None:
    with pytest.raises(InputError, match="--port must be a port number 1..65535"):
        port(value, "--port")  # type: ignore[arg-type]


def test_host_names_resolve_once_and_a_typo_is_named() -> None:
    assert resolve_host("localhost", "--api-remote") == "127.0.0.1"
    assert host_port("localhost:14540", "--api-remote") == ("127.0.0.1", 14540)
    with pytest.raises(InputError, match="host 'localhsot' not found"):
        host_port("localhsot:14540", "--api-remote")
    with pytest.raises(InputError, match="HOST:PORT"):
        host_port("14540", "--api-remote")


def test_vectors_and_homes() -> None:
    assert vector3("0.2,0,0.4", "--mag", "gauss", "NED") == (0.2, 0.0, 0.4)
    with pytest.raises(InputError, match="--mag must be a finite number"):
        vector3("nan,0,0", "--mag", "gauss", "NED")
    with pytest.raises(InputError, match="three numbers"):
        vector3("1,2", "--mag", "gauss", "NED")
    assert geodetic_home(47.4, 8.5, 488.0) == (47.4, 8.5, 488.0)
    with pytest.raises(InputError, match="--home latitude must be >= -90 and <= 90"):
        geodetic_home(91.0, 0.0, 0.0, "--home")


def test_ceilings_name_the_field_and_the_ceiling() -> None:
    check_ceiling("plan duration", 10.0, CEILINGS.plan_duration_s, "s")
    with pytest.raises(InputError, match="plan duration is 1e\\+09 s, above the ceiling of 600 s"):
        check_ceiling("plan duration", 1e9, CEILINGS.plan_duration_s, "s")
    with pytest.raises(InputError, match="above the ceiling"):
        check_ceiling("samples", math.nan, CEILINGS.plan_samples)


def test_integers_positives_and_port_zero() -> None:
    assert integer(3, "--servo-number", 1, 16) == 3
    for bad in (-1, 17, 3.0, True, "3"):
        with pytest.raises(InputError, match="--servo-number must be"):
            integer(bad, "--servo-number", 1, 16)  # type: ignore[arg-type]
    assert positive(1e-9, "--timeout", "s") == 1e-9
    with pytest.raises(InputError, match=r"--timeout must be > 0 \(s\), got 0"):
        positive(0.0, "--timeout", "s")
    assert port(0, "--api-port", allow_zero=True) == 0
    with pytest.raises(InputError, match=r"--api-port must be a port number 0..65535 \(0: any free port\)"):
        port(-1, "--api-port", allow_zero=True)


def test_home_text_and_mavsdk_urls() -> None:
    home = parse_home("47.397742,8.545594,488.0")
    assert (home.lat_deg, home.lon_deg, home.alt_m) == (47.397742, 8.545594, 488.0)
    with pytest.raises(InputError, match="--home must be a finite number"):
        parse_home("inf,0,0")
    assert mavsdk_url("udpin://0.0.0.0:14540") == "udpin://0.0.0.0:14540"
    assert mavsdk_url("serial:///dev/ttyUSB0:57600") == "serial:///dev/ttyUSB0:57600"
    with pytest.raises(InputError, match="--connect: host 'localhsot' not found"):
        mavsdk_url("udpout://localhsot:14540")
    with pytest.raises(InputError, match="unknown connection scheme 'http'"):
        mavsdk_url("http://127.0.0.1:14540")
    with pytest.raises(InputError, match="must be a MAVSDK URL"):
        mavsdk_url("127.0.0.1:14540")
    assert url_host("rerun+http://localhost:9876/proxy", "--connect") == "rerun+http://localhost:9876/proxy"
    with pytest.raises(InputError, match="--connect: host 'localhsot' not found"):
        url_host("rerun+http://localhsot:9876/proxy", "--connect")
    with pytest.raises(InputError, match="--connect must be a URL"):
        url_host("127.0.0.1", "--connect")


@pytest.mark.parametrize(("argv", "message"), [
    (["replay", "x.ulg", "--spawn", "--plan-start", "nan"], "--plan-start must be a finite number (s since boot)"),
    (["replay", "x.ulg", "--spawn", "--at", "-1"], "--at must be >= 0 and <= 1e+09 (s since boot), got -1"),
    (["replay", "x.ulg", "--spawn", "--at", "1e300"], "--at must be >= 0 and <= 1e+09"),
    (["report", "x.ulg", "--offset", "inf"], "--offset must be a finite number (s since boot)"),
    (["report", "x.ulg", "--offset", "1e300"], "--offset must be >= -1e+09 and <= 1e+09"),
    (["report", "x.ulg", "--jobs", "-1"], "--jobs must be >= 0 and <= 256"),
])  # fmt: skip
def test_replay_and_report_options_are_checked_before_the_log_is_read(
        argv: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from flatuav.cli import main

    log = tmp_path / "x.ulg"
    log.write_bytes(b"not read")
    argv = [str(log) if a == "x.ulg" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.ulg"]
