"""Identification of dynamic parameter deviations from tip vibration amplitudes.

Thesis chapters 9-10, as MODEL.md section 6 states them. A test is a pose
held still while the base is shaken harmonically at one frequency along one
base axis; the measured tip amplitudes (x, z, rotation; complex) are
compared with the model's x = J Z^-1 F0, Z = K - w^2 D + i w C,
F0 = -M_f,axis a0.

Parameters are, per link, ``stiffness``, ``damping``, ``mass``,
``first_moment`` (mass * com) and ``joint_inertia`` (inertia about the
joint): K, C, D and F0 are *linear* in them, so the derivative matrices
dZ/dp and dF0/dp come exactly from finite differences of the one generic
builder (no per-arm formulas), and the propagation matrix is the analytic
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
from dataclasses import dataclass, replace

import numpy as np
import scipy.linalg

from ..planar.builder import build_linear_model, modal_frequencies
from ..errors import CoreError
from ..model.spec import ModelSpec

KINDS = ("stiffness", "damping", "mass", "first_moment", "joint_inertia")
AXES = {"x": 0, "z": 1, "pitch": 2}


class IdentificationError(CoreError):
    """Identification cannot proceed or did not converge (says why)."""


@dataclass(frozen=True)
class HarmonicTest:
    """One test: pose, excitation, measured tip amplitudes.

    Attributes
    ----------
    theta : (n,) model joint angles, rad.
    omega : excitation frequency, rad/s.
    axis : base axis shaken: "x", "z" or "pitch" (non-wheeled model).
    base_amplitude : complex base acceleration amplitude, m/s^2 (rad/s^2 for pitch).
    tip_amplitude : (3,) complex measured tip amplitudes (x m, z m, rotation rad); NaN = not measured.
    noise : (3,) standard deviation of the real and of the imaginary part of each component.
    """

    theta: np.ndarray
    omega: float
    axis: str
    base_amplitude: complex
    tip_amplitude: np.ndarray
    noise: np.ndarray


def parameter_names(spec: ModelSpec, kinds: tuple[str, ...] = KINDS) -> list[str]:
    """``<link>.<kind>`` for every link and kind, base to tip."""
    return [f"{link.name}.{kind}" for link in spec.links for kind in kinds]


def _split(name: str) -> tuple[str, str]:
    link, _, kind = name.rpartition(".")
    if kind not in KINDS or not link:
        raise IdentificationError(f"unknown parameter {name!r} (expected <link>.{{{', '.join(KINDS)}}})")
    return link, kind


def parameter_values(spec: ModelSpec, names: list[str]) -> np.ndarray:
    """Current values of the named parameters (SI)."""
    links = {l.name: l for l in spec.links}
    out = []
    for name in names:
        link_name, kind = _split(name)
        if link_name not in links:
            raise IdentificationError(f"parameter {name!r}: no link {link_name!r}")
        link = links[link_name]
        out.append({"stiffness": link.stiffness, "damping": link.damping, "mass": link.mass,
                    "first_moment": link.first_moment, "joint_inertia": link.joint_inertia}[kind])
    return np.array(out, dtype=float)


def with_parameters(spec: ModelSpec, names: list[str], values: np.ndarray) -> ModelSpec:
    """The model with the named parameters set (com = first_moment / mass, inertia = joint_inertia - m com^2)."""
    links = {l.name: dict(stiffness=l.stiffness, damping=l.damping, mass=l.mass, first_moment=l.first_moment,
                          joint_inertia=l.joint_inertia) for l in spec.links}
    for name, value in zip(names, values):
        link_name, kind = _split(name)
        links[link_name][kind] = float(value)
    new_links = []
    for link in spec.links:
        p = links[link.name]
        mass = p["mass"]
        com = p["first_moment"] / mass
        new_links.append(replace(link, stiffness=p["stiffness"], damping=p["damping"], mass=mass, com=com,
                                 inertia=p["joint_inertia"] - mass * com ** 2))
    return replace(spec, links=tuple(new_links))


def _system(spec: ModelSpec, tests: list[HarmonicTest]):
    """Z (m, f, f), F0 (m, f), J (m, 3, f) of each test."""
    theta = np.array([t.theta for t in tests], dtype=float)
    model = build_linear_model(spec, theta)
    omega = np.array([t.omega for t in tests])[:, None, None]
    Z = model.stiffness[None] - omega ** 2 * model.mass + 1j * omega * model.damping[None]
    axis = np.array([AXES[t.axis] for t in tests])
    a0 = np.array([t.base_amplitude for t in tests])
    F0 = model.base_accel_inputs[np.arange(len(tests)), :, axis] * a0[:, None]
    return Z, F0, model.tip_jacobian


def tip_amplitudes(spec: ModelSpec, tests: list[HarmonicTest]) -> np.ndarray:
    """(m, 3) complex model tip amplitudes x = J Z^-1 F0."""
    if spec.wheeled:
        raise IdentificationError("identification takes the non-wheeled (shaken base) model")
    Z, F0, J = _system(spec, tests)
    Q = np.linalg.solve(Z, F0[..., None])[..., 0]
    return np.einsum("mij,mj->mi", J, Q)


def propagation_matrix(spec: ModelSpec, tests: list[HarmonicTest], names: list[str]) -> np.ndarray:
    """(m, 3, p) complex d(tip amplitude)/d(parameter), SI units (thesis 9.11)."""
    Z, F0, J = _system(spec, tests)
    values = parameter_values(spec, names)
    Q = np.linalg.solve(Z, F0[..., None])[..., 0]
    out = np.empty((len(tests), 3, len(names)), dtype=complex)
    for j, name in enumerate(names):
        # Z and F0 are linear in every parameter: a central difference is exact (up to rounding)
        h = 1e-3 * max(abs(values[j]), 1e-9)
        up = with_parameters(spec, [name], [values[j] + h])
        down = with_parameters(spec, [name], [values[j] - h])
        Zu, Fu, _ = _system(up, tests)
        Zd, Fd, _ = _system(down, tests)
        dZ = (Zu - Zd) / (2 * h)
        dF = (Fu - Fd) / (2 * h)
        rhs = dF - np.einsum("mij,mj->mi", dZ, Q)
        out[:, :, j] = np.einsum("mij,mj->mi", J, np.linalg.solve(Z, rhs[..., None])[..., 0])
    return out


def _stack(tests: list[HarmonicTest], complex_rows: np.ndarray) -> np.ndarray:
    """Measured components only, scaled by their noise, real then imaginary: (2 * k, ...)."""
    mask = np.array([np.isfinite(t.tip_amplitude) for t in tests])
    noise = np.array([t.noise for t in tests])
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


def identifiability(spec: ModelSpec, tests: list[HarmonicTest], names: list[str], *,
                    kappa_threshold: float = 100.0, rank: int | None = None) -> Identifiability:
    """Singular values, kappa, rank and Id of a test set, scaled as MODEL.md 6 says."""
    P = _stack(tests, propagation_matrix(spec, tests, names)) * parameter_values(spec, names)[None, :]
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

    def corrected(self, spec: ModelSpec) -> ModelSpec:
        """The model with the estimates applied."""
        return with_parameters(spec, self.names, self.estimate)


def identify(spec: ModelSpec, tests: list[HarmonicTest], names: list[str] | None = None, *,
             kappa_threshold: float = 100.0, rank: int | None = None, max_iterations: int = 30,
             tolerance: float = 1e-10) -> IdentificationResult:
    """Fit parameter deviations by Gauss-Newton on the identifiable subset.

    Raises
    ------
    IdentificationError
        With too few measured components for the parameters asked for.
    """
    names = list(names or parameter_names(spec))
    n_rows = 2 * sum(int(np.isfinite(t.tip_amplitude).sum()) for t in tests)
    if n_rows <= len(names):  # also leaves no degree of freedom for the standard errors
        per_test = 2 * max((int(np.isfinite(t.tip_amplitude).sum()) for t in tests), default=3) or 6
        more = math.ceil((len(names) + 1 - n_rows) / per_test)
        raise IdentificationError(f"{len(tests)} test(s) give {n_rows} real measurements for {len(names)} "
                                  f"parameters: at least {more} more test(s) needed")
    ident = identifiability(spec, tests, names, kappa_threshold=kappa_threshold, rank=rank)
    free = ident.identifiable
    nominal = parameter_values(spec, names)
    scale = parameter_values(spec, free)
    measured = np.array([t.tip_amplitude for t in tests])

    def residual(model_spec: ModelSpec) -> np.ndarray:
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
                                float(np.sqrt(np.mean(r ** 2))), iterations, converged)


def _physical(spec: ModelSpec, names: list[str], values: np.ndarray) -> ModelSpec | None:
    """The model with these values, or None when a value leaves the physical range."""
    trial = with_parameters(spec, names, values)
    for link in trial.links:
        if not (link.mass > 0 and link.stiffness > 0 and link.damping >= 0 and 0 <= link.com <= link.length
                and link.inertia >= 0):
            return None
    return trial


def relative_error(estimate: np.ndarray, actual: np.ndarray) -> float:
    """Thesis (9.43): mean over parameters of |eps_E / eps_A - 1|."""
    return float(np.mean(np.abs(np.asarray(estimate) / np.asarray(actual) - 1.0)))


def plan_experiment(spec: ModelSpec, candidates: list[HarmonicTest], n: int, names: list[str], *,
                    exchange_passes: int = 2) -> list[int]:
    """Choose ``n`` candidate tests maximising Id (D-optimal): greedy, then exchange.

    Candidates need ``theta``, ``omega``, ``axis``, ``base_amplitude`` and ``noise``;
    their ``tip_amplitude`` is ignored. Id is evaluated over ``names``.
    """
    if n > len(candidates):
        raise IdentificationError(f"asked for {n} tests from {len(candidates)} candidates")
    scale = parameter_values(spec, names)
    blocks = []
    for test in candidates:
        rows = propagation_matrix(spec, [test], names)[0] / test.noise[:, None]
        blocks.append(np.concatenate([rows.real, rows.imag], axis=0) * scale[None, :])
    info = np.array([b.T @ b for b in blocks])  # Fisher information per candidate
    p = len(names)
    ridge = 1e-12 * np.trace(info.sum(axis=0)) / p * np.eye(p)  # keeps the first picks finite

    def logdet(indices: list[int]) -> float:
        sign, value = np.linalg.slogdet(info[indices].sum(axis=0) + ridge)
        return value if sign > 0 else -np.inf

    chosen: list[int] = []
    for _ in range(n):
        best = max((i for i in range(len(candidates)) if i not in chosen), key=lambda i: logdet(chosen + [i]))
        chosen.append(best)
    for _ in range(exchange_passes):
        improved = False
        for pos in range(n):
            current = logdet(chosen)
            for i in range(len(candidates)):
                if i in chosen:
                    continue
                trial = chosen.copy()
                trial[pos] = i
                if logdet(trial) > current + 1e-12:
                    chosen, current, improved = trial, logdet(trial), True
        if not improved:
            break
    return chosen


def predicted_relative_errors(spec: ModelSpec, tests: list[HarmonicTest], names: list[str]) -> np.ndarray:
    """Relative standard errors the tests would give each parameter at the nominal model (Fisher information)."""
    P = _stack(tests, propagation_matrix(spec, tests, names)) * parameter_values(spec, names)[None, :]
    info = P.T @ P
    with np.errstate(invalid="ignore"):
        return np.sqrt(np.clip(np.diag(np.linalg.pinv(info, rcond=1e-12)), 0.0, None))


def identifiability_index(spec: ModelSpec, tests: list[HarmonicTest], names: list[str]) -> float:
    """Id (9.37) of a test set over ``names``."""
    return identifiability(spec, tests, names, rank=len(names)).Id


@dataclass(frozen=True)
class GridPlan:
    """An experiment planned over a grid of poses (:func:`plan_on_grid`).

    Attributes
    ----------
    candidates : the tests considered: every pose of the grid at three frequencies (below the first mode,
        between the first and last, above the last).
    chosen : the tests of the plan.
    index : the plan's identifiability index.
    random_indices : the index of random plans of the same size, for comparison.
    grid_step_deg : the grid's step, deg.
    """

    candidates: list
    chosen: list
    index: float
    random_indices: list
    grid_step_deg: float


def plan_on_grid(spec: ModelSpec, names: list[str], n: int, *, step_deg: float = 30.0, draws: int = 20,
                 seed: int = 0) -> GridPlan:
    """Plan ``n`` tests for ``names`` over a joint grid of ``step_deg``, and compare with ``draws`` random plans."""
    grid = np.radians(np.arange(-180, 180, step_deg))
    poses = np.array(np.meshgrid(*[grid] * spec.n_links, indexing="ij")).reshape(spec.n_links, -1).T
    wn = modal_frequencies(build_linear_model(spec, poses))
    candidates = []
    for th, w in zip(poses, wn):
        for omega in (0.6 * w[0], math.sqrt(w[0] * w[-1]), 1.4 * w[-1]):
            candidates.append(HarmonicTest(th, float(omega), "z", 1.0, np.zeros(3, complex), np.full(3, 1e-5)))
    chosen = [candidates[i] for i in plan_experiment(spec, candidates, n, names)]
    rng = np.random.default_rng(seed)
    randoms = [identifiability_index(spec, [candidates[i] for i in rng.choice(len(candidates), n, replace=False)],
                                     names) for _ in range(draws)]
    return GridPlan(candidates, chosen, identifiability_index(spec, chosen, names), randoms, step_deg)
