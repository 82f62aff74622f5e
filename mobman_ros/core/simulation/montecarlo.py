"""Monte Carlo sample paths of the linearised chain model, with a discretisation of their own.

Used to check the analytic covariances independently (sample paths, not
moment equations) and to make recordings with ground-truth tip motion. For
any chain model: planar or URDF, on a shaken base or on one to four wheels.
Nothing here shares code with the propagator but the linearisation's
matrices (D, C, K and the input vectors, checked against pinocchio): the
state matrices are assembled from the second-order equations here, and the
exponentials are scipy's.

* White base excitation: x_{k+1} = Phi x_k + g_k, g_k ~ N(0, Qd), Phi and
  Qd from scipy.linalg.expm of Van Loan's block (optionally scaled by a
  modulation envelope at the step midpoint, an approximation of the
  envelope only).
* Road excitation: each track's profile is drawn in space (the exponential
  model's exact AR(1) from point to point): the stretch the wheels stand on
  at the start on a 1 mm grid, then at every position the front wheels
  reach; the rear wheels drive over the same road (MODEL.md 5.3),
  interpolated between the drawn points. Two tracks (a full car) are two
  independent profiles mixed as left = w1, right = rho w1 + sqrt(1 - rho^2)
  w2, which is MODEL.md section 8's separable correlation
  R_LR(dx) = rho R(dx). The equations of motion are integrated by RK4 in
  the momentum form p = D qd - F_v^T r (F_v the dampers' input vectors),
  which needs the road heights only, never their rough derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import scipy.linalg

from ..dynamics.excitation import modulation_envelope
from ..dynamics.spatial import build_spatial_model
from ..errors import ModelSpecError
from ..kernels.compiled import jit
from ..model.robot import as_chain

#: m, the grid of the road the wheels stand on at the start
ROAD_GRID = 1e-3
#: the RK4 step times the fastest rate of the model (its highest natural frequency, or damping over mass):
#: RK4's error per step is then ~1e-5 of the state
RK4_RESOLUTION = 0.2
#: realisations integrated at a time (bounds the memory of the road window)
BATCH = 5000
#: road heights computed at once, for the sub-steps integrated in one compiled call (about 16 MB)
CHUNK_VALUES = 1 << 21


@dataclass(frozen=True)
class DriveSchedule:
    """Piecewise-constant forward motion: step k lasts ``dt[k]`` s at ``speed[k]`` m/s."""

    dt: np.ndarray
    speed: np.ndarray

    @property
    def time(self) -> np.ndarray:
        """(K + 1,) times of the step boundaries, s."""
        return np.concatenate([[0.0], np.cumsum(self.dt)])


def cell_schedule_constant_accel(accel: float, dx: float, n_cells: int) -> DriveSchedule:
    """Start from rest at constant acceleration; step k crosses road cell k.

    The speed of a step is its mean speed dx / dt_k, so every step covers exactly one cell.
    """
    s = dx * np.arange(n_cells + 1)
    t = np.sqrt(2.0 * s / accel)
    dt = np.diff(t)
    return DriveSchedule(dt, dx / dt)


def cell_schedule_constant_speed(speed: float, dx: float, n_cells: int) -> DriveSchedule:
    """Constant speed; step k crosses road cell k."""
    return DriveSchedule(np.full(n_cells, dx / speed), np.full(n_cells, float(speed)))


def _psd_factor(S: np.ndarray) -> np.ndarray:
    """F with F F^T = S for a symmetric PSD S (eigen route: S may be singular)."""
    S = 0.5 * (S + S.T)
    w, V = np.linalg.eigh(S)
    return V * np.sqrt(np.clip(w, 0.0, None))


def simulate_white_base(spec, theta, dt: float, n_steps: int, n_samples: int, rng: np.random.Generator, *,
                        steady_start: np.ndarray | None = None) -> np.ndarray:
    """Sample paths of a shaken base's model under white base acceleration (its six intensities).

    Returns
    -------
    states : (n_steps + 1, n_samples, 2f) sampled [q, qd] at t = k dt.
    """
    spec = as_chain(spec)
    if spec.wheeled:
        raise ModelSpecError("model", "simulate_white_base needs the model of a shaken base (nonwheeled)")
    model = build_spatial_model(spec, theta)
    D, C, K = model.mass, model.damping, model.stiffness
    f = D.shape[0]
    Dinv = np.linalg.inv(D)
    A = np.block([[np.zeros((f, f)), np.eye(f)], [-Dinv @ K, -Dinv @ C]])
    B = np.vstack([np.zeros((f, 6)), Dinv @ model.base_accel_inputs])
    Q = B @ np.diag(spec.intensities) @ B.T
    N = 2 * f
    E = scipy.linalg.expm(np.block([[-A, Q], [np.zeros((N, N)), A.T]]) * dt)  # Van Loan
    Phi = E[N:, N:].T
    chol = _psd_factor(Phi @ E[:N, N:])
    out = np.empty((n_steps + 1, n_samples, N))
    x = (np.zeros((n_samples, N)) if steady_start is None
         else rng.standard_normal((n_samples, N)) @ _psd_factor(steady_start).T)
    out[0] = x
    mod = spec.modulation
    for k in range(n_steps):
        noise = rng.standard_normal((n_samples, N)) @ chol.T
        if mod is not None:  # envelope at the step midpoint (approximation)
            noise *= float(modulation_envelope(mod, (k + 0.5) * dt))
        x = x @ Phi.T + noise
        out[k + 1] = x
    return out


class _RoadWindow:
    """One track's profile, drawn exactly where the wheels go, ahead of the front one; dropped behind the rear.

    The exponential road is an Ornstein-Uhlenbeck process in space: from one point to the next, dx ahead,
    h' = e^{-alpha dx} h + sqrt(variance (1 - e^{-2 alpha dx})) xi, exact for any dx. The stretch the wheels
    stand on at the start is drawn on a grid of ROAD_GRID; beyond it a point is drawn at every new position a
    wheel reaches; positions between drawn points are interpolated.
    """

    def __init__(self, variance: float, alpha: float, start: float, stop: float, n: int,
                 rng: np.random.Generator) -> None:
        self.variance, self.alpha = variance, alpha
        grid = np.linspace(start, stop, max(2, int(math.ceil((stop - start) / ROAD_GRID)) + 1))
        self.pos = np.empty(max(4096, 2 * grid.size))
        self.rows = np.empty((self.pos.size, n))
        self.count = 0
        self._append(grid[:1], rng.standard_normal((1, n)) * math.sqrt(variance))
        self.extend(grid[1:], rng.standard_normal((grid.size - 1, n)))

    def _append(self, pos: np.ndarray, rows: np.ndarray) -> None:
        end = self.count + pos.size
        if end > self.pos.size:  # grow by doubling: appending points a step must not copy the window each time
            size = max(2 * self.pos.size, end)
            self.pos = np.concatenate([self.pos[:self.count], np.empty(size - self.count)])
            self.rows = np.concatenate([self.rows[:self.count], np.empty((size - self.count, self.rows.shape[1]))])
        self.pos[self.count:end] = pos
        self.rows[self.count:end] = rows
        self.count = end

    def extend(self, ahead: np.ndarray, xi: np.ndarray) -> None:
        """Draw the profile at increasing positions beyond the last one drawn, from their standard normals xi."""
        new = np.empty((ahead.size, self.rows.shape[1]))
        _ou_points(self.rows[self.count - 1], self.pos[self.count - 1], ahead, xi, self.alpha, self.variance, new)
        self._append(ahead, new)

    def reached(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The points that (calls, k) ``queries``, made call by call, reach beyond the profile drawn: each call's
        beyond the farthest of the calls before it, sorted, without repeats (two wheels side by side); and how
        many each call brings."""
        before = np.maximum.accumulate(np.concatenate([[self.pos[self.count - 1]], queries.max(axis=1)[:-1]]))
        ahead = np.sort(np.where(queries > before[:, None], queries, np.inf), axis=1)
        new = np.isfinite(ahead)
        new[:, 1:] &= ahead[:, 1:] != ahead[:, :-1]
        return ahead[new], new.sum(axis=1)

    def heights(self, queries: np.ndarray) -> np.ndarray:
        """(*queries.shape, n) heights under positions the profile already covers."""
        flat = queries.ravel()
        pos = self.pos[:self.count]
        j = np.minimum(np.maximum(np.searchsorted(pos, flat, side="right") - 1, 0), self.count - 2)
        w = ((flat - pos[j]) / (pos[j + 1] - pos[j]))[:, None]
        return ((1.0 - w) * self.rows[j] + w * self.rows[j + 1]).reshape(*queries.shape, -1)

    def drop_before(self, position: float) -> None:
        """Forget the road behind ``position`` (no wheel comes back there)."""
        keep = int(np.searchsorted(self.pos[:self.count], position)) - 2
        if keep > 2048:  # in blocks: moving the window on every step would cost more than the rest
            self.pos[:self.count - keep] = self.pos[keep:self.count]
            self.rows[:self.count - keep] = self.rows[keep:self.count]
            self.count -= keep


class _Road:
    """The road under every corner: one track, or two correlated ones (left = w1, right = rho w1 + s w2)."""

    def __init__(self, vehicle, start: float, stop: float, n: int, rng: np.random.Generator) -> None:
        road = vehicle.road
        self.rng = rng
        self.x = np.array([c.x for c in vehicle.corners])
        self.track = np.array([c.track for c in vehicle.corners])
        self.rho = vehicle.track_correlation
        two = bool(self.track.any())
        self.windows = [_RoadWindow(road.variance, road.alpha, start, stop, n, rng)]
        if two and self.rho < 1.0:
            self.windows.append(_RoadWindow(road.variance, road.alpha, start, stop, n, rng))

    def heights(self, distances: np.ndarray) -> np.ndarray:
        """(m, corners, n) heights under the corners when the CG has travelled each of ``distances`` (m,), the road
        ahead drawn as if each distance were reached in turn (the tracks' points alternating call by call)."""
        queries = distances[:, None] + self.x
        points, counts = self.windows[0].reached(queries)  # (both tracks have reached the same points)
        if points.size:
            n = self.windows[0].rows.shape[1]
            xi = self.rng.standard_normal((len(self.windows) * points.size, n))
            if len(self.windows) == 1:
                self.windows[0].extend(points, xi)
            else:
                call = np.repeat(np.arange(counts.size), counts)
                first = np.arange(points.size) + (np.cumsum(counts) - counts)[call]
                self.windows[0].extend(points, xi[first])
                self.windows[1].extend(points, xi[first + counts[call]])
        first = self.windows[0].heights(queries)
        if len(self.windows) == 1:
            return first
        second = self.windows[1].heights(queries)
        right = self.rho * first + math.sqrt(1.0 - self.rho ** 2) * second
        return np.where((self.track == 1)[:, None], right, first)

    def drop_before(self, distance: float) -> None:
        for window in self.windows:
            window.drop_before(distance + self.x.min())


@jit
def _ou_points(h, last, ahead, xi, alpha, variance, out):
    """The exponential road's exact AR(1) from (last, h) through the positions ahead, into out."""
    previous = h
    for k in range(ahead.size):
        decay = math.exp(-alpha * (ahead[k] - last))
        spread = math.sqrt(variance * (1.0 - decay * decay))
        for s in range(h.size):
            out[k, s] = decay * previous[s] + spread * xi[k, s]
        previous, last = out[k], ahead[k]


class _RoadDynamics(NamedTuple):
    """The momentum form's matrices, C-contiguous: D^-1, C and K (f, f), the springs' and dampers' road inputs F_d,
    F_v (f, corners)."""

    Dinv: np.ndarray
    C: np.ndarray
    K: np.ndarray
    Fd: np.ndarray
    Fv: np.ndarray


@jit
def _momentum_rate(q, p, r, m, qd, pd):
    """(dq/dt, dp/dt) of the momentum form, p = D qd - F_v^T r, over road heights r, into qd and pd; every array
    (coordinates, realisations), ``m`` a :class:`_RoadDynamics`. Plain loops, the realisations innermost
    (contiguous, vectorised): the matrices are a few coordinates square, and numba compiles loops in a fraction of
    array expressions' time."""
    Dinv, C, K, Fd, Fv = m
    f, n = q.shape
    c = r.shape[0]
    for i in range(f):
        for s in range(n):
            pd[i, s], qd[i, s] = p[i, s], 0.0  # (pd: p + F_v r, for now)
        for k in range(c):
            w = Fv[i, k]
            for s in range(n):
                pd[i, s] += w * r[k, s]
    for i in range(f):
        for k in range(f):
            w = Dinv[i, k]
            for s in range(n):
                qd[i, s] += w * pd[k, s]
    for i in range(f):  # (p + F_v r is read no more)
        for s in range(n):
            pd[i, s] = 0.0
        for k in range(f):
            wc, wk = C[i, k], K[i, k]
            for s in range(n):
                pd[i, s] -= wc * qd[k, s] + wk * q[k, s]
        for k in range(c):
            w = Fd[i, k]
            for s in range(n):
                pd[i, s] += w * r[k, s]


@jit
def _rk4_road(q, p, r, R, h, m, record_row, out):
    """RK4 through the sub-steps h from (q, p) over road r, each (coordinates, realisations), ``m`` a
    :class:`_RoadDynamics`; R[2i], R[2i + 1] the road under the corners at sub-step i's middle and end. The state
    [q, qd, r] after sub-step i into out[record_row[i]] where that is >= 0. Returns the last (q, p, r)."""
    f, n = q.shape
    q, p = q.copy(), p.copy()
    stage_q, stage_p = np.empty((f, n)), np.empty((f, n))
    kq, kp = np.empty((4, f, n)), np.empty((4, f, n))
    for i in range(h.size):
        hi = h[i]
        _momentum_rate(q, p, r, m, kq[0], kp[0])
        for stage in range(3):  # the midpoint twice, then the end
            weight = hi if stage == 2 else 0.5 * hi
            for a in range(f):
                for s in range(n):
                    stage_q[a, s] = q[a, s] + weight * kq[stage, a, s]
                    stage_p[a, s] = p[a, s] + weight * kp[stage, a, s]
            _momentum_rate(stage_q, stage_p, R[2 * i + stage // 2], m, kq[stage + 1], kp[stage + 1])
        for a in range(f):
            for s in range(n):
                q[a, s] += hi / 6.0 * (kq[0, a, s] + 2.0 * kq[1, a, s] + 2.0 * kq[2, a, s] + kq[3, a, s])
                p[a, s] += hi / 6.0 * (kp[0, a, s] + 2.0 * kp[1, a, s] + 2.0 * kp[2, a, s] + kp[3, a, s])
        r = R[2 * i + 1]
        if record_row[i] >= 0:
            row = out[record_row[i]]
            _momentum_rate(q, p, r, m, stage_q, stage_p)  # (its qd: Dinv (p + F_v r))
            for s in range(n):
                for a in range(f):
                    row[s, a], row[s, f + a] = q[a, s], stage_q[a, s]
                for k in range(r.shape[0]):
                    row[s, 2 * f + k] = r[k, s]
    return q, p, r


def simulate_road_drive(spec, theta, schedule: DriveSchedule, n_samples: int, rng: np.random.Generator, *,
                        record_every: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Sample paths of a wheeled chain model driving from rest over a simulated road.

    Parameters
    ----------
    spec
        Quarter, half or full car (any chain model with a vehicle).
    theta
        Joint positions, rad (held fixed).
    schedule
        Piecewise-constant forward motion (standstill and reversing included).
    n_samples
        Number of independent realisations.
    record_every
        Keep every k-th step boundary.

    Returns
    -------
    times : (R,) s
    states : (R, n_samples, N) sampled [q, qd, road heights under the corners]; the deterministic mean of the
        forward acceleration is not included.
    """
    spec = as_chain(spec)
    if not spec.wheeled:
        raise ModelSpecError("model", "simulate_road_drive needs a wheeled model")
    model = build_spatial_model(spec, theta)
    dts = np.asarray(schedule.dt, dtype=float)
    speeds = np.asarray(schedule.speed, dtype=float)
    record = [k for k in range(dts.size) if (k + 1) % record_every == 0]
    times = np.concatenate([[0.0], schedule.time[1:][record]])
    parts = []
    for start in range(0, n_samples, BATCH):
        parts.append(_road_batch(spec, model, dts, speeds, min(BATCH, n_samples - start), rng, record))
    return times, np.concatenate(parts, axis=1)


def _road_batch(spec, model, dts: np.ndarray, speeds: np.ndarray, n: int, rng: np.random.Generator,
                record: list[int]) -> np.ndarray:
    """(R, n, N) recorded states of n realisations (see :func:`simulate_road_drive`)."""
    D, C, K = (np.ascontiguousarray(m) for m in (model.mass, model.damping, model.stiffness))
    Dinv = np.linalg.inv(D)
    Fd, Fv = (np.ascontiguousarray(m.T) for m in (model.road_stiffness_inputs, model.road_damping_inputs))
    x = np.array([c.x for c in spec.vehicle.corners])
    travelled = np.concatenate([[0.0], np.cumsum(speeds * dts)])
    forward_only = bool((speeds >= 0.0).all())  # else the road behind is kept: the wheels come back over it
    road = _Road(spec.vehicle, float(x.min() + travelled.min() - 2 * ROAD_GRID), float(x.max()), n, rng)
    fastest = max(math.sqrt(max(np.linalg.eigvals(Dinv @ K).real.max(), 0.0)), np.linalg.eigvals(Dinv @ C).real.max())
    n_sub = np.maximum(1, np.ceil(dts / (RK4_RESOLUTION / fastest) - 1e-9)).astype(np.int64)
    h, v = np.repeat(dts / n_sub, n_sub), np.repeat(speeds, n_sub)  # the sub-steps
    start = np.concatenate([[0.0], np.cumsum(v * h)])  # the distance travelled when each begins
    record_row = np.full(h.size, -1, dtype=np.int64)
    record_row[(np.cumsum(n_sub) - 1)[np.asarray(record, dtype=np.int64)]] = np.arange(1, len(record) + 1)

    r = road.heights(np.zeros(1))[0]  # (corners, n) under the corners at the start
    q = np.linalg.solve(K, Fd @ r)  # resting on the springs, nothing moving
    p = -Fv @ r
    out = np.empty((len(record) + 1, n, D.shape[0] * 2 + r.shape[0]))
    out[0] = np.vstack([q, Dinv @ (p + Fv @ r), r]).T
    dynamics = _RoadDynamics(Dinv, C, K, Fd, Fv)
    q = np.ascontiguousarray(q)
    chunk = max(1, CHUNK_VALUES // (2 * r.size))
    for a in range(0, h.size, chunk):
        b = min(h.size, a + chunk)
        distances = np.empty(2 * (b - a))  # each sub-step's middle and end, in turn
        distances[0::2] = start[a:b] + 0.5 * v[a:b] * h[a:b]
        distances[1::2] = start[a:b] + v[a:b] * h[a:b]
        q, p, r = _rk4_road(q, p, r, road.heights(distances), h[a:b], dynamics, record_row[a:b], out)
        if forward_only:
            road.drop_before(start[b])
    return out
