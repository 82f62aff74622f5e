"""State matrices of a chain model's free coordinates and road heights."""

from __future__ import annotations

import numpy as np

from .compiled import jit as _jit


@_jit
def state_matrices(inputs):
    """State matrix and input columns of y = [q, qd, road] from :class:`~.records.StateInputs` (P systems, s road
    corners, w inputs through the mass matrix).

    Returns
    -------
    A : (P, N, N); B : (P, N, s + w); accel : (P, N).
    """
    D, K, C = inputs.mass, inputs.stiffness, inputs.damping
    road_k, road_c, decay = inputs.road_stiffness, inputs.road_damping, inputs.decay
    mech_inputs, fwd_input = inputs.mechanical_inputs, inputs.forward_accel_input
    P, f, _ = D.shape
    s = road_k.shape[0]
    w = mech_inputs.shape[2]
    N = 2 * f + s
    A = np.zeros((P, N, N))
    B = np.zeros((P, N, s + w))
    accel = np.zeros((P, N))
    rhs = np.empty((f, 2 * f + 2 * s + w + 1))
    for p in range(P):
        # one solve for every column that D^-1 multiplies
        for a in range(f):
            for b in range(f):
                rhs[a, b] = K[a, b]
                rhs[a, f + b] = C[a, b]
            for k in range(s):
                rhs[a, 2 * f + k] = road_k[k, a] - decay * road_c[k, a]
                rhs[a, 2 * f + s + k] = road_c[k, a]
            for k in range(w):
                rhs[a, 2 * f + 2 * s + k] = mech_inputs[p, a, k]
            rhs[a, 2 * f + 2 * s + w] = fwd_input[p, a]
        X = np.linalg.solve(D[p], rhs)
        for a in range(f):
            A[p, a, f + a] = 1.0
            for b in range(f):
                A[p, f + a, b] = -X[a, b]
                A[p, f + a, f + b] = -X[a, f + b]
            for k in range(s):
                A[p, f + a, 2 * f + k] = X[a, 2 * f + k]
                B[p, f + a, k] = X[a, 2 * f + s + k]
            for k in range(w):
                B[p, f + a, s + k] = X[a, 2 * f + 2 * s + k]
            accel[p, f + a] = X[a, 2 * f + 2 * s + w]
        for k in range(s):
            A[p, 2 * f + k, 2 * f + k] = -decay
            B[p, 2 * f + k, k] = 1.0
    return A, B, accel
