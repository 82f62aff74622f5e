"""Compiled inner loops (numba): one code path for one pose and for a sweep.

Each kernel loops over a leading batch axis, so the single-pose update of a
node and a sweep over 100,000 poses run the same code. With many small
matrices (7 x 7 here) numpy spends its time in per-call overhead; compiled
loops do not. Kernels release the GIL, so sweep
threads run on all cores. ``cache=True`` keeps the compiled code next to the
source (or in numba's user cache when that is read-only), so only the first
run on a machine pays the compile time.

The kernels take and return plain float64 arrays and know nothing of model
specs; the modules that call them own shapes, names and error messages.
"""

from .chain import LINEARIZE_NOT_FINITE, LINEARIZE_SINGULAR, spatial_chain, spatial_linearize
from .expm import expm, expm_batched, van_loan
from .lyapunov import direct_stationary, lyapunov, project_covariance, project_state
from .modal import (delayed_intensity, fastest_felt_rate, inverse_modes, modal_discretize, modal_lyapunov,
                    modal_noise, modal_response, modal_road_noise, modal_road_step, modal_transition, pose_at_speed,
                    refined_modes, road_modes, slowest_decay, state_at_speed, steady_road_state)
from .moments import (TIP_MOMENTS_SIZE, chain_apply, principal_2x2, principal_3x3, product, propagate, semidefinite_to,
                      tip_moments)
from .statespace import state_matrices

__all__ = ["LINEARIZE_NOT_FINITE", "LINEARIZE_SINGULAR", "TIP_MOMENTS_SIZE", "chain_apply", "direct_stationary",
           "delayed_intensity", "expm", "expm_batched", "fastest_felt_rate", "inverse_modes", "lyapunov",
           "modal_discretize", "modal_lyapunov", "modal_noise", "modal_response", "modal_road_noise", "modal_road_step",
           "modal_transition", "pose_at_speed", "principal_2x2", "principal_3x3",
           "product", "project_covariance", "project_state", "propagate", "refined_modes", "road_modes",
           "semidefinite_to", "slowest_decay", "spatial_chain", "spatial_linearize", "state_at_speed", "state_matrices",
           "steady_road_state", "tip_moments", "van_loan"]
