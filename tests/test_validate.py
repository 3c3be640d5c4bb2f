"""Shared validation: every bad number, port, host or home gives one line naming the option."""

from __future__ import annotations

import math

import pytest

from flatuav.errors import InputError
from flatuav.validate import (
    CEILINGS,
    check_ceiling,
    finite,
    geodetic_home,
    host_port,
    in_range,
    port,
    resolve_host,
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
