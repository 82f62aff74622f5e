"""Excitation models and their units (MODEL.md section 4).

* white base acceleration of intensity q: E[a(t) a(t')] = q delta(t - t');
* modulated white noise a(t) = Omega(t) w(t), Omega = W (e^{-a1 t} - e^{-a2 t});
* exponentially correlated road R(dx) = sigma2 e^{-alpha |dx|} (ISO 8608
  classes map onto it), whose height under a wheel at speed v obeys
  yd = -alpha |v| y + nu with nu white of intensity 2 alpha sigma2 |v|.
"""

from __future__ import annotations

import numpy as np

from ..model.spec import ModulationSpec, RoadSpec

#: m/s^2, standard gravity (what an IMU at rest reads along +z)
GRAVITY = 9.80665

#: m/s: below this speed the vehicle is at rest (the road brings nothing new)
REST_SPEED = 1e-9


def road_noise_intensity(road: RoadSpec, speed: float) -> float:
    """Intensity 2 alpha sigma2 |v| of the road-height innovation, m^2/s."""
    return 2.0 * road.alpha * road.variance * abs(speed)


def road_height_psd(road: RoadSpec, speed: float, omega: np.ndarray) -> np.ndarray:
    """Two-sided temporal PSD of the road height under a wheel, m^2 s / rad.

    S(omega) = sigma2 alpha v / (pi (omega^2 + alpha^2 v^2)) at constant v.
    """
    v = abs(speed)
    omega = np.asarray(omega, dtype=float)
    return road.variance * road.alpha * v / (np.pi * (omega ** 2 + (road.alpha * v) ** 2))


def road_spatial_psd_hz(road: RoadSpec, n: np.ndarray) -> np.ndarray:
    """One-sided spatial displacement PSD Gd(n), m^3, n in cycles/m (ISO 8608 form)."""
    n = np.asarray(n, dtype=float)
    # two-sided in rad/m: sigma2 alpha / (pi (k^2 + alpha^2)); one-sided in cycles/m: x 4 pi
    k = 2.0 * np.pi * n
    return 4.0 * road.variance * road.alpha / (k ** 2 + road.alpha ** 2)


def modulation_envelope(mod: ModulationSpec, t: np.ndarray | float) -> np.ndarray:
    """Omega(t) = W (e^{-a1 t} - e^{-a2 t}) for t >= 0, 0 before."""
    t = np.asarray(t, dtype=float)
    env = mod.W * (np.exp(-mod.a1 * t) - np.exp(-mod.a2 * t))
    return np.where(t >= 0.0, env, 0.0)


def modulation_squared_terms(mod: ModulationSpec) -> list[tuple[float, float]]:
    """Omega(t)^2 as a sum of exponentials: [(weight, rate)] with sum w e^{-rate t}.

    Lets the covariance step integrate the envelope exactly (shifted Van Loan).
    """
    w2 = mod.W ** 2
    return [(w2, 2.0 * mod.a1), (-2.0 * w2, mod.a1 + mod.a2), (w2, 2.0 * mod.a2)]
