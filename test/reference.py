"""Independent reference computations for the tests.

Nothing here imports the package's builder, state space or solvers: the
kinematics are written out again as plain forward kinematics and
differentiated numerically, the covariances come from frequency-domain
integrals, closed forms or direct quadrature.
"""

from __future__ import annotations

import numpy as np


def forward_points(lengths, coms, theta, base, mount):
    """Centroids and tip of a planar chain; base = (bx, bz, bth), returns (centroids, tip, angles)."""
    bx, bz, bth = base
    c, s = np.cos(bth), np.sin(bth)
    p = np.array([bx + c * mount[0] - s * mount[1], bz + s * mount[0] + c * mount[1]])
    phi = bth
    cents, angles = [], []
    for l, lc, th in zip(lengths, coms, theta):
        phi = phi + th
        d = np.array([np.cos(phi), np.sin(phi)])
        cents.append(p + lc * d)
        angles.append(phi)
        p = p + l * d
    return np.array(cents), p, np.array(angles)


def numeric_mass_matrix(spec, theta, h=1e-6):
    """Full mass matrix over [bx, bz, bth, q...] from central differences of forward kinematics."""
    lengths = [l.length for l in spec.links]
    coms = [l.com for l in spec.links]
    masses = [l.mass for l in spec.links]
    inert = [l.inertia for l in spec.links]
    mount = spec.body.mount if spec.wheeled else (0.0, 0.0)
    n = len(lengths)
    full = 3 + n

    def pts(x):
        return forward_points(lengths, coms, np.asarray(theta) + x[3:], x[:3], mount)

    Jc = np.zeros((n, 2, full))
    Jw = np.zeros((n, full))
    Jt = np.zeros((2, full))
    for k in range(full):
        e = np.zeros(full)
        e[k] = h
        cp, tp, ap = pts(e)
        cm, tm, am = pts(-e)
        Jc[:, :, k] = (cp - cm) / (2 * h)
        Jw[:, k] = (ap - am) / (2 * h)
        Jt[:, k] = (tp - tm) / (2 * h)
    M = sum(m * Jc[i].T @ Jc[i] + I * np.outer(Jw[i], Jw[i]) for i, (m, I) in enumerate(zip(masses, inert)))
    if spec.wheeled:
        M[0, 0] += spec.body.mass
        M[1, 1] += spec.body.mass
        M[2, 2] += spec.body.pitch_inertia
    return M, Jt


def frequency_domain_covariance(D, C, K, spectrum, inputs, tau=0.0):
    """Covariances of q and qd by integrating H g S g^H H^H over omega (two-sided).

    Composite 16-point Gauss-Legendre over panels that resolve every
    resonance (width set by its damping) and, with a delay tau, the
    oscillation of e^{-i omega tau}; a 1/omega substitution covers the tail.

    Parameters
    ----------
    spectrum : omega array -> S(omega) array, two-sided PSD of the scalar driving process
    inputs : omega array -> (len, n) complex force per unit input
    tau : delay in the inputs (only sets the panel width)
    """
    n = D.shape[0]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(D, K), -np.linalg.solve(D, C)]])
    lam = np.linalg.eigvals(A)
    wn = np.abs(lam)
    xi = np.clip(-lam.real / np.maximum(wn, 1e-300), 1e-4, 1.0)
    wmax = wn.max()
    pts = [np.array([0.0])]
    for w, z in zip(wn, xi):  # fine panels across each resonance peak
        pts.append(w + z * w * np.linspace(-12, 12, 97))
    w_osc = 3000.0 * wmax if tau > 0 else 0.0
    if tau > 0:  # a panel a period of e^{-i omega tau}: 16 Gauss-Legendre points resolve one
        pts.append(np.arange(0.0, w_osc, 2.0 * np.pi / tau))
    pts.append(np.geomspace(wmax / 1e3, 1e4 * wmax, 600))
    edges = np.unique(np.concatenate(pts))
    edges = edges[edges >= 0.0]
    x, wgl = np.polynomial.legendre.leggauss(16)
    a, b = edges[:-1, None], edges[1:, None]
    nodes = (0.5 * (b - a) * x + 0.5 * (a + b)).ravel()
    weights = (0.5 * (b - a) * wgl).ravel()
    # tail: omega = 1 / t, t in (0, 1 / edges[-1]]
    t_end = 1.0 / edges[-1]
    tn = 0.5 * t_end * (x + 1.0)
    nodes = np.concatenate([nodes, 1.0 / tn])
    weights = np.concatenate([weights, 0.5 * t_end * wgl / tn ** 2])

    Hinv = K[None] - nodes[:, None, None] ** 2 * D[None] + 1j * nodes[:, None, None] * C[None]
    xs = np.linalg.solve(Hinv, inputs(nodes)[..., None])[..., 0]  # (m, n)
    R = np.einsum("mi,mj->mij", xs, xs.conj()) * spectrum(nodes)[:, None, None]
    # the two-sided integral pairs omega and -omega: 2 Re over (0, inf)
    Rq = 2.0 * np.einsum("m,mij->ij", weights, R).real
    Rv = 2.0 * np.einsum("m,mij->ij", weights * nodes ** 2, R).real
    return Rq, Rv


def lyapunov_loop(A, Q):
    """Per-pose scipy Bartels-Stewart solves (the straightforward loop)."""
    import scipy.linalg

    return np.array([scipy.linalg.solve_continuous_lyapunov(a, -q) for a, q in zip(A, Q)])
