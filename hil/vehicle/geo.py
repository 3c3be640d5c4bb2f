"""Local NED <-> WGS-84 latitude/longitude as PX4 does it.

PX4 projects around the home/reference point with an azimuthal equidistant projection on a sphere
of radius 6 371 000 m (``src/lib/geo/geo.cpp``: ``MapProjection::project`` / ``reproject``).
Altitude: NED z is down, so AMSL altitude = home altitude - z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6371000.0


@dataclass(frozen=True)
class GeoReference:
    """The local NED origin: latitude/longitude (deg) and AMSL altitude (m)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0

    def to_ned(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """North, east (m) of a point relative to the reference."""
        ref_lat = math.radians(self.lat_deg)
        ref_lon = math.radians(self.lon_deg)
        lat = math.radians(lat_deg)
        lon = math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_d_lon = math.cos(lon - ref_lon)
        arg = math.sin(ref_lat) * sin_lat + math.cos(ref_lat) * cos_lat * cos_d_lon
        c = math.acos(max(-1.0, min(1.0, arg)))
        k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
        north = k * (math.cos(ref_lat) * sin_lat - math.sin(ref_lat) * cos_lat * cos_d_lon)
        east = k * cos_lat * math.sin(lon - ref_lon)
        return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M

    def to_lat_lon(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Latitude, longitude (deg) of a local NED point."""
        ref_lat = math.radians(self.lat_deg)
        ref_lon = math.radians(self.lon_deg)
        x = north_m / EARTH_RADIUS_M
        y = east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c < 1e-15:
            return self.lat_deg, self.lon_deg
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(ref_lat) + x * sin_c * math.cos(ref_lat) / c)
        lon = ref_lon + math.atan2(
            y * sin_c, c * math.cos(ref_lat) * cos_c - x * math.sin(ref_lat) * sin_c
        )
        return math.degrees(lat), math.degrees(lon)
