"""Harmonic tests found in a recording: segments, frequency, complex amplitudes.

Pure signal processing on sampled arrays (no bag I/O):

* still segments: every joint moves less than a threshold speed, long enough;
* the settling transient at the start of a segment is skipped;
* the excitation frequency: the FFT peak of the base acceleration, refined by
  maximising the least-squares sine fit;
* complex amplitudes A of each signal s(t) = Re(A e^{i w t}) + c by linear
  least squares on [cos, sin, 1]; the amplitude noise (std of the real and
  imaginary part) follows from the fit residual.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math

import numpy as np
from scipy.optimize import minimize_scalar


@dataclass(frozen=True)
class SineFit:
    """Least-squares fit s(t) = Re(amplitude e^{i omega t}) + offset.

    Attributes
    ----------
    amplitude : complex.
    offset : constant part.
    residual_std : std of what the fit leaves.
    amplitude_std : std of the real (and of the imaginary) part of the amplitude estimate.
    r2 : fraction of the variance the sine explains.
    """

    amplitude: complex
    offset: float
    residual_std: float
    amplitude_std: float
    r2: float


def sine_fit(t: np.ndarray, s: np.ndarray, omega: float, free_modes: np.ndarray | None = None) -> SineFit:
    """Fit one signal at a known frequency (t in s, omega in rad/s).

    ``free_modes``: complex eigenvalues lambda_k (1/s) of a free response fitted beside the sine, each as
    e^{Re(lambda) t} (cos, sin)(Im(lambda) t) with coefficients of its own (t from the window's start): a test
    that starts abruptly carries its system's free response, which then biases the amplitude no more.
    """
    t = np.asarray(t, dtype=float)
    s = np.asarray(s, dtype=float)
    columns = [np.cos(omega * t), np.sin(omega * t), np.ones_like(t)]
    for lam in np.asarray(free_modes if free_modes is not None else [], dtype=complex):
        envelope = np.exp(lam.real * (t - t[0]))
        columns.append(envelope * np.cos(lam.imag * (t - t[0])))
        if lam.imag != 0.0:
            columns.append(envelope * np.sin(lam.imag * (t - t[0])))
    X = np.stack(columns, axis=1)
    coef, *_ = np.linalg.lstsq(X, s, rcond=None)
    resid = s - X @ coef
    dof = max(t.size - X.shape[1], 1)
    res_std = float(np.sqrt(np.sum(resid ** 2) / dof))
    # cov(coef) = sigma^2 (X^T X)^-1; the cos and sin coefficients have ~2 sigma^2 / N
    cov = res_std ** 2 * np.linalg.pinv(X.T @ X)
    amp_std = float(np.sqrt(0.5 * (cov[0, 0] + cov[1, 1])))
    total = float(np.sum((s - s.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid ** 2)) / total if total > 0 else 0.0
    # a cos + b sin = Re((a - i b) e^{i w t})
    return SineFit(complex(coef[0], -coef[1]), float(coef[2]), res_std, amp_std, r2)


def free_modes(spec, theta, settle: float, floor: float = 1e-4) -> np.ndarray:
    """The eigenvalues (one of each conjugate pair) of a shaken chain's mechanical modes at ``theta`` whose free
    response is still above ``floor`` of its start ``settle`` s after it (the columns :func:`sine_fit` needs)."""
    from ..dynamics.spatial import build_spatial_model

    lam = np.linalg.eigvals(build_spatial_model(spec, np.asarray(theta, dtype=float)).mechanical_matrix)
    lam = lam[(lam.imag >= 0.0) & (np.exp(lam.real * settle) > floor)]
    return lam[np.argsort(lam.imag)]


def estimate_frequency(t: np.ndarray, s: np.ndarray) -> float:
    """Dominant frequency (rad/s) of a sampled sinusoid: FFT peak, refined by the sine fit."""
    t = np.asarray(t, dtype=float)
    s = np.asarray(s, dtype=float) - np.mean(s)
    dt = float(np.median(np.diff(t)))
    n = s.size
    window = np.hanning(n)
    spectrum = np.abs(np.fft.rfft(s * window))
    freqs = np.fft.rfftfreq(n, dt) * 2 * np.pi
    k = int(np.argmax(spectrum[1:])) + 1
    step = freqs[1] - freqs[0]

    def misfit(w: float) -> float:
        return sine_fit(t, s, w).residual_std

    result = minimize_scalar(misfit, bounds=(max(freqs[k] - 1.5 * step, 1e-6), freqs[k] + 1.5 * step),
                             method="bounded", options={"xatol": 1e-10 * freqs[k]})
    # the misfit is flat at its minimum: finish with Gauss-Newton on (a, b, c, omega)
    w = float(result.x)
    tc = t - t.mean()  # centred time keeps the omega column well conditioned
    for _ in range(6):
        c, sn = np.cos(w * tc), np.sin(w * tc)
        X = np.stack([c, sn, np.ones_like(tc)], axis=1)
        a, b, off = np.linalg.lstsq(X, s, rcond=None)[0]
        J = np.stack([c, sn, np.ones_like(tc), tc * (-a * sn + b * c)], axis=1)
        delta = np.linalg.lstsq(J, s - X @ [a, b, off], rcond=None)[0]
        w += float(delta[3])
        if abs(delta[3]) < 1e-15 * w:
            break
    return w


@dataclass(frozen=True)
class Segment:
    """A still stretch of a recording: sample indices [start, stop) and the mean joint positions."""

    start: int
    stop: int
    positions: np.ndarray


def still_segments(t: np.ndarray, positions: np.ndarray, *, max_speed: float = 1e-3,
                   min_duration: float = 3.0, max_gap_factor: float = 3.0) -> tuple[list[Segment], list[str]]:
    """Segments where every joint is still; also the reasons stretches were cut.

    A gap between samples longer than ``max_gap_factor`` times the median
    interval (dropped samples) ends a segment.
    """
    t = np.asarray(t, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if t.size < 3:
        return [], ["fewer than 3 joint-state samples"]
    dt = np.diff(t)
    median = float(np.median(dt))
    speed = np.max(np.abs(np.diff(positions, axis=0)), axis=1) / np.maximum(dt, 1e-12)
    still = (speed < max_speed) & (dt < max_gap_factor * median)
    notes = []
    if np.any(dt >= max_gap_factor * median):
        notes.append(f"{int(np.sum(dt >= max_gap_factor * median))} gap(s) of dropped samples split segments")
    segments = []
    k = 0
    while k < still.size:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < still.size and still[j]:
            j += 1
        start, stop = k, j + 1  # samples k..j are still
        if t[stop - 1] - t[start] >= min_duration:
            segments.append(Segment(start, stop, positions[start:stop].mean(axis=0)))
        k = j
    return segments, notes


def excitation_runs(t: np.ndarray, a: np.ndarray, *, window: float = 1.0, min_amplitude: float = 0.05,
                    min_r2: float = 0.8, freq_tol: float = 0.02) -> list[tuple[int, int, float]]:
    """Stretches of one steady excitation frequency: [(start, stop, omega)] as sample indices.

    Short windows (``window`` s, half overlapping) are fitted with a sine; a
    window counts when the sine explains ``min_r2`` of it with at least
    ``min_amplitude``; consecutive counted windows whose frequencies agree
    within ``freq_tol`` form a run. A window straddling a change of frequency
    fits badly and breaks the run, so does one without excitation.
    """
    t = np.asarray(t, dtype=float)
    a = np.asarray(a, dtype=float)
    if t.size < 8:
        return []
    dt = float(np.median(np.diff(t)))
    n_win = max(int(round(window / dt)), 8)
    hop = max(n_win // 2, 1)
    runs: list[list] = []
    for start in range(0, t.size - n_win + 1, hop):
        seg = slice(start, start + n_win)
        ts, s = t[seg], a[seg]
        if np.sqrt(2) * np.std(s) < min_amplitude:
            runs.append(None)
            continue
        w = estimate_frequency(ts, s)
        fit = sine_fit(ts, s, w)
        ok = fit.r2 >= min_r2 and abs(fit.amplitude) >= min_amplitude
        runs.append([start, start + n_win, w] if ok else None)
    out: list[tuple[int, int, float]] = []
    current = None
    for item in runs + [None]:
        if item is not None and current is not None and abs(item[2] / current[2] - 1.0) < freq_tol:
            current[1] = item[1]
        else:
            if current is not None:
                out.append((current[0], current[1], current[2]))
            current = list(item) if item is not None else None
    return out


class _FreeResponse(NamedTuple):
    """The free response of a shaker test started from rest, mode by mode (nominal model)."""

    amplitude: np.ndarray  # (k,) each mode's tip amplitude over the forced one (position and rotation: the larger)
    decay: np.ndarray  # (k,) 1/s, -Re(lambda_k)
    detuning: np.ndarray  # (k,) rad/s, |Im(lambda_k) - omega|


def _free_response(spec, theta, omega: float, axis: str) -> _FreeResponse:
    """The response to a base acceleration cos(omega t) from rest is the forced response plus a free one that starts
    at minus the forced state; each mode's share of it, relative to the forced tip motion (position and rotation
    separately, the larger)."""
    from ..dynamics.spatial import build_spatial_model, spatial_state_space
    from ..model.robot import BASE_AXES

    model = build_spatial_model(spec, np.asarray(theta, dtype=float))
    ss = spatial_state_space(model)
    A, b = ss.A, ss.noise_inputs[:, BASE_AXES.index(axis)]
    f = model.n_free
    forced = np.linalg.solve(1j * omega * np.eye(A.shape[0]) - A, b)
    lam, U = np.linalg.eig(A)
    c = np.linalg.solve(U, -forced.real)
    upper = lam.imag >= 0.0  # a conjugate pair is counted once, with twice the amplitude
    lam, U, c = lam[upper], U[:, upper], c[upper]
    twice = np.where(lam.imag > 0.0, 2.0, 1.0)
    share = np.zeros(lam.size)
    for rows in (slice(0, 3), slice(3, 6)):
        J = model.tip_jacobian[rows]
        scale = float(np.linalg.norm(J @ forced[:f]))
        if scale > 1e-12 * float(np.abs(J).max(initial=0.0)) and scale > 0.0:
            share = np.maximum(share, twice * np.linalg.norm(J @ U[:f] * c, axis=0) / scale)
    return _FreeResponse(share, -lam.real, np.abs(lam.imag - omega))


def transient_bias(spec, theta, omega: float, axis: str, settle: float, window: float) -> float:
    """Bound on the relative bias of a tip amplitude fitted ``settle`` s after a shaker started from rest.

    Fitted with a sine at omega over ``window`` s, mode k's free response leaks into the amplitude by at most
    a_k e^{-sigma_k settle} min(1, 3 / (|omega_k - omega| window)) (a_k its tip amplitude over the forced one, sigma_k
    its decay rate); the bound is the largest of these. A lightly damped arm needs long tests: the thesis arm's
    2.8 Hz mode (damping 0.4 %) leaves several per cent after 10 s.

    Parameters
    ----------
    spec : the model of a shaken base (a chain model).
    theta : (n,) joint positions, rad.
    omega : rad/s, the excitation.
    axis : the excited base axis (``BASE_AXES``).
    settle, window : s, from the shaker's start to the fit window, and the window's length.
    """
    free = _free_response(spec, theta, omega, axis)
    leakage = np.minimum(1.0, 3.0 / np.maximum(free.detuning * window, 1e-300))
    return float(np.max(free.amplitude * leakage * np.exp(-free.decay * settle), initial=0.0))


def required_dwell(spec, theta, omega: float, axis: str, settle: float, bias: float = 0.01,
                   min_cycles: float = 3.0) -> float:
    """The shortest test, s from the shaker's start, whose fit after ``settle`` s keeps the transient bias bound
    (:func:`transient_bias`) at or below ``bias``, and lasts ``min_cycles`` cycles of the excitation after settling.
    inf when the free response left after ``settle`` is larger than ``bias`` even at zero detuning."""
    free = _free_response(spec, theta, omega, axis)
    left = free.amplitude * np.exp(-free.decay * settle)
    window = min_cycles * 2.0 * math.pi / omega
    over = left > bias
    if np.any(over):
        with np.errstate(divide="ignore"):
            window = max(window, float(np.max(3.0 * left[over] / (bias * free.detuning[over]))))
    return settle + window
