"""The excitation estimated from a base IMU (MODEL.md section 4): road roughness, or base acceleration intensities.

The IMU is modelled as it samples: each accelerometer sample is the mean
acceleration over its sample period T, i.e. (v(t + T) - v(t)) / T of the
velocity at its mounting point, each gyro sample the mean angular rate.

* Wheeled: the model's own response from the road to the IMU's z
  accelerometer at the current pose and speed gives the spectrum of its
  samples per unit road variance, G(f) (one-sided, per Hz, aliases folded
  in). The IMU sits where the model file's ``imu`` puts it on the body (at
  the CG with the body's axes by default): its reading is u . a_p + g
  (u_y phi - u_x theta) for its z axis u, a_p the acceleration of its point
  and phi, theta the body's roll and pitch (gravity seen by a tilted
  sensor), i.e. d qdd + t q over the free coordinates (:func:`imu_rows`).
  Per corner, the sample means are those of a "velocity" H_i(w) = (i w d +
  t / (i w)) (K - w^2 M + i w C)^-1 (f_d,i + i w f_v,i), with each corner's
  delay and track correlation. The measured
  spectrum is sigma2 G(f) plus the sensor's noise floor; sigma2 is fitted per
  Welch segment in a band (the band's power over the model's, robust to the
  notches the axles' delays cut and the window's leakage fills), and its
  confidence interval comes from the spread of the non-overlapping segments'
  estimates (Student t), so it
  carries the number of averages and the fit. ``alpha`` is fitted on a grid
  when asked (the spectrum's shape; its interval by jackknife over the
  segments).
* Non-wheeled: the sample means of white acceleration of intensity q are
  white with one-sided PSD 2 q per Hz; the angular accelerations come from
  the differenced mean rates, whose spectrum is q sinc^4(pi f / fs) (folded)
  per unit intensity. Each axis's q per segment, then as above.

Pure computation: arrays in, small result classes out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping, NamedTuple

import numpy as np

from ..errors import CoreError
from ..dynamics.excitation import GRAVITY
from ..model.robot import as_chain

#: ISO 8608 classes by the geometric mean of Gd(n0), m^3 (MODEL.md section 4)
ISO8608 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6, "E": 4096e-6, "F": 16384e-6, "G": 65536e-6,
           "H": 262144e-6}
BASE_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: below this speed the road does not move the vehicle: nothing to estimate
MIN_SPEED = 0.1


class ExcitationError(CoreError, ValueError):
    """The signals cannot give an estimate: says why (too short, not finite, the vehicle at rest...)."""


@dataclass(frozen=True)
class EstimateSettings:
    """How the spectra are estimated.

    Attributes
    ----------
    window : s, the Welch segment length.
    overlap : fraction of a segment shared with the next, in [0, 1).
    band : (low, high) Hz of the fit; None: from 2 / window to 0.4 x the sample rate (an infinite high: to that).
    accel_noise_density, gyro_noise_density : the sensor's white noise, (m/s^2)/sqrt(Hz) and (rad/s)/sqrt(Hz)
        (one-sided); subtracted from the spectra.
    fit_alpha : also fit the road's alpha (wheeled).
    fit_track_correlation : also fit the full car's track correlation, from the roll rate with the vertical
        acceleration (each stretch's ``roll_rate`` needed).
    min_segments : the fewest segments an estimate is made from.
    """

    window: float = 10.0
    overlap: float = 0.5
    band: tuple[float, float] | None = None
    accel_noise_density: float = 0.0
    gyro_noise_density: float = 0.0
    fit_alpha: bool = False
    fit_track_correlation: bool = False
    min_segments: int = 4

    def checked_band(self, fs: float) -> tuple[float, float]:
        low, high = self.band if self.band is not None else (2.0 / self.window, math.inf)
        high = min(high if math.isfinite(high) else 0.4 * fs, 0.5 * fs)
        if not (0.0 <= low < high):
            raise ExcitationError(f"band: ({low:g}, {high:g}) Hz is empty at a sample rate of {fs:g} Hz")
        return low, high


@dataclass(frozen=True)
class Interval:
    """An estimate with its 95 % confidence interval."""

    value: float
    low: float
    high: float


@dataclass(frozen=True)
class RoadEstimate:
    """Road roughness from the base IMU's z accelerometer.

    Attributes
    ----------
    variance : sigma2, m^2, with its 95 % interval.
    alpha : 1/m, fitted (with its interval) or the model's (interval None).
    iso8608_class : the class of Gd(n0) = sigma2 alpha / (pi^2 n0^2), n0 = 0.1 cycles/m.
    speed : m/s, the mean of the stretches' speeds.
    segments : Welch segments averaged.
    band : Hz.
    track_correlation : the full car's, fitted (with its 95 % interval) or the model's (interval None).
    """

    variance: Interval
    alpha: float
    alpha_ci95: tuple[float, float] | None
    iso8608_class: str
    speed: float
    segments: int
    band: tuple[float, float]
    track_correlation: float = 1.0
    track_correlation_ci95: tuple[float, float] | None = None


@dataclass(frozen=True)
class BaseEstimate:
    """White base acceleration intensities per axis (BASE_AXES), (m/s^2)^2 s or (rad/s^2)^2 s."""

    intensity: dict[str, Interval]
    segments: int
    band: tuple[float, float]


def segment_spectra(signal: np.ndarray, fs: float, settings: EstimateSettings) -> tuple[np.ndarray, np.ndarray]:
    """(freqs Hz, (K, F) one-sided PSDs per Hz) of the Welch segments of ``signal`` (Hann, mean removed).

    Raises
    ------
    ExcitationError
        If the signal is not finite or too short for ``settings.min_segments`` segments.
    """
    from scipy.signal import spectrogram

    signal = np.asarray(signal, dtype=float)
    if not np.isfinite(signal).all():
        raise ExcitationError("the IMU signal holds non-finite samples")
    n = int(round(settings.window * fs))
    step = max(1, int(round(n * (1.0 - settings.overlap))))
    if n < 8 or signal.size < n:
        raise ExcitationError(f"{signal.size / fs:.3g} s of IMU data is shorter than one {settings.window:g} s "
                              "window")
    segments = 1 + (signal.size - n) // step
    if segments < settings.min_segments:
        raise ExcitationError(f"{signal.size / fs:.3g} s of IMU data gives {segments} window(s) of "
                              f"{settings.window:g} s; at least {settings.min_segments} are needed")
    freqs, _, psd = spectrogram(signal, fs=fs, window="hann", nperseg=n, noverlap=n - step, detrend="constant",
                                scaling="density", mode="psd")
    return freqs, psd.T


def _interval(per_segment: np.ndarray, overlap: float) -> Interval:
    """The mean of the per-segment estimates, and a 95 % interval from the spread of the segments that do not
    overlap (Student t): overlapping segments share their data, and their spread would understate it."""
    from scipy.stats import t as student

    stride = max(1, int(round(1.0 / (1.0 - overlap))))
    apart = per_segment[::stride]
    k = apart.size
    mean = float(per_segment.mean())
    half = float(student.ppf(0.975, k - 1) * apart.std(ddof=1) / math.sqrt(k)) if k > 1 else math.inf
    return Interval(mean, mean - half, mean + half)


def _corner_geometry(spec, tracks: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(x of each corner from the CG, m; (c, c) weights of the corner pairs) of a wheeled model: the track
    correlations rho_ij, or with ``tracks`` "same" the same-track pairs' (1, else 0), "cross" the cross-track
    pairs' per unit correlation (1, else 0)."""
    from ..dynamics.spatial import road_geometry

    geometry = road_geometry(spec.vehicle)
    x, rho = geometry.x, geometry.rho
    side = np.array([corner.track for corner in spec.vehicle.corners])
    same = side[:, None] == side[None, :]
    weights = {None: rho, "same": same.astype(float), "cross": (~same).astype(float)}
    return x, weights[tracks]


def imu_rows(model) -> tuple[np.ndarray, np.ndarray]:
    """(f,) rows d and t of the IMU's z accelerometer over the free coordinates: reading = d qdd + t q (+ g u_z).

    The IMU's point p (``spec.imu.xyz``) moves by [theta p_z, -phi p_z, z + phi p_y - theta p_x] (small roll phi
    about +x, pitch theta about +y, heave z); its z axis u (``spec.imu.rpy``) reads the acceleration along u, and
    gravity tilted by the body: g (u_y phi - u_x theta).
    """
    spec = model.spec
    coordinates = list(model.coordinates)

    def row(name: str) -> np.ndarray:
        e = np.zeros(len(coordinates))
        if name in coordinates:
            e[coordinates.index(name)] = 1.0
        return e

    heave, roll = row("heave"), row("roll")
    pitch = row("pitch")
    px, py, pz = spec.imu.xyz
    u = spec.imu.rotation[:, 2]
    displacement = u[0] * pz * pitch - u[1] * pz * roll + u[2] * (heave + py * roll - px * pitch)
    return displacement, GRAVITY * (u[1] * roll - u[0] * pitch)


def roll_rows(model) -> np.ndarray:
    """(f,) the row of the IMU's x gyro's angle over the free coordinates: its reading is this times qd (the body's
    roll and pitch about the IMU's x axis)."""
    coordinates = list(model.coordinates)
    rotation = np.zeros((3, len(coordinates)))  # the body's small rotation vector per coordinate
    for axis, name in ((0, "roll"), (1, "pitch")):
        if name in coordinates:
            rotation[axis, coordinates.index(name)] = 1.0
    return model.spec.imu.rotation[:, 0] @ rotation


def imu_velocity_spectrum(model, speed: float, omega: np.ndarray, alpha: float | None = None, *,
                          coherent: bool = True, channel: str = "accel", tracks: str | None = None) -> np.ndarray:
    """Two-sided PSD per rad/s, per unit road variance, of a "velocity" whose differences over a sample period,
    over the period, are an IMU channel's samples, at ``omega`` (rad/s): the z accelerometer's reading over i w
    (``channel`` "accel"; the body's heave velocity for the default mount) or the x gyro's angle ("roll_rate").

    S(w) = sum_ij H_i rho_ij e^{-i w (d_i - d_j)} conj(H_j) S_r(w): corner i's response H_i, delay d_i behind
    the leading corner, track correlations rho_ij, S_r = alpha v / (pi (w^2 + alpha^2 v^2)) (MODEL.md section 4).
    ``coherent=False`` keeps the diagonal only (the level about which the delays' interference oscillates);
    ``tracks`` "same" or "cross" keeps the same-track pairs, or the cross-track ones per unit correlation.
    """
    spec = model.spec
    road = spec.road
    alpha = road.alpha if alpha is None else float(alpha)
    v = abs(float(speed))
    M = model.mass[0] if model.mass.ndim == 3 else model.mass
    K, C = model.stiffness, model.damping
    f_d, f_v = model.road_stiffness_inputs, model.road_damping_inputs  # (c, f)
    x, rho = _corner_geometry(spec, tracks)
    delay = ((x.max() - x) if speed >= 0 else (x - x.min())) / v
    w = np.asarray(omega, dtype=float).ravel()
    Z = K[None] - w[:, None, None] ** 2 * M[None] + 1j * w[:, None, None] * C[None]  # (W, f, f)
    forcing = (f_d[None] + 1j * w[:, None, None] * f_v[None]).transpose(0, 2, 1)  # (W, f, c)
    response = np.linalg.solve(Z, forcing)  # (W, f, c) the coordinates per corner height
    if channel == "roll_rate":
        H = np.einsum("f,wfc->wc", roll_rows(model), response).astype(complex)
    else:
        displacement, tilt = imu_rows(model)
        H = 1j * w[:, None] * np.einsum("f,wfc->wc", displacement, response)
        if tilt.any():
            H += np.einsum("f,wfc->wc", tilt, response) / (1j * w[:, None])
    road_psd = alpha * v / (np.pi * (w ** 2 + (alpha * v) ** 2))
    if not coherent:
        return (np.abs(H) ** 2 * np.diag(rho)[None, :]).sum(axis=1) * road_psd
    Hd = H * np.exp(-1j * w[:, None] * delay[None, :])
    return np.einsum("wi,ij,wj->w", Hd, rho, Hd.conj()).real * road_psd


def road_response(model, speed: float, freqs: np.ndarray, fs: float, alpha: float | None = None,
                  aliases: int = 8, *, channel: str = "accel", tracks: str | None = None) -> np.ndarray:
    """(F,) G(f): the one-sided PSD per Hz of the IMU's z samples per unit road variance (``channel``, ``tracks``:
    see :func:`imu_velocity_spectrum`).

    The samples are (v(t + T) - v(t)) / T, whose spectrum 4 sin^2(w T / 2) / T^2 S_v(w) folds every alias
    w + 2 pi m / T onto w: the +-``aliases`` nearest are summed, the rest by their A / w^2 tail in closed form
    (trigamma), A the incoherent level's w^2 S_v at the outermost alias.
    """
    from scipy.special import polygamma

    T = 1.0 / fs
    f = np.asarray(freqs, dtype=float)
    m = np.arange(-aliases, aliases + 1)
    w = 2.0 * np.pi * (f[:, None] + fs * m[None, :])  # (F, 2 aliases + 1)
    folded = imu_velocity_spectrum(model, speed, w, alpha, channel=channel, tracks=tracks).reshape(w.shape).sum(axis=1)
    edge = 2.0 * np.pi * fs * (aliases + 0.5)
    level = edge ** 2 * float(imu_velocity_spectrum(model, speed, np.array([edge]), alpha, coherent=False,
                                                    channel=channel, tracks=tracks)[0])
    a = f * T  # w T / 2 pi
    tail = level * T ** 2 / (4 * np.pi ** 2) * (polygamma(1, aliases + 1 + a) + polygamma(1, aliases + 1 - a))
    S_y = (2.0 * np.sin(np.pi * a) / T) ** 2 * (folded + tail)
    return 4.0 * np.pi * S_y  # two-sided per rad/s -> one-sided per Hz


def iso8608_class(variance: float, alpha: float) -> str:
    """The ISO 8608 class (A-H) of an exponential road: Gd(n0) = sigma2 alpha / (pi^2 n0^2), n0 = 0.1 cycles/m."""
    gd = variance * alpha / (math.pi ** 2 * 0.1 ** 2)
    if not gd > 0:
        return "A"
    names = list(ISO8608)
    k = int(round(math.log(gd / ISO8608["A"], 4.0)))  # the classes are a factor 4 apart: the nearest in log
    return names[min(max(k, 0), len(names) - 1)]


class Stretch(NamedTuple):
    """The IMU's z samples (m/s^2, sample means, gravity included) over a stretch driven at one speed, and its x
    gyro's (rad/s, mean rates) when the track correlation is fitted."""

    accel_z: np.ndarray
    speed: float  # m/s
    roll_rate: np.ndarray | None = None


def steady_stretches(t: np.ndarray, accel_z: np.ndarray, speed: np.ndarray, fs: float,
                     speed_band: float = 0.05, roll_rate: np.ndarray | None = None) -> list[Stretch]:
    """Samples cut into stretches of a steady speed: a stretch ends at a gap (over 1.5 sample periods) or where
    the speed moves by more than ``speed_band`` of the stretch's first (or of MIN_SPEED, near rest)."""
    out, start = [], 0
    for k in range(1, t.size + 1):
        if (k == t.size or t[k] - t[k - 1] > 1.5 / fs
                or abs(speed[k] - speed[start]) > speed_band * max(abs(speed[start]), MIN_SPEED)):
            out.append(Stretch(np.asarray(accel_z[start:k]), float(np.mean(speed[start:k])),
                               None if roll_rate is None else np.asarray(roll_rate[start:k])))
            start = k
    return out


def estimate_road(model, stretches, fs: float, settings: EstimateSettings = EstimateSettings()) -> RoadEstimate:
    """Road variance (and alpha) from the base IMU's z accelerometer (where the model file's ``imu`` puts it).

    ``stretches``: :class:`Stretch` es (or one), each driven at a steady speed; their Welch segments are pooled,
    each against the model's response at its own speed. ``model``: the model linearised at the arm's pose.

    Raises
    ------
    ExcitationError
        When no stretch is driven (|speed| < MIN_SPEED: the road moves nothing) or long enough, or a signal is
        not finite.
    """
    if isinstance(stretches, Stretch):
        stretches = [stretches]
    if settings.fit_track_correlation and model.spec.model != "full_car":
        raise ExcitationError(f"fit_track_correlation: a {model.spec.model} runs on one track")
    low, high = settings.checked_band(fs)
    parts, at_rest, short = [], 0, 0
    for stretch in stretches:
        speed = float(stretch.speed)
        if not (math.isfinite(speed) and abs(speed) >= MIN_SPEED):
            at_rest += 1
            continue
        if len(stretch.accel_z) < settings.window * fs:
            short += 1
            continue
        freqs, psd = segment_spectra(stretch.accel_z, fs, replace(settings, min_segments=1))
        band = (freqs >= low) & (freqs <= high) & (freqs > 0)
        if band.sum() < 3:
            raise ExcitationError(f"band ({low:g}, {high:g}) Hz holds {int(band.sum())} frequency bin(s) of the "
                                  f"{settings.window:g} s windows; widen it or lengthen the windows")
        roll = None
        if settings.fit_track_correlation:
            if stretch.roll_rate is None:
                raise ExcitationError("fit_track_correlation: every stretch needs the IMU's roll rate (its x gyro)")
            roll = segment_spectra(stretch.roll_rate, fs, replace(settings, min_segments=1))[1][:, band]
            roll = roll - settings.gyro_noise_density ** 2
        parts.append((psd[:, band] - settings.accel_noise_density ** 2, freqs[band], speed, roll))
    segments = sum(p[0].shape[0] for p in parts)
    if segments < settings.min_segments:
        why = ([f"{at_rest} stretch(es) at rest, where the road does not move the vehicle"] if at_rest else []) + (
            [f"{short} stretch(es) at a steady speed shorter than a window"] if short else [])
        raise ExcitationError(f"{segments} window(s) of {settings.window:g} s at a steady speed; at least "
                              f"{settings.min_segments} are needed" + (f" ({'; '.join(why)})" if why else ""))
    spec = model.spec
    alpha0 = spec.road.alpha

    def per_segment(alpha: float) -> np.ndarray:
        # the band's power over the model's: leakage only moves power between neighbouring bins, and the notches
        # the delays cut into a multi-axle spectrum (which leakage fills) weigh nothing
        out = [rows.sum(axis=1) / road_response(model, speed, f, fs, alpha).sum() for rows, f, speed, _ in parts]
        return np.concatenate(out)

    alpha, alpha_ci = alpha0, None
    if settings.fit_alpha:
        grid = alpha0 * np.geomspace(0.05, 20.0, 61)
        # each alpha's misfit of the log spectra, with sigma2 at its best for that alpha
        shapes = [np.array([road_response(model, speed, f, fs, a) for a in grid]) for _, f, speed, _ in parts]

        def best(keep: list[np.ndarray]) -> float:
            misfit = np.zeros(grid.size)
            for rows, shape in zip(keep, shapes):
                mean = np.maximum(rows.mean(axis=0), 1e-300)
                scale = (mean[None, :] / shape).mean(axis=1, keepdims=True)
                misfit += ((np.log(mean)[None, :] - np.log(scale * shape)) ** 2).sum(axis=1)
            return float(grid[int(np.argmin(misfit))])

        rows_all = [p[0] for p in parts]
        alpha = best(rows_all)
        # jackknife over the segments (each left out in turn, from its stretch)
        estimates = []
        for i, rows in enumerate(rows_all):
            for j in range(rows.shape[0]):
                if rows.shape[0] > 1:
                    estimates.append(best(rows_all[:i] + [np.delete(rows, j, axis=0)] + rows_all[i + 1:]))
        k = len(estimates)
        if k > 1:
            loo = np.array(estimates)
            spread = math.sqrt((k - 1) / k * ((loo - loo.mean()) ** 2).sum())
            alpha_ci = (max(alpha - 1.96 * spread, 0.0), alpha + 1.96 * spread)
    rho, rho_ci = spec.vehicle.track_correlation, None
    if settings.fit_track_correlation:
        variance, rho, rho_ci = _fit_track_correlation(model, parts, fs, alpha, settings.overlap)
    else:
        variance = _interval(per_segment(alpha), settings.overlap)
    speeds = [speed for _, _, speed, _ in parts]
    return RoadEstimate(variance, alpha, alpha_ci, iso8608_class(max(variance.value, 0.0), alpha),
                        float(np.mean(speeds)), segments, (low, high), rho, rho_ci)


def _fit_track_correlation(model, parts, fs: float, alpha: float, overlap: float
                           ) -> tuple[Interval, float, tuple[float, float]]:
    """sigma2 and rho from the vertical acceleration and the roll rate together: each segment's band power of
    either is sigma2 (A_same + rho A_cross) of the model's same-track and cross-track parts (the heave sees the
    tracks' sum, the roll their difference), two equations for (sigma2, sigma2 rho) per segment. The interval of
    rho by jackknife over the segments that do not overlap."""
    first, second = [], []
    for rows, f, speed, roll in parts:
        A = np.array([[road_response(model, speed, f, fs, alpha, channel=channel, tracks=tracks).sum()
                       for tracks in ("same", "cross")] for channel in ("accel", "roll_rate")])
        solved = np.linalg.solve(A, np.vstack([rows.sum(axis=1), roll.sum(axis=1)]))  # (2, segments)
        first.append(solved[0])
        second.append(solved[1])
    x1, x2 = np.concatenate(first), np.concatenate(second)
    if not x1.sum() > 0.0:
        raise ExcitationError("the vertical acceleration and the roll rate show no road: nothing to fit the track "
                              "correlation to")
    rho = float(np.clip(x2.sum() / x1.sum(), -1.0, 1.0))
    stride = max(1, int(round(1.0 / (1.0 - overlap))))
    a1, a2 = x1[::stride], x2[::stride]
    k = a1.size
    if k < 2:
        return _interval(x1, overlap), rho, (-1.0, 1.0)
    rest = a1.sum() - a1
    if not (rest > 0.0).all():  # one segment holds all the road: no spread to tell
        return _interval(x1, overlap), rho, (-1.0, 1.0)
    loo = (a2.sum() - a2) / rest
    spread = math.sqrt((k - 1) / k * ((loo - loo.mean()) ** 2).sum())
    return _interval(x1, overlap), rho, (max(rho - 1.96 * spread, -1.0), min(rho + 1.96 * spread, 1.0))


def base_intensities(spec) -> dict[str, float]:
    """A non-wheeled model's base acceleration intensities by axis (BASE_AXES)."""
    return dict(zip(BASE_AXES, as_chain(spec).intensities))


def with_base_intensities(spec, intensity) -> object:
    """A non-wheeled ``spec`` with the base acceleration intensities of ``intensity`` (BASE_AXES keys; an axis not
    given keeps the spec's, a negative one is 0)."""
    def value(axis: str, own: float) -> float:
        return max(float(intensity.get(axis, own)), 0.0)

    spec = as_chain(spec)
    return replace(spec, intensities=tuple(value(axis, q) for axis, q in zip(BASE_AXES, spec.intensities)))


def _differenced_rate_response(freqs: np.ndarray, fs: float, aliases: int = 4) -> np.ndarray:
    """Per unit angular-acceleration intensity, the one-sided PSD per Hz of differenced mean rates: 2 sinc^4."""
    x = np.pi * (np.asarray(freqs, dtype=float)[:, None] + fs * np.arange(-aliases, aliases + 1)[None, :]) / fs
    return 2.0 * (np.sinc(x / np.pi) ** 4).sum(axis=1)


def estimate_base(accel: np.ndarray, gyro: np.ndarray | None, fs: float,
                  settings: EstimateSettings = EstimateSettings(), *, mount=None,
                  angular: Mapping[str, float] | None = None) -> BaseEstimate:
    """White base acceleration intensities from a base IMU: ``accel`` (n, 3) sample-mean accelerations (m/s^2,
    gravity included: it is a constant), ``gyro`` (n, 3) sample-mean rates (rad/s) or None (linear axes only).

    ``mount`` (:class:`~mobman_ros.core.model.spec.ImuMount`, default at the root with its axes): where the IMU sits on
    the base. Its accelerometer reads G (a + alpha x p) and its gyro G omega (G its axes' rotation from the root's,
    p its position): with independent white axes each reading's level is sum_j G_ij^2 q_j (+ (G [p]x)_ik^2 q_alpha_k
    for the accelerometer), solved per segment for the root's six intensities. Without rates, the angular
    intensities ``angular`` (the model's; 0 if not given) stand in for the lever's share.

    Raises
    ------
    ExcitationError
        On a signal too short or not finite, or IMU axes that mix the base's so that they cannot be told apart.
    """
    from ..model.chain import rotation_rpy

    accel = np.asarray(accel, dtype=float).reshape(-1, 3)
    low, high = settings.checked_band(fs)
    xyz, rpy = (mount.xyz, mount.rpy) if mount is not None else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    G = rotation_rpy(rpy).T  # root axes -> the IMU's
    p = np.asarray(xyz, dtype=float)
    lever = -G @ np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])  # G (alpha x p) = lever alpha
    mixing = G ** 2
    if np.linalg.cond(mixing) > 1e8:
        raise ExcitationError(f"imu.rpy {list(rpy)}: the IMU's axes mix the base's so that their intensities cannot "
                              "be told apart (rotate it by other than 45 degrees, or align it with the root)")

    def levels(signal: np.ndarray, response) -> np.ndarray:
        freqs, psd = segment_spectra(signal, fs, settings)
        band = (freqs >= low) & (freqs <= high) & (freqs > 0)
        noise, gain = response(freqs[band])
        return ((psd[:, band] - noise) / gain).mean(axis=1)

    accel_noise = settings.accel_noise_density ** 2
    measured = np.stack([levels(accel[:, i], lambda f: (accel_noise, 2.0)) for i in range(3)], axis=1)  # (K, 3)
    out = {}
    if gyro is not None:
        rates = np.diff(np.asarray(gyro, dtype=float).reshape(-1, 3), axis=0) * fs

        def rate_response(f: np.ndarray):
            # the sensor's white rate noise, differenced: 2 (1 - cos 2 pi f / fs) fs^2 times its density squared
            noise = settings.gyro_noise_density ** 2 * 2.0 * (1.0 - np.cos(2 * np.pi * f / fs)) * fs ** 2
            return noise, _differenced_rate_response(f, fs)

        rotation = np.stack([levels(rates[:, i], rate_response) for i in range(3)], axis=1)
        k = min(len(rotation), len(measured))
        measured, q_alpha = measured[:k], np.linalg.solve(mixing, rotation[:k].T).T  # (K, 3)
        for i, axis in enumerate(BASE_AXES[3:]):
            out[axis] = _interval(q_alpha[:, i], settings.overlap)
    else:
        q_alpha = np.array([(angular or {}).get(axis, 0.0) for axis in BASE_AXES[3:]])[None, :]
    q_linear = np.linalg.solve(mixing, (measured - q_alpha @ (lever ** 2).T).T).T
    for i, axis in enumerate(BASE_AXES[:3]):
        out[axis] = _interval(q_linear[:, i], settings.overlap)
    return BaseEstimate({axis: out[axis] for axis in BASE_AXES if axis in out}, len(measured), (low, high))
