"""Pose selection: choose M of N candidates that maximize observability (issue 3).

Modules, one idea each:

* :mod:`~core.selection.api`: :func:`select_blocks` over arbitrary information blocks U
  (N, rows, L), :class:`SelectionResult`;
* :mod:`~core.selection.poses`: :func:`select_poses`, the thin wrapper for a robot's poses;
* :mod:`~core.selection.criteria`: the D/E/A criterion objects;
* :mod:`~core.selection.d_kernels`: the fast incremental D state, greedy and exchange;
* :mod:`~core.selection.search`: greedy, exchange, the restarts of ``auto``;
* :mod:`~core.selection.bounds`: the relaxation certificate (:class:`Bound`);
* :mod:`~core.selection.budget`: the time limit; :mod:`~core.selection.linalg`: small kernels.

The BLAS thread count is the process's (set once by the worker set-up,
:func:`core.blas.limit_blas_threads`), not changed per call.
"""

from core.errors import SelectionError
from core.selection.api import (
    DEFAULT_SEED,
    SelectionResult,
    check_count,
    check_required,
    select_blocks,
    work_blocks,
)
from core.selection.bounds import Bound
from core.selection.budget import MAX_SWAPS, Clock
from core.selection.criteria import (
    CRITERION_CLASSES,
    REGULARIZATION,
    _ACriterion,
    _DCriterion,
    _ECriterion,
)
from core.selection.d_kernels import (
    SHORTLIST,
    _cholesky_cm,
    _DState,
    _logdet_sym,
    _Outs,
    _pair_gains_d,
    _stable_top,
)
from core.selection.linalg import gram, inv_spd, logdet_batch, logdet_spd, quad_diag
from core.selection.poses import PoseBlocks, pose_blocks, select_poses
from core.selection.search import DEFAULT_RESTARTS, DEFAULT_RESTARTS_EA, POOL_EXTRA
from core.vocabulary import CRITERIA, METHODS, STATUSES

__all__ = [
    "CRITERIA",
    "CRITERION_CLASSES",
    "DEFAULT_RESTARTS",
    "DEFAULT_RESTARTS_EA",
    "DEFAULT_SEED",
    "MAX_SWAPS",
    "METHODS",
    "POOL_EXTRA",
    "REGULARIZATION",
    "SHORTLIST",
    "STATUSES",
    "Bound",
    "Clock",
    "PoseBlocks",
    "SelectionError",
    "SelectionResult",
    "_ACriterion",
    "_DCriterion",
    "_DState",
    "_ECriterion",
    "_Outs",
    "_cholesky_cm",
    "_logdet_sym",
    "_pair_gains_d",
    "_stable_top",
    "check_count",
    "check_required",
    "gram",
    "inv_spd",
    "logdet_batch",
    "logdet_spd",
    "pose_blocks",
    "quad_diag",
    "select_blocks",
    "select_poses",
    "work_blocks",
]
