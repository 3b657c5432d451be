"""Forward kinematics, and the single chain walk that also yields every Jacobian column.

:func:`walk_chain` carries the frame along the elementary-transform sequence of
:mod:`core.chain` for all poses at once (arrays shaped ``(3, N)``, no loop over poses). At each
element it can record that element's axis and origin in the base frame, which is all a column
of the error-propagation matrix needs (:mod:`core.jacobian`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.blas import single_threaded_blas
from core.chain import Chain, compile_chain
from core.frames import frame_from_transform
from core.robot import RobotModel


@dataclass(frozen=True)
class Station:
    """The frame just after a joint turns (or the base's identity frame, for the first), for N
    poses, and the elements whose axis and origin are fixed in it.

    ``axes`` (3, 3, N): ``axes[a]`` is the frame's axis a in the base frame, components by pose;
    ``origin`` (3, N), mm. Element ``elements[i]`` has its axis ``local_axis[i]`` and its frame
    origin ``local_origin[i]`` (mm) constant in this frame: the joint element itself (its axis does
    not move when it turns) and the constant elements up to the next joint.
    """

    axes: np.ndarray
    origin: np.ndarray
    elements: np.ndarray
    local_axis: np.ndarray
    local_origin: np.ndarray


@dataclass(frozen=True)
class ChainWalk:
    """The result of :func:`walk_chain`: the TCP frame for N poses (``axes`` (3, 3, N), ``origin``
    (3, N) mm, in the base/measurement frame) and, when asked, the stations along the way.

    Poses are the last axis so that per-pose arithmetic runs along contiguous memory."""

    axes: np.ndarray
    origin: np.ndarray
    stations: tuple[Station, ...]

    def transforms(self) -> np.ndarray:
        """TCP transforms ``T(q)``, shape (N, 4, 4)."""
        n = self.origin.shape[1]
        out = np.zeros((n, 4, 4))
        out[:, :3, :3] = self.axes.transpose(2, 1, 0)
        out[:, :3, 3] = self.origin.T
        out[:, 3, 3] = 1.0
        return out


def elementary_transform(axis: int, rotation: bool, value: float) -> np.ndarray:
    """The constant 4 × 4 elementary transform."""
    out = np.eye(4)
    if rotation:
        b, c = (axis + 1) % 3, (axis + 2) % 3
        cos, sin = np.cos(value), np.sin(value)
        out[b, b], out[b, c], out[c, b], out[c, c] = cos, -sin, sin, cos
    else:
        out[axis, 3] = value
    return out


def walk_chain(
    chain: Chain,
    values: np.ndarray,
    q_rad: np.ndarray,
    stations: bool = False,
) -> ChainWalk:
    """Carry the frame through ``chain`` for every pose at once.

    The chain is cut at its joint elements. Between two joints the elements are constant, so
    they fold into one 4 × 4 transform applied to all poses by one small matrix product (BLAS);
    a revolute joint turns two axes elementwise, a prismatic one moves the origin along its
    axis. No loop over poses.

    Parameters
    ----------
    chain : the elementary-transform sequence.
    values : array, shape (P,), the value of each parameter in ``chain.names`` (mm or rad).
    q_rad : array, shape (N, n_joints), joint readings in internal units: radians for revolute
        joints, mm for prismatic ones (:meth:`core.robot.RobotModel.q_internal`).
    stations : also return each station (what Jacobian columns are built from).
    """
    values = chain.element_values(values)
    n = q_rad.shape[0]
    axes = np.repeat(np.eye(3)[:, :, None], n, axis=2)  # axes[a, component, pose]
    origin = np.zeros((3, n))
    kept: list[Station] = []
    n_elements = len(values)
    k = 0
    while k < n_elements:
        members: list[int] = []
        local_axis: list[np.ndarray] = []
        local_origin: list[np.ndarray] = []
        j = int(chain.joint[k])
        if j >= 0:
            a = int(chain.axis[k])
            t = values[k] + q_rad[:, j]
            if chain.rotation[k]:
                # R · R_a(t): the two other axes (b, c), cyclic after a, turn in their plane.
                cos, sin = np.cos(t), np.sin(t)
                b, c = (a + 1) % 3, (a + 2) % 3
                turned = np.empty_like(axes)
                turned[a] = axes[a]
                np.multiply(cos, axes[b], out=turned[b])
                turned[b] += sin * axes[c]
                np.multiply(cos, axes[c], out=turned[c])
                turned[c] -= sin * axes[b]
                axes = turned
            else:
                # T_a(t): the origin slides along axis a; the axes stay.
                origin = origin + t * axes[a]
            members.append(k)
            local_axis.append(np.eye(3)[a])
            local_origin.append(np.zeros(3))
            k += 1
        local = np.eye(4)
        while k < n_elements and chain.joint[k] < 0:
            a = int(chain.axis[k])
            members.append(k)
            local_axis.append(local[:3, a].copy())
            local_origin.append(local[:3, 3].copy())
            local = local @ elementary_transform(a, bool(chain.rotation[k]), float(values[k]))
            k += 1
        if stations:
            kept.append(
                Station(
                    axes=axes,
                    origin=origin,
                    elements=np.array(members, dtype=int),
                    local_axis=np.array(local_axis),
                    local_origin=np.array(local_origin),
                )
            )
        flat = axes.reshape(3, 3 * n)
        origin = origin + (local[:3, 3] @ flat).reshape(3, n)
        axes = (local[:3, :3].T @ flat).reshape(3, 3, n)
    return ChainWalk(axes=axes, origin=origin, stations=tuple(kept))


def forward_kinematics(model: RobotModel, q_deg: np.ndarray) -> np.ndarray:
    """TCP transforms ``T(q) = Base · A_1 ··· A_n · Tool`` in the base (measurement) frame.

    Parameters
    ----------
    model : the robot.
    q_deg : array, shape (N, n) or (n,), joint readings in degrees (mm for prismatic joints).

    Returns
    -------
    array, shape (N, 4, 4); translation in mm.
    """
    q = model.check_q(q_deg)
    chain = compile_chain(model)
    with single_threaded_blas():
        walk = walk_chain(chain, model.parameter_vector(chain.names), model.q_internal(q))
    return walk.transforms()


def tcp_frames(model: RobotModel, q_deg: np.ndarray) -> np.ndarray:
    """TCP frames ``(x, y, z, rx, ry, rz)`` in mm and degrees, shape (N, 6)."""
    return frame_from_transform(forward_kinematics(model, q_deg))


def tcp_positions(model: RobotModel, q_deg: np.ndarray) -> np.ndarray:
    """TCP positions in mm, shape (N, 3)."""
    return forward_kinematics(model, q_deg)[:, :3, 3]
