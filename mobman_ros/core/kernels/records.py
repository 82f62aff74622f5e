"""The records the compiled kernels take and return: arrays grouped by what they are, one layout each.

NamedTuples, which numba takes, builds and returns as they are; each field named once here, for the kernels and
their callers alike.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ChainTerms(NamedTuple):
    """The pose-free inputs of a chain model's linearisation (core.dynamics.spatial builds them once per model)."""

    origins: np.ndarray  # (n, 4, 4) each joint's frame in its parent's at zero position
    axes: np.ndarray  # (n, 3) joint axes
    tip_transform: np.ndarray  # (4, 4) the tip in the last joint's frame
    carrier: np.ndarray  # (b,) int: the joint each body rides on
    transforms: np.ndarray  # (b, 4, 4) each body's centroid frame in its joint's
    masses: np.ndarray  # (b,) kg
    inertias: np.ndarray  # (b, 3, 3) centroidal, kg m^2
    twist_map: np.ndarray  # (6 + n, 6 + n) body CG twist and joints -> root twist and joints (a shaken base: I)
    body_inertia: np.ndarray  # (6, 6) the vehicle body's own over its CG twist (a shaken base: 0)
    mount_rotation: np.ndarray  # (6, 6) the mount's rotation on [linear; angular] rows
    mount: np.ndarray  # (4, 4) the chain root in the body frame
    free: np.ndarray  # (f,) int: columns of the free coordinates among [base twist (6), joints (n)]
    n_body: int  # how many of them are the body's
    stiffness: np.ndarray  # (f, f)
    damping: np.ndarray  # (f, f)


class Linearized(NamedTuple):
    """A batch of P poses' linear model (kernels.chain.spatial_linearize)."""

    mass: np.ndarray  # (P, f, f), exactly symmetric
    mechanical_matrix: np.ndarray  # (P, 2f, 2f) [[0, I], -D^-1 [K, C]] of [q, qd] (zeros unless status is 0)
    forward_accel_input: np.ndarray  # (P, f)
    base_accel_inputs: np.ndarray  # (P, f, 6)
    tip_jacobian: np.ndarray  # (P, 6, f) tip [displacement; rotation] per free coordinate
    tip_jacobian_body: np.ndarray  # (P, 6, f) the same without the body's columns
    tip_pose: np.ndarray  # (P, 4, 4)
    points: np.ndarray  # (P, n + 1, 3) joint origins and the tip
    status: int  # 0, LINEARIZE_NOT_FINITE or LINEARIZE_SINGULAR


class StateInputs(NamedTuple):
    """What the state matrices of y = [q, qd, road heights] are built from (kernels.statespace.state_matrices)."""

    mass: np.ndarray  # (P, f, f)
    stiffness: np.ndarray  # (f, f)
    damping: np.ndarray  # (f, f)
    road_stiffness: np.ndarray  # (c, f) k_i e_i per corner (c = 0 without road)
    road_damping: np.ndarray  # (c, f)
    decay: float  # alpha |v|, 1/s: the road heights' decay
    mechanical_inputs: np.ndarray  # (P, f, w) inputs acting through D^-1 (a shaken base's six; w = 0 on wheels)
    forward_accel_input: np.ndarray  # (P, f)


class Modes(NamedTuple):
    """Eigenvalues and right and left eigenvectors of a batch of state matrices, A = V diag(lam) W."""

    lam: np.ndarray  # (P, N) complex
    V: np.ndarray  # (P, N, N) complex
    W: np.ndarray  # (P, N, N) complex


class RefineSettings(NamedTuple):
    """How modes are refined from a nearby matrix's (core.dynamics.modes)."""

    cond_limit: float  # the eigenvectors' condition number above which modes are not used
    tolerance: float  # the coupling left at convergence
    max_steps: int


class SpeedState(NamedTuple):
    """One pose's state at one speed in one compiled pass (kernels.modal.state_at_speed)."""

    A: np.ndarray  # (N, N)
    B: np.ndarray  # (N, s + w) noise inputs
    accel: np.ndarray  # (N,) forward-acceleration input
    mechanical: Modes  # of the mechanical block (n,), refined or the seed's (one pose: unbatched arrays)
    converged: bool  # the refinement converged (else the rest is not computed)
    modes: Modes  # of the whole state (N,)
    usable: bool  # their eigenvectors well enough conditioned
    felt_rate: float  # 1/s, how fast the mechanical modes the tip feels turn


class PoseAtSpeed(NamedTuple):
    """One pose's linearisation and its state at a speed in one compiled pass (kernels.modal.pose_at_speed)."""

    linearized: Linearized
    state: SpeedState  # not computed where linearized.status is not 0


class RoadNoise(NamedTuple):
    """The corners' road innovations as one step's noise sees them (core.dynamics.spatial.delayed_road_intensity)."""

    B: np.ndarray  # (N, c) their input columns
    intensity: float  # q = 2 alpha sigma^2 |v|, m^2/s
    side_by_side: np.ndarray  # (c, c) 1/2 rho_ij where corners i and j stand side by side
    responses: np.ndarray  # (N, C) the state's response to each delay column's corner innovation
    weights: np.ndarray  # (C, c) each delay column's weight in corner j's correlation


class DelayTerms(NamedTuple):
    """A direction of travel's delay columns (core.dynamics.spatial.DelayColumns' arrays)."""

    corner: np.ndarray  # (C,) int: the leading corner of each column
    distance: np.ndarray  # (C,) m it leads by
    weights: np.ndarray  # (C, c)


class Projections(NamedTuple):
    """A batch of state covariances' joint blocks and their tip projections (kernels.lyapunov.project_state)."""

    joints: np.ndarray  # (P, f, f) Rqq
    joint_rates: np.ndarray  # (P, f, f) Rvv
    pose: np.ndarray  # (P, 6, 6) J Rqq J^T
    twist: np.ndarray  # (P, 6, 6) J Rvv J^T
    pose_body: np.ndarray  # (P, 6, 6) Jb Rqq Jb^T
    twist_body: np.ndarray  # (P, 6, 6) Jb Rvv Jb^T
