"""The geodetic home of the local NED frame, and local NED <-> WGS-84 around it.

Frames: local NED (m) about a :class:`Home` (WGS-84 deg, altitude m AMSL = home altitude - down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymap3d

from .errors import InputError

#: PX4's CONSTANTS_RADIUS_OF_EARTH (src/lib/geo/geo.h), metres.
PX4_EARTH_RADIUS_M = 6371000.0
PROJECTIONS = ("pymap3d", "px4")

__all__ = [
    "PROJECTIONS", "PX4_EARTH_RADIUS_M", "PX4_SITL_HOME", "Home", "geodetic_to_ned", "home_from_task",
    "ned_to_geodetic", "projection_difference_m", "px4_project", "px4_reproject",
]  # fmt: skip


@dataclass(frozen=True)
class Home:
    """Origin of the local NED frame: WGS-84 latitude/longitude (deg) and altitude (m AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """North, east (m) of a point, PX4's projection (:func:`px4_project`)."""
        north, east = px4_project(lat_deg, lon_deg, self)
        return float(north), float(east)

    def to_lat_lon(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Latitude, longitude (deg) of a local NED point, PX4's projection (:func:`px4_reproject`)."""
        if type(north_m) is float and type(east_m) is float:  # a simulator's 4 ms step: math only
            lat, lon = _reproject(north_m / PX4_EARTH_RADIUS_M, east_m / PX4_EARTH_RADIUS_M,
                                  math.radians(self.lat_deg), math.radians(self.lon_deg), math)
            return math.degrees(lat), math.degrees(lon)
        lat, lon = px4_reproject(north_m, east_m, self)
        return float(lat), float(lon)


#: PX4 SITL's default home (``PX4_HOME_LAT``/``LON``/``ALT``: Zurich), the built-in vehicle's default.
PX4_SITL_HOME = Home(47.397742, 8.545594, 488.0)


def home_from_task(task: dict[str, Any], source: str) -> Home:
    """Read ``task.home`` = {lat_deg, lon_deg, alt_m} of a plan.

    Raises
    ------
    flatuav.errors.InputError
        ``home`` missing, a field missing or not a number, latitude outside [-90, 90] or longitude
        outside [-180, 180].
    """
    home = task.get("home") if isinstance(task, dict) else None
    if not isinstance(home, dict):
        raise InputError(f"{source}: task.home missing (need lat_deg, lon_deg, alt_m of the NED origin)")
    vals = {}
    for key in ("lat_deg", "lon_deg", "alt_m"):
        val = home.get(key)
        if isinstance(val, bool) or not isinstance(val, int | float) or not np.isfinite(val):
            raise InputError(f"{source}: task.home.{key} must be a finite number, got {val!r}")
        vals[key] = float(val)
    if not -90.0 <= vals["lat_deg"] <= 90.0:
        raise InputError(f"{source}: task.home.lat_deg must be in [-90, 90], got {vals['lat_deg']}")
    if not -180.0 <= vals["lon_deg"] <= 180.0:
        raise InputError(f"{source}: task.home.lon_deg must be in [-180, 180], got {vals['lon_deg']}")
    return Home(**vals)


def ned_to_geodetic(
    ned_m: np.ndarray, home: Home, projection: str = "pymap3d"
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local NED points to WGS-84.

    Frames: local NED (x north, y east, z down, metres) with its origin at a :class:`Home` (WGS-84
    latitude/longitude in degrees, altitude in metres AMSL); altitude = home altitude - down.

    Two projections:

    - ``"pymap3d"`` (the default, what the exporter writes): the exact ellipsoidal local-tangent-plane
      transform of pymap3d (``ned2geodetic`` / ``geodetic2ned``, WGS-84). Round trip error is below a
      micrometre.
    - ``"px4"``: PX4's own map projection, the azimuthal equidistant projection on a sphere of radius
      ``CONSTANTS_RADIUS_OF_EARTH`` = 6 371 000 m (PX4-Autopilot ``src/lib/geo/geo.cpp``,
      ``MapProjection::project`` / ``MapProjection::reproject``; radius in ``src/lib/geo/geo.h``), which
      the built-in vehicle and the HIL bridge use as PX4 does (:meth:`Home.to_ned`,
      :meth:`Home.to_lat_lon`). PX4 turns a mission waypoint back into its local frame with this
      projection, so a point written with ``"px4"`` lands exactly on the plan's local position in
      PX4; one written with ``"pymap3d"`` lands off by the difference of the two projections, which
      :func:`projection_difference_m` measures: the sphere's radius is 0.3 % short of WGS-84's prime
      vertical radius, so the offset grows to about 3 mm per metre east of home at 47 deg N (4.5 cm at
      15 m east; 7 mm at 100 m north). PX4 computes x/y in float32; this module stays in float64.

    Parameters
    ----------
    ned_m:
        (N, 3) or (3,) positions, metres, NED about ``home``.
    home:
        The NED origin.
    projection:
        ``"pymap3d"`` (ellipsoidal, exact) or ``"px4"`` (PX4's spherical azimuthal equidistant).

    Returns
    -------
    lat_deg, lon_deg, alt_m:
        Arrays of shape (N,) (or scalars for a (3,) input); ``alt_m`` AMSL like ``home.alt_m``.
    """
    ned = np.asarray(ned_m, dtype=float)
    n, e, d = ned[..., 0], ned[..., 1], ned[..., 2]
    if projection == "pymap3d":
        lat, lon, alt = pymap3d.ned2geodetic(n, e, d, home.lat_deg, home.lon_deg, home.alt_m)
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)
    if projection == "px4":
        lat, lon = px4_reproject(n, e, home)
        return lat, lon, home.alt_m - d
    raise InputError(f"projection must be one of {', '.join(PROJECTIONS)}, got {projection!r}")


def geodetic_to_ned(
    lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray, home: Home, projection: str = "pymap3d"
) -> np.ndarray:
    """WGS-84 points to local NED about ``home``; returns (N, 3) metres (or (3,) for scalars)."""
    if projection == "pymap3d":
        n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    elif projection == "px4":
        n, e = px4_project(lat_deg, lon_deg, home)
        d = home.alt_m - np.asarray(alt_m, dtype=float)
    else:
        raise InputError(f"projection must be one of {', '.join(PROJECTIONS)}, got {projection!r}")
    return np.stack([np.asarray(n, float), np.asarray(e, float), np.asarray(d, float)], axis=-1)


def px4_project(lat_deg: np.ndarray, lon_deg: np.ndarray, home: Home) -> tuple[np.ndarray, np.ndarray]:
    """PX4 ``MapProjection::project``: WGS-84 lat/lon (deg) to local north/east (m), float64."""
    ref = (math.radians(home.lat_deg), math.radians(home.lon_deg))
    if np.ndim(lat_deg) == 0 and np.ndim(lon_deg) == 0:  # one point (a vehicle's tick): floats
        x, y = _project(math.radians(lat_deg), math.radians(lon_deg), *ref, math)
        return np.float64(x), np.float64(y)
    lat = np.radians(np.asarray(lat_deg, dtype=float))
    lon = np.radians(np.asarray(lon_deg, dtype=float))
    with np.errstate(invalid="ignore", divide="ignore"):
        return _project(lat, lon, *ref, np)


def px4_reproject(north_m: np.ndarray, east_m: np.ndarray, home: Home) -> tuple[np.ndarray, np.ndarray]:
    """PX4 ``MapProjection::reproject``: local north/east (m) to WGS-84 lat/lon (deg), float64."""
    ref = (math.radians(home.lat_deg), math.radians(home.lon_deg))
    if np.ndim(north_m) == 0 and np.ndim(east_m) == 0:  # one point (a vehicle's tick): floats
        lat, lon = _reproject(float(north_m) / PX4_EARTH_RADIUS_M, float(east_m) / PX4_EARTH_RADIUS_M,
                              *ref, math)
        return np.float64(math.degrees(lat)), np.float64(math.degrees(lon))
    x_rad = np.asarray(north_m, dtype=float) / PX4_EARTH_RADIUS_M
    y_rad = np.asarray(east_m, dtype=float) / PX4_EARTH_RADIUS_M
    lat, lon = _reproject(x_rad, y_rad, *ref, np)
    return np.degrees(lat), np.degrees(lon)


def _project(lat, lon, ref_lat, ref_lon, xp):
    """North, east (m) of lat/lon (rad) about ref (rad); ``xp`` = :mod:`math` (floats) or numpy."""
    cos_d_lon = xp.cos(lon - ref_lon)
    c = xp.acos(_clip_unit(xp.sin(ref_lat) * xp.sin(lat) + xp.cos(ref_lat) * xp.cos(lat) * cos_d_lon, xp))
    k = np.where(np.abs(c) > 0, c / np.sin(c), 1.0) if xp is np else (c / math.sin(c) if c else 1.0)
    x = k * (xp.cos(ref_lat) * xp.sin(lat) - xp.sin(ref_lat) * xp.cos(lat) * cos_d_lon) * PX4_EARTH_RADIUS_M
    y = k * xp.cos(lat) * xp.sin(lon - ref_lon) * PX4_EARTH_RADIUS_M
    return x, y


def _reproject(x_rad, y_rad, ref_lat, ref_lon, xp):
    """Latitude, longitude (rad) of north/east angles (rad) about ref (rad); ``xp`` as :func:`_project`."""
    c = xp.hypot(x_rad, y_rad)
    if xp is math and c == 0.0:
        return ref_lat, ref_lon
    sin_c, cos_c = xp.sin(c), xp.cos(c)
    safe_c = np.where(c > 0, c, 1.0) if xp is np else c
    lat = xp.asin(_clip_unit(cos_c * xp.sin(ref_lat) + x_rad * sin_c * xp.cos(ref_lat) / safe_c, xp))
    lon = ref_lon + xp.atan2(y_rad * sin_c, c * xp.cos(ref_lat) * cos_c - x_rad * xp.sin(ref_lat) * sin_c)
    if xp is np:
        lat, lon = np.where(c > 0, lat, ref_lat), np.where(c > 0, lon, ref_lon)
    return lat, lon


def _clip_unit(v, xp):
    return np.clip(v, -1.0, 1.0) if xp is np else max(-1.0, min(1.0, v))


def projection_difference_m(ned_m: np.ndarray, home: Home) -> float:
    """Largest horizontal distance (m) between where PX4 would place points written with pymap3d.

    Each NED point is converted to WGS-84 with pymap3d and back to local north/east with PX4's
    projection; the result is the largest horizontal offset from the original point.
    """
    ned = np.atleast_2d(np.asarray(ned_m, dtype=float))
    lat, lon, _ = ned_to_geodetic(ned, home, "pymap3d")
    n, e = px4_project(lat, lon, home)
    return float(np.max(np.hypot(n - ned[:, 0], e - ned[:, 1]))) if len(ned) else 0.0
