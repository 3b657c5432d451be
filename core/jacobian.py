"""Error-propagation blocks: the seed's equation (4), stacked over poses as equations (5)–(6).

For one pose, ``dp ≈ e(x_N, θ) · ε`` (eq. 4) maps small parameter errors ε (mm, rad) to the
6-row pose error (dx, dy, dz in mm; δφ in rad, base frame, ``R_meas ≈ (I + [δφ]×) R_model``).
Each column comes from the element's axis ``u`` and origin ``o`` in the base frame (one chain
walk, :func:`core.kinematics.walk_chain`):

* translation along ``u``: ``dp = u``, ``δφ = 0``;
* rotation about ``u``: ``dp = u × (p − o)``, ``δφ = u``.

Stacking the rows each pose's measurement kind measures gives ``y = E · ε`` (eqs. 5–6).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from core.blas import single_threaded_blas
from core.chain import Chain, compile_chain
from core.kinematics import ChainWalk, walk_chain
from core.measurements import Noise, check_kinds, row_layout
from core.robot import RobotModel


@dataclass(frozen=True)
class ErrorPropagation:
    """The stacked error-propagation matrix E and its row map.

    Attributes
    ----------
    E : array, shape (m, L); rows per mm (position) or per rad (orientation) of measurement,
        columns per mm or per rad of parameter; whitened (dimensionless) when ``noise`` was given.
    parameters : the L parameter names, in column order.
    row_pose : array (m,), the pose each row belongs to.
    row_component : array (m,), 0–2 for x, y, z position rows, 3–5 for δφ rows.
    kinds : array (N,), each pose's measurement kind.
    tcp_mm : array (N, 3), the model's TCP positions.
    noise : the noise that whitened E, or None.
    """

    E: np.ndarray
    parameters: tuple[str, ...]
    row_pose: np.ndarray
    row_component: np.ndarray
    kinds: np.ndarray
    tcp_mm: np.ndarray
    noise: Noise | None

    @property
    def n_poses(self) -> int:
        """Number of poses N (the M of the seed's O1 when these are the measured poses)."""
        return int(self.kinds.shape[0])


def _cross_matrix(v: np.ndarray) -> np.ndarray:
    """[v]×, shape (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _product_into(out: np.ndarray, targets: list[int], g: np.ndarray, p: np.ndarray) -> None:
    """``out[targets] = g @ p``, straight into ``out`` when the targets are consecutive."""
    t0 = targets[0]
    if targets == list(range(t0, t0 + len(targets))):
        np.matmul(g, p, out=out[t0 : t0 + len(targets)].reshape(len(targets), -1))
    else:
        out[targets] = (g @ p).reshape((len(targets),) + out.shape[1:])


def _columns(
    chain: Chain, walk: ChainWalk, elements: np.ndarray, orientation: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Columns of the recorded elements, as (L, 3, N) position and orientation blocks.

    In a station's frame (axes R, origin o) an element has constant local axis c and origin d;
    with w = Rᵀ(p − o) the TCP in that frame, its position column is R·(c × (w − d)) for a
    rotation and R·c for a translation, and its δφ column R·c for a rotation. Both are linear in
    (w, 1), so one product G (K, 12) @ P (12, 3N), P = axis_a ⊗ (w, 1)_b, gives every column of
    the station at once.
    """
    n = walk.origin.shape[1]
    slot = {int(e): i for i, e in enumerate(elements)}
    j_pos = np.empty((len(elements), 3, n))
    j_ori = np.zeros((len(elements), 3, n)) if orientation else None
    for station in walk.stations:
        rows = [i for i, e in enumerate(station.elements) if int(e) in slot]
        if not rows:
            continue
        axes = station.axes
        w = (axes * (walk.origin - station.origin)[None]).sum(axis=1)  # (3, N)
        p_stack = np.empty((3, 4, 3, n))
        for b in range(3):
            np.multiply(axes, w[b], out=p_stack[:, b])
        p_stack[:, 3] = axes
        p_flat = p_stack.reshape(12, 3 * n)
        g_pos = np.zeros((len(rows), 3, 4))
        g_ori = np.zeros((len(rows), 3, 4))
        for r, i in enumerate(rows):
            c = station.local_axis[i]
            if chain.rotation[station.elements[i]]:
                g_pos[r, :, :3] = _cross_matrix(c)
                d = station.local_origin[i]  # −c × d, written out (np.cross is slow on 3-vectors)
                g_pos[r, :, 3] = (
                    c[2] * d[1] - c[1] * d[2],
                    c[0] * d[2] - c[2] * d[0],
                    c[1] * d[0] - c[0] * d[1],
                )
                g_ori[r, :, 3] = c
            else:
                g_pos[r, :, 3] = c
        targets = [slot[int(station.elements[i])] for i in rows]
        _product_into(j_pos, targets, g_pos.reshape(len(rows), 12), p_flat)
        if j_ori is not None:
            _product_into(j_ori, targets, g_ori.reshape(len(rows), 12), p_flat)
    return j_pos, j_ori


def pose_jacobian(
    model: RobotModel,
    q_deg: np.ndarray,
    parameters: Sequence[str] | None = None,
    orientation: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """The per-pose blocks ``e(x_N, θ)`` of the seed's equation (4), analytic.

    Parameters
    ----------
    model : the robot (linearized at its own parameter values).
    q_deg : array, shape (N, n), joint readings in degrees (mm for prismatic joints).
    parameters : names of the columns (default: every geometric parameter).
    orientation : include the three δφ rows (else only the position rows).

    Returns
    -------
    J : array, shape (N, 6, L) (or (N, 3, L)), per mm / per rad of each parameter.
    tcp_mm : array, shape (N, 3), the TCP positions.
    """
    jt, tcp = _pose_jacobian_t(model, q_deg, parameters, orientation)
    return jt.transpose(1, 2, 0), tcp


def pose_blocks(
    model: RobotModel, q: np.ndarray, names: Sequence[str], orientation: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pose_jacobian` for inputs already checked (``q`` (N, n) finite degrees, ``names``
    valid), so that one call validates its input once: blocks (N, 6 or 3, L), TCP (N, 3)."""
    jt, tcp = _blocks_t(model, q, names, orientation)
    return jt.transpose(1, 2, 0), tcp


def _pose_jacobian_t(
    model: RobotModel,
    q_deg: np.ndarray,
    parameters: Sequence[str] | None,
    orientation: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """Blocks laid out (L, N, rows), the layout the stacked E is a view of."""
    q = model.check_q(q_deg)
    names = (
        model.parameter_names() if parameters is None else model.check_parameter_names(parameters)
    )
    return _blocks_t(model, q, names, orientation)


def _blocks_t(
    model: RobotModel, q: np.ndarray, names: Sequence[str], orientation: bool
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_pose_jacobian_t` for inputs already checked (``q`` (N, n) finite degrees,
    ``names`` valid): the engine's inner loops validate once, at their boundary."""
    chain = compile_chain(model)
    element = chain.element_of()
    elements = np.array([element[name] for name in names], dtype=int)
    return _element_blocks_t(model, chain, q, elements, orientation)


def _element_blocks_t(
    model: RobotModel, chain: Chain, q: np.ndarray, elements: np.ndarray, orientation: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Columns of chain elements ``elements`` laid out (L, N, rows), and the TCP (N, 3), for
    checked readings ``q`` (N, n) (degrees, mm for prismatic joints)."""
    with single_threaded_blas():
        walk = walk_chain(
            chain, model.parameter_vector(chain.names), model.q_internal(q), stations=True
        )
        j_pos, j_ori = _columns(chain, walk, elements, orientation)
    blocks = j_pos if j_ori is None else np.concatenate([j_pos, j_ori], axis=1)
    # (L, rows, N) → (L, N, rows): rows of one pose adjacent, so Eᵀ is a reshape of it.
    return np.ascontiguousarray(blocks.transpose(0, 2, 1)), walk.origin.T


def joint_jacobian(
    model: RobotModel, q_deg: np.ndarray, orientation: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """The manipulator Jacobian: TCP motion per joint reading, from the joint elements' columns.

    Parameters
    ----------
    model : the robot.
    q_deg : array, shape (N, n), joint readings in degrees (mm for prismatic joints).
    orientation : include the three δφ rows.

    Returns
    -------
    J : array, shape (N, 6, n) (or (N, 3, n)), per rad of a revolute joint, per mm of a
        prismatic one (a joint column is its element's column: ``u × (p − o)`` or ``u``).
    tcp_mm : array, shape (N, 3), the TCP positions.
    """
    q = model.check_q(q_deg)
    chain = compile_chain(model)
    jt, tcp = _element_blocks_t(model, chain, q, chain.joint_element, orientation)
    return jt.transpose(1, 2, 0), tcp


def stacked_jacobian(
    model: RobotModel,
    q: np.ndarray,
    names: Sequence[str],
    row_pose: np.ndarray,
    row_comp: np.ndarray,
    sigma: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """E (m, L) of the seed's equations (5)–(6), divided row-wise by ``sigma`` (whitened) when
    given, and the TCP positions (N, 3), for inputs already checked: ``q`` (N, n) finite
    degrees, ``names`` valid, ``row_pose``/``row_comp`` from :func:`core.measurements.row_layout`.
    For loops that re-linearize the same poses (estimation); :func:`error_propagation` is the
    checking entry point."""
    orientation = bool(np.any(row_comp >= 3))
    jt, tcp = _blocks_t(model, q, names, orientation)
    n_rows = jt.shape[2]
    flat = jt.reshape(jt.shape[0], jt.shape[1] * n_rows)  # Eᵀ when every pose measures every row
    if row_pose.size != flat.shape[1]:
        flat = flat[:, row_pose * n_rows + row_comp]
    if sigma is not None:
        flat /= sigma[None, :]
    return flat.T, tcp  # (m, L), Fortran-ordered: LAPACK's own layout


def error_propagation(
    model: RobotModel,
    q_deg: np.ndarray,
    kinds: str | Sequence[str] | np.ndarray = "position",
    parameters: Sequence[str] | None = None,
    noise: Noise | None = None,
) -> ErrorPropagation:
    """The stacked E of the seed's equations (5)–(6) for N poses with mixed measurement kinds.

    Parameters
    ----------
    model : the robot.
    q_deg : array, shape (N, n), joint readings in degrees.
    kinds : one kind for all poses or one per pose: ``pose`` (6 rows), ``position`` (3),
        ``x``/``y``/``z`` (1), CONVENTIONS.md.
    parameters : the column names (default: every geometric parameter).
    noise : when given, rows are whitened: ``E_w = diag(1/σ) E`` (σ in mm, or rad for δφ).
    """
    q = model.check_q(q_deg)
    kinds_arr = check_kinds(kinds, q.shape[0])
    checked = (
        model.parameter_names() if parameters is None else model.check_parameter_names(parameters)
    )
    row_pose, row_comp = row_layout(kinds_arr)
    sigma = None if noise is None else noise.row_sigma(row_comp)
    E, tcp = stacked_jacobian(model, q, checked, row_pose, row_comp, sigma)
    names = tuple(model.parameter_names() if parameters is None else parameters)
    return ErrorPropagation(
        E=E,
        parameters=names,
        row_pose=row_pose,
        row_component=row_comp,
        kinds=kinds_arr,
        tcp_mm=tcp,
        noise=noise,
    )
