"""Convex relaxation of pose selection and its certified bounds (Joshi & Boyd 2009).

Selecting M of N candidates with information blocks ``A_i = U_iᵀU_i`` relaxes to

    maximize  ln det X(z),  X(z) = Σ z_i A_i,   subject to  Σ z_i = M, 0 ≤ z_i ≤ 1,
    z_i = 1 for the required candidates,

whose optimum is an upper bound on ln det X_S of every exact selection S (the z of S is
feasible). Modules, one idea each:

* :mod:`~core.relaxation.certificates`: bound (1) and the E/A bounds from any weight matrix;
* :mod:`~core.relaxation.first_order`: spectral projected gradient (any N, D);
* :mod:`~core.relaxation.conic`: cvxpy + Clarabel (small N, D/E/A) and its status table;
* :mod:`~core.relaxation.scaling`: equilibration and whitening (logdet shifts);
* :mod:`~core.relaxation.api`: :func:`relaxation` (solver choice by :data:`CONIC_MAX_N`,
  fallback), :func:`round_largest`.

Everything here works on blocks U (N, r, L); :mod:`core.selection` supplies them.
"""

from core.relaxation.api import FALLBACK_WARNING, relaxation, round_largest
from core.relaxation.certificates import a_bound, block_traces, d_bound, e_bound, top_sum
from core.relaxation.conic import (
    CLARABEL_OPTIONS,
    STATUS_MAP,
    ConicSolve,
    relax_conic,
    solve_conic,
)
from core.relaxation.first_order import (
    FIRST_ORDER_GAP,
    MAX_ITERATIONS,
    project_capped_simplex,
    relax_d_first_order,
)
from core.relaxation.result import (
    CONIC_MAX_N,
    RELAXATION_METHODS,
    RelaxationError,
    RelaxationResult,
)
from core.relaxation.scaling import equilibrate, whiten, whiten_with_factor

__all__ = [
    "CLARABEL_OPTIONS",
    "CONIC_MAX_N",
    "FALLBACK_WARNING",
    "FIRST_ORDER_GAP",
    "MAX_ITERATIONS",
    "RELAXATION_METHODS",
    "STATUS_MAP",
    "ConicSolve",
    "RelaxationError",
    "RelaxationResult",
    "a_bound",
    "block_traces",
    "d_bound",
    "e_bound",
    "equilibrate",
    "project_capped_simplex",
    "relax_conic",
    "relax_d_first_order",
    "relaxation",
    "round_largest",
    "solve_conic",
    "top_sum",
    "whiten",
    "whiten_with_factor",
]
