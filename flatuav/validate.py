"""Validation of numeric options, spec fields and addresses, shared by every command and reader.
Each check returns the clean value or raises :class:`flatuav.errors.InputError` naming the option
or field, the rule and the value; :data:`CEILINGS` bound resources before any allocation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import InputError

if TYPE_CHECKING:
    from .geodesy import Home

__all__ = [
    "CEILINGS",
    "Ceilings",
    "MAX_LOG_TIME_S",
    "check_ceiling",
    "finite",
    "geodetic_home",
    "grid_points",
    "host_port",
    "in_range",
    "integer",
    "mavsdk_url",
    "parse_home",
    "port",
    "positive",
    "resolve_host",
    "url_host",
    "vector3",
]


@dataclass(frozen=True)
class Ceilings:
    """Resource ceilings: past one of them a command refuses its input before allocating memory.

    Each is checked where the size is first known (the timing's duration before any time grid is
    built, a PLAN.json's size before it is parsed, a column's length before it becomes an array).
    docs/reference/resource-ceilings.md lists them; at the ceilings a command stays
    near 1 GiB of memory (``flatuav plan`` of a 496 s plan: 0.89 GiB, 92 s).
    """

    plan_duration_s: float = 600.0
    """Longest plan, s (10 min; a grasp manoeuvre lasts seconds). Every dense time grid of
    planning (2 kHz slow-down check, 1 kHz certification and flatness map) scales with it."""
    plan_samples: int = 600_001
    """Most samples in a PLAN.json (the longest plan at the highest output rate, 1 kHz)."""
    plan_file_bytes: int = 128 << 20
    """Largest PLAN.json written or read, bytes (128 MiB; parsing it takes about 0.5 GiB). A 600 s
    plan with every column at 50 Hz is about 12 MB; at 1 kHz only some 330 s fit."""
    timing_grid_points: int = 2_000_000
    """Most points of one dense time grid (the 2 kHz slow-down check of the longest plan: 1.2 M)."""
    mission_items: int = 2000
    """Most mission items (PX4 v1.14 dataman: DM_KEY_WAYPOINTS_OFFBOARD_0_MAX = 2000)."""
    polyline_points: int = 1_000_000
    """Most points of a path polyline handled by the exporter or the analysis (legs every 2 cm)."""
    setpoints: int = 600_001
    """Most offboard setpoints streamed (the longest plan at 1 kHz). Servo schedules keep their
    own protocol bound, ``flatuav.firmware_bridge.servo.MAX_SCHEDULE_FRAMES`` (24 h at 50 Hz)."""
    leg_length_m: float = 10_000.0
    """Longest distance of any planned point from the NED origin, m (PX4 refuses far missions too)."""
    bound_value: float = 1e6
    """Largest kinematic bound of ``[limits]`` (m/s, m/s^2, m/s^3, rad/s); squared and cubed by the
    timing, so 1e300 would overflow. Leave an optional bound out rather than making it huge."""


CEILINGS = Ceilings()

#: Largest time since boot a log option may name (``--offset``, ``--plan-start``, ``--at``): 31 years.
MAX_LOG_TIME_S = 1e9


def check_ceiling(what: str, value: float, ceiling: float, unit: str = "", cause: str = "") -> None:
    """Refuse ``value`` above ``ceiling``, naming ``what``, the documented ceiling and ``cause``.

    ``what`` names the field or quantity ("the plan's duration"); ``cause`` (optional) says which
    input made it so ("[limits].accel_m_s2 = 1e-09 is too small").
    """
    if not math.isfinite(value) or value > ceiling:
        suffix = f" {unit}" if unit else ""
        why = f": {cause}" if cause else ""
        raise InputError(f"{what} is {_figure(value)}{suffix}, above the ceiling of "
                         f"{_figure(ceiling)}{suffix}{why} (see docs/reference/resource-ceilings.md)")


def _figure(value: float) -> str:
    """Counts as integers (400000001, not 4e+08), other values to 6 significant digits."""
    if math.isfinite(value) and float(value).is_integer() and abs(value) < 1e9:
        return str(int(value))
    return f"{value:.6g}"


def grid_points(duration_s: float, rate_hz: float, what: str, cause: str = "") -> int:
    """Number of points of a time grid ``0 .. duration_s`` at ``rate_hz`` (both ends included),
    checked against :attr:`Ceilings.timing_grid_points` before anything is allocated."""
    points = duration_s * rate_hz + 1.0 if math.isfinite(duration_s * rate_hz) else math.inf
    check_ceiling(f"the {what} grid ({duration_s:.3g} s at {rate_hz:g} Hz)", points,
                  CEILINGS.timing_grid_points, "points", cause)
    return int(points)


def finite(value: float, option: str, unit: str = "") -> float:
    """``value`` as a float when it is a finite number (not NaN or ±inf)."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{option} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise InputError(f"{option} must be a finite number{_in(unit)}, got {value!r}")
    return number


def in_range(value: float, option: str, low: float | None = None, high: float | None = None,
             unit: str = "", low_open: bool = False, high_open: bool = False) -> float:
    """``value`` when finite and inside [low, high] (bounds open when ``*_open``; None: unbounded)."""
    number = finite(value, option, unit)
    too_low = low is not None and (number <= low if low_open else number < low)
    too_high = high is not None and (number >= high if high_open else number > high)
    if too_low or too_high:
        lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
        hi = "" if high is None else f"{'<' if high_open else '<='} {high:g}"
        rule = " and ".join(part for part in (lo, hi) if part)
        raise InputError(f"{option} must be {rule}{_in(unit)}, got {number:g}")
    return number


def positive(value: float, option: str, unit: str = "", high: float | None = None) -> float:
    """``value`` when finite and > 0 (and <= ``high`` when given)."""
    return in_range(value, option, 0.0, high, unit, low_open=True)


def integer(value: int, option: str, low: int | None = None, high: int | None = None,
            unit: str = "") -> int:
    """``value`` when it is an integer inside [low, high] (None: unbounded on that side)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{option} must be a whole number{_in(unit)}, got {value!r}")
    if (low is not None and value < low) or (high is not None and value > high):
        lo = "" if low is None else f">= {low}"
        hi = "" if high is None else f"<= {high}"
        rule = " and ".join(part for part in (lo, hi) if part)
        raise InputError(f"{option} must be {rule}{_in(unit)}, got {value}")
    return value


def port(value: int, option: str, allow_zero: bool = False) -> int:
    """A UDP/TCP port number 1..65535 (0 too with ``allow_zero``: the OS picks a free port)."""
    low = 0 if allow_zero else 1
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 65535:
        raise InputError(f"{option} must be a port number {low}..65535"
                         f"{' (0: any free port)' if allow_zero else ''}, got {value!r}")
    return value


def resolve_host(host: str, option: str) -> str:
    """Resolve ``host`` once, up front; return its IPv4 address (a typo fails here, clearly)."""
    try:
        import socket  # here: flatuav --help never resolves a host

        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError):
        raise InputError(f"{option}: host {host!r} not found (a typo? use an address such as "
                         "127.0.0.1)") from None
    return str(infos[0][4][0])


def host_port(text: str, option: str) -> tuple[str, int]:
    """``HOST:PORT`` → (resolved IPv4 address, port)."""
    host, sep, number = text.rpartition(":")
    if not sep or not host or not number.isdigit():
        raise InputError(f"{option} must be HOST:PORT, got {text!r}")
    return resolve_host(host, option), port(int(number), option)


def vector3(text: str, option: str, unit: str, frame: str,
            max_abs: float | None = None) -> tuple[float, float, float]:
    """``X,Y,Z`` → three finite floats, each within ±``max_abs`` when given (the message names the
    unit and frame)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise InputError(f"{option} must be three numbers X,Y,Z ({unit}, {frame}), got {text!r}")
    x, y, z = (finite(p, option, unit) for p in parts)
    if max_abs is not None and max(abs(x), abs(y), abs(z)) > max_abs:
        raise InputError(f"{option} components must be within ±{max_abs:g} {unit} ({frame}), "
                         f"got {text!r}")
    return x, y, z


def geodetic_home(lat_deg: float, lon_deg: float, alt_m: float,
                  option: str = "home") -> tuple[float, float, float]:
    """Check a WGS-84 home: latitude [-90, 90] deg, longitude [-180, 180] deg, altitude AMSL."""
    return (in_range(lat_deg, f"{option} latitude", -90.0, 90.0, "deg"),
            in_range(lon_deg, f"{option} longitude", -180.0, 180.0, "deg"),
            in_range(alt_m, f"{option} altitude", -500.0, 12_000.0, "m AMSL"))


def parse_home(text: str, option: str = "--home") -> Home:
    """``LAT,LON,ALT`` (deg, deg, m AMSL, WGS-84) -> a checked :class:`flatuav.geodesy.Home`."""
    from .geodesy import Home

    parts = text.split(",")
    if len(parts) != 3:
        raise InputError(f"{option} must be LAT,LON,ALT (deg, deg, m AMSL), got {text!r}")
    lat, lon, alt = (finite(p, option, "deg, deg, m AMSL") for p in parts)
    return Home(*geodetic_home(lat, lon, alt, option))


#: MAVSDK connection URL schemes with a network address (``serial://`` has a device instead).
_NETWORK_SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "udp", "tcp")


def mavsdk_url(url: str, option: str = "--connect") -> str:
    """Check a MAVSDK connection URL; a network host is resolved once, here (the URL keeps its name).

    ``udpin://0.0.0.0:14540``, ``udpout://HOST:PORT``, ``tcpout://HOST:PORT``, ``tcpin://...``;
    ``serial:///dev/ttyUSB0:57600`` is passed on unchanged.
    """
    scheme, sep, rest = url.partition("://")
    if not sep or not rest:
        raise InputError(f"{option} must be a MAVSDK URL such as udpin://0.0.0.0:14540, got {url!r}")
    if scheme in ("serial", "serial_flowcontrol"):
        return url
    if scheme not in _NETWORK_SCHEMES:
        raise InputError(f"{option}: unknown connection scheme {scheme!r} in {url!r} (use udpin, "
                         "udpout, tcpin, tcpout or serial)")
    host_port(rest, option)
    return url


def url_host(url: str, option: str) -> str:
    """Check a URL with a network host (e.g. ``rerun+http://127.0.0.1:9876/proxy``): the host is
    resolved once, here, and a port must be 1..65535; returns ``url`` unchanged."""
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(url)
        port_number = parts.port
    except ValueError:
        raise InputError(f"{option} must be a URL such as rerun+http://127.0.0.1:9876/proxy, got {url!r}") \
            from None
    if not parts.scheme or not parts.hostname:
        raise InputError(f"{option} must be a URL such as rerun+http://127.0.0.1:9876/proxy, got {url!r}")
    resolve_host(parts.hostname, option)
    if port_number is not None:
        port(port_number, option)
    return url


def _in(unit: str) -> str:
    return f" ({unit})" if unit else ""
