"""The geodetic home and NED <-> WGS-84 (flatuav.geodesy): both projections, PX4's sphere, input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flatuav.errors import InputError
from flatuav.geodesy import (
    PX4_EARTH_RADIUS_M,
    PX4_SITL_HOME,
    Home,
    geodetic_to_ned,
    home_from_task,
    ned_to_geodetic,
    px4_project,
    px4_reproject,
)

H = Home(47.397742, 8.545594, 488.0)


def test_pymap3d_round_trip_is_below_a_millimetre() -> None:
    rng = np.random.default_rng(1)
    ned = rng.uniform(-200, 200, size=(500, 3))
    for projection in ("pymap3d", "px4"):
        lat, lon, alt = ned_to_geodetic(ned, H, projection)
        back = geodetic_to_ned(lat, lon, alt, H, projection)
        assert np.max(np.abs(back - ned)) < 1e-6, projection


def test_px4_projection_is_equidistant_on_its_sphere() -> None:
    # Azimuthal equidistant: the projected distance from home equals the great-circle distance.
    lat = np.array([47.40, 47.39, 47.3978, 47.45])
    lon = np.array([8.55, 8.54, 8.5600, 8.50])
    x, y = px4_project(lat, lon, H)
    p1, p2 = np.radians(H.lat_deg), np.radians(lat)
    dlon = np.radians(lon - H.lon_deg)
    hav = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * np.sin(dlon / 2) ** 2
    great_circle = 2 * PX4_EARTH_RADIUS_M * np.arcsin(np.sqrt(hav))
    np.testing.assert_allclose(np.hypot(x, y), great_circle, rtol=1e-9)
    assert np.all(np.sign(x) == np.sign(lat - H.lat_deg)) and np.all(np.sign(y) == np.sign(lon - H.lon_deg))


def test_home_from_task_names_bad_field() -> None:
    with pytest.raises(InputError, match="task.home missing"):
        home_from_task({}, "p.json")
    with pytest.raises(InputError, match="task.home.lat_deg"):
        home_from_task({"home": {"lat_deg": 95.0, "lon_deg": 0.0, "alt_m": 0.0}}, "p.json")
    with pytest.raises(InputError, match="task.home.alt_m"):
        home_from_task({"home": {"lat_deg": 1.0, "lon_deg": 0.0, "alt_m": "x"}}, "p.json")




def test_home_is_frozen_and_px4_sitl_default() -> None:
    assert PX4_SITL_HOME == H
    with pytest.raises(AttributeError):
        H.lat_deg = 0.0  # type: ignore[misc]


def test_home_methods_are_px4_projection_as_floats() -> None:
    north, east = H.to_ned(47.3987, 8.5470)
    x, y = px4_project(47.3987, 8.5470, H)
    assert (north, east) == (float(x), float(y)) and type(north) is float
    # due north, 0.000958 deg of latitude on PX4's sphere is R * radians(0.000958)
    due_north, zero = H.to_ned(47.3987, H.lon_deg)
    assert due_north == pytest.approx(PX4_EARTH_RADIUS_M * math.radians(47.3987 - 47.397742), rel=1e-9)
    assert zero == 0.0
    lat, lon = H.to_lat_lon(north, east)
    assert (lat, lon) == pytest.approx((47.3987, 8.5470), abs=1e-12)
    assert H.to_lat_lon(0.0, 0.0) == (H.lat_deg, H.lon_deg)
    assert H.to_ned(H.lat_deg, H.lon_deg) == (0.0, 0.0)


@pytest.mark.parametrize("north, east", [(100.0, 0.0), (0.0, 100.0), (-250.0, 40.0), (1e-9, 0.0)])
def test_px4_reproject_inverts_project(north: float, east: float) -> None:
    lat, lon = px4_reproject(north, east, H)
    x, y = px4_project(lat, lon, H)
    assert (float(x), float(y)) == pytest.approx((north, east), abs=1e-7)


def test_east_of_home_the_projections_differ_by_about_3_mm_per_metre() -> None:
    # the sphere's radius is 0.3 % short of WGS-84's prime vertical radius at 47 deg N
    lat, lon, alt = ned_to_geodetic(np.array([0.0, 15.0, -2.0]), H, "pymap3d")
    north, east = H.to_ned(float(lat), float(lon))
    assert 0.03 < abs(east - 15.0) < 0.06 and abs(north) < 1e-3
    assert float(alt) == pytest.approx(490.0, abs=1e-4)
    np.testing.assert_allclose(geodetic_to_ned(lat, lon, alt, H, "px4")[2], -2.0, atol=1e-4)


def test_unknown_projection_is_refused() -> None:
    with pytest.raises(InputError, match="projection must be one of pymap3d, px4"):
        ned_to_geodetic(np.zeros(3), H, "utm")


def test_one_point_and_many_give_the_same_projection() -> None:
    ned = np.random.default_rng(3).uniform(-300, 300, size=(50, 2))
    ned[0] = 0.0
    lat, lon = px4_reproject(ned[:, 0], ned[:, 1], H)
    one = np.array([px4_reproject(n, e, H) for n, e in ned])
    np.testing.assert_allclose(one, np.column_stack([lat, lon]), rtol=0, atol=1e-12)
    x, y = px4_project(lat, lon, H)
    one_back = np.array([px4_project(a, b, H) for a, b in zip(lat, lon, strict=True)])
    np.testing.assert_allclose(one_back, np.column_stack([x, y]), rtol=0, atol=1e-8)
    np.testing.assert_allclose(np.column_stack([x, y]), ned, atol=1e-7)
