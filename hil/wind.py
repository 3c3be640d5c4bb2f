"""The air the vehicle flies through: a mean wind plus Dryden turbulence (MIL-F-8785C, low altitude).
Frames: world PX4 local NED (wind vectors are the air's velocity, m/s); heights above ground, m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "FT_PER_M",
    "MIN_AIRSPEED_M_S",
    "DrydenTurbulence",
    "WindField",
    "low_altitude_scales",
    "mean_wind_ned",
]

FT_PER_M = 1.0 / 0.3048
#: MIL-F-8785C's low-altitude model is stated for heights from 10 ft to 1000 ft; below 10 ft we use
#: the 10 ft scale lengths and intensities (L_w = h would vanish at the ground).
MIN_HEIGHT_FT = 10.0
MAX_HEIGHT_FT = 1000.0
#: Taylor's frozen-turbulence hypothesis turns the spatial Dryden field into time through the
#: airspeed V; at V -> 0 (hover in calm mean air) the field would freeze. We floor V here (our choice,
#: documented in docs/concepts/flight-conditions.md).
MIN_AIRSPEED_M_S = 1.0


def mean_wind_ned(speed_m_s: float, from_deg: float) -> np.ndarray:
    """The mean wind as the air's velocity in NED (m/s), horizontal.

    ``from_deg`` is where the wind blows *from*, degrees clockwise from north (meteorological): a
    north wind (0 deg) moves the air towards the south, ``(-speed, 0, 0)``.
    """
    a = math.radians(from_deg)
    return np.array([-speed_m_s * math.cos(a), -speed_m_s * math.sin(a), 0.0])


def low_altitude_scales(height_m: float, sigma_w_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """MIL-F-8785C low-altitude Dryden scale lengths and intensities at ``height_m`` above ground.

    Parameters
    ----------
    height_m : float
        Height above ground level, m (clamped to 10 ft .. 1000 ft, the model's range).
    sigma_w_m_s : float
        Vertical turbulence intensity sigma_w, m/s (MIL-F-8785C: 0.1 W20 with W20 the wind speed
        at 20 ft; here given directly).

    Returns
    -------
    lengths_m, sigmas_m_s : (3,) arrays
        (L_u, L_v, L_w) in m and (sigma_u, sigma_v, sigma_w) in m/s, with h in feet:
        ``L_w = h``, ``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``,
        ``sigma_u / sigma_w = sigma_v / sigma_w = 1 / (0.177 + 0.000823 h)^0.4``.
    """
    h_ft = min(max(height_m * FT_PER_M, MIN_HEIGHT_FT), MAX_HEIGHT_FT)
    base = 0.177 + 0.000823 * h_ft
    l_uv = h_ft / base**1.2 / FT_PER_M
    ratio = 1.0 / base**0.4
    lengths = np.array([l_uv, l_uv, h_ft / FT_PER_M])
    sigmas = sigma_w_m_s * np.array([ratio, ratio, 1.0])
    return lengths, sigmas


class DrydenTurbulence:
    """The three Dryden gust components as Gauss-Markov processes in the distance flown through air.

    Spectra (MIL-F-8785C, one-sided, spatial frequency Omega in rad/m)::

        Phi_u(Omega) = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2)
        Phi_v(Omega) = sigma_v^2 (L_v / pi) (1 + 3 (L_v Omega)^2) / (1 + (L_v Omega)^2)^2   (w alike)

    so the temporal spectrum at airspeed V is ``Phi(omega / V) / V``. The u component is a
    first-order Gauss-Markov process in the distance s flown through the air (correlation
    ``exp(-|ds| / L_u)``); v and w are the second-order form, realised as
    ``sqrt(3) y1 + (1 - sqrt(3)) y2`` of two cascaded first-order filters ``L y1' = -y1 + n``,
    ``L y2' = -y2 + y1`` (``(1 + sqrt(3) L s) / (1 + L s)^2 = sqrt(3) / (1 + L s) + (1 - sqrt(3)) /
    (1 + L s)^2``). Each update is the exact discretisation of these linear stochastic equations over
    ``ds = V dt`` (transition ``exp(A ds)`` and its noise covariance in closed form), so the variance
    and spectrum hold for any step and for scale lengths that change with height between steps.

    Parameters
    ----------
    rng : numpy.random.Generator
        The source of the white noise (seeded per flight).

    Notes
    -----
    rotorpy's ``DrydenGust`` (``rotorpy/wind/dryden_winds.py``) uses the same low-altitude scale
    lengths but a fixed V = 1 m/s, the second-order form on every axis and uniform noise without
    the 1/dt scaling, so its variance depends on its step; this implementation is written from the
    standard, not from it. The turbulence's angular components (p_g, q_g, r_g) are not modelled.
    """

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.u = 0.0  # first-order state of the along-wind component (unit variance scale)
        self.vw = np.zeros((2, 2))  # (y1, y2) of the cross-wind and vertical components
        self.started = False
        self.gust = np.zeros(3)  # (u, v, w) gusts in the turbulence axes, m/s

    def start(self, lengths_m: np.ndarray, sigmas_m_s: np.ndarray) -> np.ndarray:
        """Draw the initial state from the stationary distribution (no start-up transient)."""
        self.u = float(self.rng.normal())
        (c11, _), (c21, c22) = _cholesky2(_second_order_covariance(math.inf))
        for k in range(2):
            n1, n2 = self.rng.normal(size=2)
            self.vw[k] = (c11 * n1, c21 * n1 + c22 * n2)
        self.started = True
        self.gust = self._output(sigmas_m_s)
        return self.gust

    def step(self, distance_m: float, lengths_m: np.ndarray, sigmas_m_s: np.ndarray) -> np.ndarray:
        """Advance by ``distance_m`` flown through the air (``V dt``, m); returns (u, v, w) m/s."""
        if not self.started:
            return self.start(lengths_m, sigmas_m_s)
        noise = self.rng.normal(size=5)
        a = math.exp(-distance_m / lengths_m[0])
        self.u = a * self.u + math.sqrt(max(0.0, 1.0 - a * a)) * noise[0]
        for k in range(2):
            d = distance_m / lengths_m[k + 1]
            e = math.exp(-d)
            y1, y2 = self.vw[k]
            (c11, _), (c21, c22) = _cholesky2(_second_order_covariance(d))
            n1, n2 = noise[1 + 2 * k], noise[2 + 2 * k]
            self.vw[k, 0] = e * y1 + c11 * n1
            self.vw[k, 1] = e * (d * y1 + y2) + c21 * n1 + c22 * n2
        self.gust = self._output(sigmas_m_s)
        return self.gust

    def _output(self, sigmas_m_s: np.ndarray) -> np.ndarray:
        # u has unit variance and so has sqrt(3) y1 + (1 - sqrt(3)) y2 (_second_order_covariance)
        root3 = math.sqrt(3.0)
        (v1, v2), (w1, w2) = self.vw
        return np.array([sigmas_m_s[0] * self.u, sigmas_m_s[1] * (root3 * v1 + (1.0 - root3) * v2),
                         sigmas_m_s[2] * (root3 * w1 + (1.0 - root3) * w2)])


def _second_order_covariance(d: float) -> np.ndarray:
    """Noise covariance of (y1, y2) added over a normalised distance ``d = ds / L`` (``inf``: the
    stationary covariance).

    For ``dy1/dx = -y1 + n``, ``dy2/dx = -y2 + y1`` in ``x = s / L`` with n white of unit two-sided
    density, the covariance added over ``d`` is ``int_0^d exp(-2x) [[1, x], [x, x^2]] dx``; its
    limit ``[[1/2, 1/4], [1/4, 1/4]]`` gives ``Var(sqrt(3) y1 + (1 - sqrt(3)) y2) = 1``.
    """
    if math.isinf(d):
        return ((0.5, 0.25), (0.25, 0.25))
    e2 = math.exp(-2.0 * d)
    i0 = 0.5 * (1.0 - e2)
    i1 = 0.25 * (1.0 - e2 * (1.0 + 2.0 * d))
    i2 = 0.25 * (1.0 - e2 * (1.0 + 2.0 * d + 2.0 * d * d))
    return ((i0, i1), (i1, i2))


def _cholesky2(cov) -> tuple[tuple[float, float], tuple[float, float]]:
    """Lower Cholesky factor of a 2x2 covariance (semi-definite at tiny steps: clamped)."""
    a = math.sqrt(max(cov[0][0], 0.0))
    b = cov[1][0] / a if a > 0.0 else 0.0
    c = math.sqrt(max(cov[1][1] - b * b, 0.0))
    return (a, 0.0), (b, c)


@dataclass
class WindField:
    """Mean wind plus Dryden turbulence, as seen by one vehicle (one flight).

    Parameters
    ----------
    mean_ned_m_s : (3,) array
        The mean wind (the air's velocity, NED, m/s), see :func:`mean_wind_ned`.
    sigma_w_m_s : float
        Vertical turbulence intensity (0: no turbulence).
    rng : numpy.random.Generator
        The turbulence's noise (seeded per flight).

    Notes
    -----
    Turbulence axes (MIL-HDBK-1797 for low altitude): u along the mean wind's horizontal direction
    (north when there is no mean wind), v horizontal to its right, w down. The airspeed V that
    carries the frozen field past the vehicle is its speed through the mean wind,
    ``|v_vehicle - w_mean|``, floored at :data:`MIN_AIRSPEED_M_S`; the scale lengths and intensities
    follow the vehicle's current height above ground (:func:`low_altitude_scales`).
    """

    mean_ned_m_s: np.ndarray
    sigma_w_m_s: float
    rng: np.random.Generator

    def __post_init__(self) -> None:
        self.mean_ned_m_s = np.asarray(self.mean_ned_m_s, dtype=float)
        speed = math.hypot(self.mean_ned_m_s[0], self.mean_ned_m_s[1])
        ux, uy = (self.mean_ned_m_s[0] / speed, self.mean_ned_m_s[1] / speed) if speed > 0 else (1.0, 0.0)
        # columns: u (along the mean wind), v (to its right, horizontal), w (down), in NED
        self.axes_ned = np.array([[ux, -uy, 0.0], [uy, ux, 0.0], [0.0, 0.0, 1.0]])
        self.turbulence = DrydenTurbulence(self.rng) if self.sigma_w_m_s > 0.0 else None
        self.gust_ned_m_s = np.zeros(3)

    def update(self, dt_s: float, height_m: float, velocity_ned_m_s: np.ndarray) -> np.ndarray:
        """Advance the turbulence by ``dt_s`` at the vehicle's height and velocity; returns the
        wind (air velocity, NED m/s) at the vehicle now."""
        if self.turbulence is not None:
            lengths, sigmas = low_altitude_scales(height_m, self.sigma_w_m_s)
            airspeed = max(float(np.linalg.norm(np.asarray(velocity_ned_m_s) - self.mean_ned_m_s)),
                           MIN_AIRSPEED_M_S)
            gust = self.turbulence.step(airspeed * dt_s, lengths, sigmas)
            self.gust_ned_m_s = self.axes_ned @ gust
        return self.mean_ned_m_s + self.gust_ned_m_s
