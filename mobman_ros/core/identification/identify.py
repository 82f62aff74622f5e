"""Identification of dynamic parameter deviations from tip vibration amplitudes, on the one chain model.

Thesis chapters 9-10, as MODEL.md section 6 states them. A test is a pose
held still while the base is shaken harmonically at one frequency along one
of its six axes; the measured tip amplitudes (position x, y, z and rotation
rx, ry, rz in the chain root frame; complex) are compared with the model's
x = J Z^-1 F0, Z = K - w^2 D + i w C, F0 = -M_f,axis a0.

The parameters (:mod:`.parameters`) enter K, C, D and F0 linearly: a
stiffness or damping by one diagonal entry (dZ/dp exact), a planar link's
inertial parameters through the linearisation (central differences, exact up
to rounding), and the propagation matrix is the analytic
dx/dp = J Z^-1 (dF0/dp - dZ/dp Z^-1 F0) (9.11).

Scaling (MODEL.md 6): parameters by their nominal values (the unknowns are
relative deviations), amplitude components by their noise level; real and
imaginary parts stacked. The identifiable subset is found by the SVD (the
rank from the jump in kappa_i = s_i / s_i+1) and column-pivoted QR picks
which parameters carry it; the others keep their nominal values. Gauss-
Newton iterates to convergence; standard errors come from the residuals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from ..dynamics.modes import natural_frequencies
from ..dynamics.spatial import build_spatial_model
from ..model.robot import BASE_AXES, SpatialModelSpec
from .parameters import (JOINT_KINDS, IdentificationError, parameter_names, parameter_scales, parameter_values,
                         split_name, unphysical, with_parameters)

__all__ = ["TIP_COMPONENTS", "HarmonicTest", "IdentificationError", "Identifiability", "IdentificationResult",
           "tip_amplitudes", "propagation_matrix", "identifiability", "identify", "plan_experiment", "plan_on_grid",
           "predicted_relative_errors", "identifiability_index", "relative_error", "parameter_names",
           "parameter_values", "with_parameters"]

#: the tip amplitude's components: position (m) and rotation (rad) in the chain root frame
TIP_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
#: the components a planar model moves (the others are zero by construction: not measurements of it)
PLANE_COMPONENTS = (0, 2, 4)


@dataclass(frozen=True)
class HarmonicTest:
    """One test: pose, excitation, measured tip amplitudes.

    Attributes
    ----------
    theta : (n,) joint positions (the JointState's, chain order), rad.
    omega : excitation frequency, rad/s.
    axis : base axis shaken, one of ``BASE_AXES`` (x, y, z, roll, pitch, yaw of the chain root).
    base_amplitude : complex base acceleration amplitude, m/s^2 (rad/s^2 about an axis).
    tip_amplitude : (6,) complex measured tip amplitudes, ``TIP_COMPONENTS``; NaN = not measured.
    noise : (6,) standard deviation of the real and of the imaginary part of each component.
    """

    theta: np.ndarray
    omega: float
    axis: str
    base_amplitude: complex
    tip_amplitude: np.ndarray
    noise: np.ndarray


def _checked(spec: SpatialModelSpec) -> None:
    if spec.wheeled:
        raise IdentificationError("identification takes a model of a shaken base (model: nonwheeled), got "
                                  f"a {spec.model}")


def _system(spec: SpatialModelSpec, tests: list[HarmonicTest]):
    """Z (m, f, f), F0 (m, f), J (m, 6, f) of each test."""
    model = build_spatial_model(spec, np.array([t.theta for t in tests], dtype=float))
    omega = np.array([t.omega for t in tests])[:, None, None]
    Z = model.stiffness[None] - omega ** 2 * model.mass + 1j * omega * model.damping[None]
    axis = np.array([BASE_AXES.index(t.axis) for t in tests])
    a0 = np.array([t.base_amplitude for t in tests])
    F0 = model.base_accel_inputs[np.arange(len(tests)), :, axis] * a0[:, None]
    return Z, F0, model.tip_jacobian


def tip_amplitudes(spec: SpatialModelSpec, tests: list[HarmonicTest]) -> np.ndarray:
    """(m, 6) complex model tip amplitudes x = J Z^-1 F0."""
    _checked(spec)
    Z, F0, J = _system(spec, tests)
    Q = np.linalg.solve(Z, F0[..., None])[..., 0]
    return np.einsum("mij,mj->mi", J, Q)


def propagation_matrix(spec: SpatialModelSpec, tests: list[HarmonicTest], names: list[str]) -> np.ndarray:
    """(m, 6, p) complex d(tip amplitude)/d(parameter), SI units (thesis 9.11)."""
    _checked(spec)
    Z, F0, J = _system(spec, tests)
    values, scales = parameter_values(spec, names), parameter_scales(spec, names)
    Q = np.linalg.solve(Z, F0[..., None])[..., 0]
    omega = np.array([t.omega for t in tests])
    column = {name: len(spec.base_coordinates) + k for k, name in enumerate(spec.flexible_names)}
    out = np.empty((len(tests), 6, len(names)), dtype=complex)
    for j, name in enumerate(names):
        index, kind = split_name(spec, name)
        if kind in JOINT_KINDS:  # one diagonal entry of K or of i w C
            c = column[spec.joint_names[index]]
            rhs = np.zeros_like(Q)
            rhs[:, c] = -(1.0 if kind == "stiffness" else 1j * omega) * Q[:, c]
        else:  # a central difference: exact (up to rounding) where the parameter enters linearly
            h = 1e-3 * scales[j]
            Zu, Fu, _ = _system(with_parameters(spec, [name], [values[j] + h]), tests)
            Zd, Fd, _ = _system(with_parameters(spec, [name], [values[j] - h]), tests)
            rhs = (Fu - Fd) / (2 * h) - np.einsum("mij,mj->mi", (Zu - Zd) / (2 * h), Q)
        out[:, :, j] = np.einsum("mij,mj->mi", J, np.linalg.solve(Z, rhs[..., None])[..., 0])
    return out


def _stack(tests: list[HarmonicTest], complex_rows: np.ndarray) -> np.ndarray:
    """Measured components only, scaled by their noise, real then imaginary: (2 * k, ...)."""
    mask = np.array([np.isfinite(t.tip_amplitude) for t in tests])
    noise = np.array([t.noise for t in tests])
    with np.errstate(invalid="ignore", divide="ignore"):  # the components not measured have no noise level
        scaled = complex_rows / (noise[..., None] if complex_rows.ndim == 3 else noise)
    picked = scaled[mask]
    return np.concatenate([picked.real, picked.imag], axis=0)


@dataclass(frozen=True)
class Identifiability:
    """SVD of the scaled propagation matrix.

    Attributes
    ----------
    singular_values : descending.
    kappa : s_i / s_i+1 (9.38).
    rank : identifiable rank.
    Id : identifiability index (prod s_i^2)^(1/n) / m (9.37), from sums of logarithms.
    identifiable : names of the parameters that carry the rank (column-pivoted QR).
    """

    singular_values: np.ndarray
    kappa: np.ndarray
    rank: int
    Id: float
    identifiable: list[str]


def identifiability(spec: SpatialModelSpec, tests: list[HarmonicTest], names: list[str], *,
                    kappa_threshold: float = 100.0, rank: int | None = None) -> Identifiability:
    """Singular values, kappa, rank and Id of a test set, scaled as MODEL.md 6 says."""
    P = _stack(tests, propagation_matrix(spec, tests, names)) * parameter_scales(spec, names)[None, :]
    s = np.linalg.svd(P, compute_uv=False)
    n = len(names)
    with np.errstate(divide="ignore", invalid="ignore"):  # an exactly zero s_i+1: kappa = inf
        kappa = s[:-1] / s[1:]
        log_s = np.log(s)
    if rank is None:
        tiny = s <= s[0] * 1e-12
        rank = int(np.argmax(tiny)) if tiny.any() else n
        jumps = np.flatnonzero(kappa[:max(rank - 1, 0)] > kappa_threshold) if rank > 1 else []
        if len(jumps):
            rank = int(jumps[0]) + 1
    Id = float(np.exp(2.0 * np.mean(log_s))) / len(tests) if np.all(s > 0) else 0.0
    _, _, pivots = scipy.linalg.qr(P, pivoting=True, mode="economic")
    identifiable = [names[i] for i in sorted(pivots[:rank])]
    return Identifiability(s, kappa, rank, Id, identifiable)


@dataclass(frozen=True)
class IdentificationResult:
    """Estimates with standard errors, and how they were obtained."""

    names: list[str]
    nominal: np.ndarray
    estimate: np.ndarray
    std_error: np.ndarray  # NaN for parameters kept at nominal
    identified: np.ndarray  # bool
    identifiability: Identifiability
    residual_rms_before: float  # in noise units
    residual_rms_after: float
    iterations: int
    converged: bool
    reasons: dict = field(default_factory=dict)  # name -> why it was kept at nominal

    def corrected(self, spec: SpatialModelSpec) -> SpatialModelSpec:
        """The model with the estimates applied."""
        return with_parameters(spec, self.names, self.estimate)


def identify(spec: SpatialModelSpec, tests: list[HarmonicTest], names: list[str] | None = None, *,
             kappa_threshold: float = 100.0, rank: int | None = None, max_iterations: int = 30,
             tolerance: float = 1e-10, max_relative_error: float | None = None) -> IdentificationResult:
    """Fit parameter deviations by Gauss-Newton on the identifiable subset.

    ``max_relative_error``: a parameter of the identifiable subset whose relative standard error the tests would give
    at the nominal model (Fisher information) exceeds this is kept at nominal too, the worst first (a parameter the
    tests barely see would otherwise be fitted into the nonlinear range, where its standard error means nothing).

    Raises
    ------
    IdentificationError
        With too few measured components for the parameters asked for.
    """
    names = list(names or parameter_names(spec))
    n_rows = 2 * sum(int(np.isfinite(t.tip_amplitude).sum()) for t in tests)
    if n_rows <= len(names):  # also leaves no degree of freedom for the standard errors
        per_test = 2 * max((int(np.isfinite(t.tip_amplitude).sum()) for t in tests), default=6) or 12
        more = math.ceil((len(names) + 1 - n_rows) / per_test)
        raise IdentificationError(f"{len(tests)} test(s) give {n_rows} real measurements for {len(names)} "
                                  f"parameters: at least {more} more test(s) needed")
    ident = identifiability(spec, tests, names, kappa_threshold=kappa_threshold, rank=rank)
    free = list(ident.identifiable)
    reasons = {name: "not separable from the identified parameters with these tests" for name in names
               if name not in free}
    while max_relative_error is not None and free:
        errors = predicted_relative_errors(spec, tests, free)
        worst = int(np.argmax(errors))
        if errors[worst] <= max_relative_error:
            break
        reasons[free[worst]] = (f"too weakly excited to determine (a relative standard error of "
                                f"{100 * errors[worst]:.0f} % predicted; test nearer the modes it shapes)")
        del free[worst]
    if not free:
        raise IdentificationError("no parameter is determined by these tests: " + "; ".join(
            f"{name}: {why}" for name, why in reasons.items()))
    nominal = parameter_values(spec, names)
    scale = parameter_scales(spec, free)
    measured = np.array([t.tip_amplitude for t in tests])

    def residual(model_spec: SpatialModelSpec) -> np.ndarray:
        diff = np.nan_to_num(measured - tip_amplitudes(model_spec, tests))
        return _stack(tests, diff)

    current = spec
    r = residual(current)
    rms_before = float(np.sqrt(np.mean(r ** 2)))
    converged = False
    iterations = 0
    previous_ss = float(np.sum(r ** 2))
    for iterations in range(1, max_iterations + 1):
        P = _stack(tests, propagation_matrix(current, tests, free)) * scale[None, :]
        step, *_ = np.linalg.lstsq(P, r, rcond=None)
        values = parameter_values(current, free)
        t = 1.0
        while True:  # step halving keeps every iterate physical and the residual falling
            trial_values = values + t * step * scale
            trial = _physical(current, free, trial_values)
            if trial is not None:
                r_trial = residual(trial)
                if np.sum(r_trial ** 2) <= np.sum(r ** 2) * (1 + 1e-12) or t < 1e-6:
                    break
            t *= 0.5
            if t < 1e-6:
                trial, r_trial = current, r
                break
        current, r = trial, r_trial
        ss = float(np.sum(r ** 2))
        # converged: the step is negligible, or the residual no longer falls (the optimum, with noise)
        if np.max(np.abs(t * step)) < tolerance or (t == 1.0 and previous_ss - ss <= 1e-10 * previous_ss):
            converged = True
            break
        previous_ss = ss
    P = _stack(tests, propagation_matrix(current, tests, free)) * scale[None, :]
    dof = max(n_rows - len(free), 1)
    sigma2 = float(np.sum(r ** 2)) / dof
    cov_rel = sigma2 * np.linalg.inv(P.T @ P)
    std_free = np.sqrt(np.diag(cov_rel)) * scale
    estimate = parameter_values(current, names)
    std = np.full(len(names), np.nan)
    identified = np.zeros(len(names), dtype=bool)
    for i, name in enumerate(free):
        j = names.index(name)
        std[j] = std_free[i]
        identified[j] = True
    return IdentificationResult(names, nominal, estimate, std, identified, ident, rms_before,
                                float(np.sqrt(np.mean(r ** 2))), iterations, converged, reasons)


def _physical(spec: SpatialModelSpec, names: list[str], values: np.ndarray) -> SpatialModelSpec | None:
    """The model with these values, or None when a value leaves the physical range."""
    trial = with_parameters(spec, names, values)
    return None if unphysical(trial) else trial


def relative_error(estimate: np.ndarray, actual: np.ndarray) -> float:
    """Thesis (9.43): mean over parameters of |eps_E / eps_A - 1|."""
    return float(np.mean(np.abs(np.asarray(estimate) / np.asarray(actual) - 1.0)))


def plan_experiment(spec: SpatialModelSpec, candidates: list[HarmonicTest], n: int, names: list[str], *,
                    exchange_passes: int = 2) -> list[int]:
    """Choose ``n`` candidate tests maximising Id (D-optimal): greedy, then exchange.

    Candidates need ``theta``, ``omega``, ``axis``, ``base_amplitude`` and ``noise``;
    their ``tip_amplitude`` is ignored. Id is evaluated over ``names``.
    """
    if n > len(candidates):
        raise IdentificationError(f"asked for {n} tests from {len(candidates)} candidates")
    scale = parameter_scales(spec, names)
    noise = np.array([t.noise for t in candidates])
    rows = propagation_matrix(spec, candidates, names) / noise[..., None] * scale
    rows = np.concatenate([rows.real, rows.imag], axis=1)
    info = np.einsum("mri,mrj->mij", rows, rows)  # Fisher information per candidate
    p = len(names)
    ridge = 1e-12 * np.trace(info.sum(axis=0)) / p * np.eye(p)  # keeps the first picks finite

    def logdets(base: np.ndarray) -> np.ndarray:
        """log det(base + info_i) of every candidate i (-inf where not positive)."""
        sign, value = np.linalg.slogdet(base[None] + info)
        return np.where(sign > 0, value, -np.inf)

    chosen: list[int] = []
    total = ridge.copy()
    for _ in range(n):
        gain = logdets(total)
        gain[chosen] = -np.inf
        chosen.append(int(np.argmax(gain)))
        total = total + info[chosen[-1]]
    for _ in range(exchange_passes):
        improved = False
        for pos in range(n):
            current = np.linalg.slogdet(total)[1]
            without = total - info[chosen[pos]]
            gain = logdets(without)
            gain[chosen] = -np.inf
            best = int(np.argmax(gain))
            if gain[best] > current + 1e-12:
                chosen[pos], total, improved = best, without + info[best], True
        if not improved:
            break
    return chosen


def predicted_relative_errors(spec: SpatialModelSpec, tests: list[HarmonicTest], names: list[str]) -> np.ndarray:
    """Relative standard errors the tests would give each parameter at the nominal model (Fisher information)."""
    P = _stack(tests, propagation_matrix(spec, tests, names)) * parameter_scales(spec, names)[None, :]
    info = P.T @ P
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.clip(np.diag(np.linalg.pinv(info, rcond=1e-12)), 0.0, None))


def identifiability_index(spec: SpatialModelSpec, tests: list[HarmonicTest], names: list[str]) -> float:
    """Id (9.37) of a test set over ``names``."""
    return identifiability(spec, tests, names, rank=len(names)).Id


@dataclass(frozen=True)
class GridPlan:
    """An experiment planned over candidate poses (:func:`plan_on_grid`).

    Attributes
    ----------
    candidates : the tests considered: every candidate pose at its :func:`candidate_frequencies` along every axis
        asked for.
    chosen : the tests of the plan.
    index : the plan's identifiability index.
    random_indices : the index of random plans of the same size, for comparison.
    grid_step_deg : the grid's step, deg (NaN: the poses were drawn at random, the grid being too large).
    """

    candidates: list
    chosen: list
    index: float
    random_indices: list
    grid_step_deg: float


#: candidate poses at most: a finer joint grid than this is replaced by as many random poses
MAX_CANDIDATE_POSES = 400


def candidate_poses(spec: SpatialModelSpec, step_deg: float, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """(poses (k, n), grid step in deg or NaN): every pose of a joint grid of ``step_deg`` over [-180, 180), or,
    when the grid has more than ``MAX_CANDIDATE_POSES`` poses (more than three joints at 30 deg), as many poses drawn
    uniformly."""
    grid = np.radians(np.arange(-180, 180, step_deg))
    n = spec.n_links
    if grid.size ** n <= MAX_CANDIDATE_POSES:
        return np.array(np.meshgrid(*[grid] * n, indexing="ij")).reshape(n, -1).T, float(step_deg)
    return rng.uniform(-math.pi, math.pi, (MAX_CANDIDATE_POSES, n)), math.nan


def candidate_frequencies(wn: np.ndarray, max_frequency: float = math.inf,
                          resonance_margin: float = 0.03) -> list[float]:
    """Test frequencies (rad/s) at a pose of natural frequencies ``wn`` (ascending): below the first mode, between
    each two consecutive modes (their geometric mean), above the last; those up to ``max_frequency`` (rad/s) and
    farther than ``resonance_margin`` (relative) from every mode (a test there is refused: ill-conditioned)."""
    picks = [0.6 * wn[0], *np.sqrt(wn[:-1] * wn[1:]), 1.4 * wn[-1]]
    return [float(w) for w in picks
            if w <= max_frequency and np.min(np.abs(w / np.maximum(wn, 1e-300) - 1.0)) >= resonance_margin]


def plan_on_grid(spec: SpatialModelSpec, names: list[str], n: int, *, step_deg: float = 30.0, draws: int = 20,
                 seed: int = 0, axes: tuple[str, ...] = ("z",), noise: float = 1e-5,
                 max_frequency: float = math.inf, resonance_margin: float = 0.03) -> GridPlan:
    """Plan ``n`` tests for ``names`` over candidate poses (:func:`candidate_poses`) at the frequencies
    :func:`candidate_frequencies` gives (up to ``max_frequency``, rad/s: what the shaker and the tip's tracking
    reach) shaken along ``axes``, and compare with ``draws`` random plans. ``noise``: the amplitude noise of every
    component (only ratios matter)."""
    _checked(spec)
    rng = np.random.default_rng(seed)
    poses, step = candidate_poses(spec, step_deg, rng)
    model = build_spatial_model(spec, poses)
    wn = natural_frequencies(model.mass, np.broadcast_to(model.stiffness, model.mass.shape))
    candidates = []
    for th, w in zip(poses, wn):
        for omega in candidate_frequencies(w, max_frequency, resonance_margin):
            for axis in axes:
                candidates.append(HarmonicTest(th, float(omega), axis, 1.0, np.zeros(6, complex), np.full(6, noise)))
    if n > len(candidates):
        raise IdentificationError(f"{len(candidates)} candidate tests for a plan of {n}: raise the highest frequency "
                                  "or allow more axes")
    chosen = [candidates[i] for i in plan_experiment(spec, candidates, n, names)]
    randoms = [identifiability_index(spec, [candidates[i] for i in rng.choice(len(candidates), n, replace=False)],
                                     names) for _ in range(draws)]
    return GridPlan(candidates, chosen, identifiability_index(spec, chosen, names), randoms, step)
