"""The one chain representation: a flat elementary-transform sequence (ETS).

Every model convention is lowered here into a sequence of elementary transforms
(``tx, ty, tz, rx, ry, rz``). An element is tied to one named geometric parameter, or is a
constant (a fixed alignment rotation of a URDF axis), and may also move with a joint reading:
a *revolute* joint element is a rotation ``R_a(value + q_i)`` about its axis, a *prismatic* one a
translation ``T_a(value + q_i)`` along it (the element knows it is a joint, and of which kind).
Forward kinematics and every error-propagation column are then computed by one routine,
:func:`core.kinematics.walk_chain`; a new convention is a new lowering rule below, not a new
Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.robot import Joint, RobotModel

_AXIS = {"x": 0, "y": 1, "z": 2}

# (parameter field, transform) per joint, in product order, for each DH convention.
_JOINT_ETS = {
    # A_i = Rz(q_i + theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)
    "dh_hayati": (("theta", "rz"), ("d", "tz"), ("a", "tx"), ("alpha", "rx"), ("beta", "ry")),
    # A_i = Rz(q_i + theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)   (standard DH)
    "dh": (("theta", "rz"), ("d", "tz"), ("a", "tx"), ("alpha", "rx")),
    # A_i = Rx(alpha_i) Tx(a_i) Rz(q_i + theta_i) Tz(d_i)   (Craig's alpha_{i-1}, a_{i-1})
    "mdh": (("alpha", "rx"), ("a", "tx"), ("theta", "rz"), ("d", "tz")),
}
#: The DH field a joint reading adds to: theta for a revolute joint, d for a prismatic one.
_MOVING_FIELD = {"revolute": "theta", "prismatic": "d"}
# Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)
_FRAME_ETS = (("x", "tx"), ("y", "ty"), ("z", "tz"), ("rz", "rz"), ("ry", "ry"), ("rx", "rx"))
#: A URDF axis within this of a coordinate axis moves about / along that axis directly.
AXIS_TOLERANCE = 1e-12


@dataclass(frozen=True)
class Chain:
    """An ETS of K elements over P named parameters.

    Element k is a translation (``rotation[k]`` False) or rotation along/about local axis
    ``axis[k]`` by the value of parameter ``parameter[k]`` (an index into ``names``; mm or
    rad), or by the constant ``constant[k]`` when ``parameter[k]`` is −1; it also moves with
    joint reading ``joint[k]`` (rad or mm) when that is ≥ 0. ``joint_element[i]`` is joint i's
    element.
    """

    names: tuple[str, ...]
    axis: np.ndarray  # (K,) int, 0 = x, 1 = y, 2 = z
    rotation: np.ndarray  # (K,) bool
    joint: np.ndarray  # (K,) int, -1 when the element does not move with a joint
    parameter: np.ndarray  # (K,) int, -1 for a constant element
    constant: np.ndarray  # (K,) float, the value of a constant element (0 elsewhere)
    n_joints: int

    def index_of(self) -> dict[str, int]:
        """Parameter name → position in ``names`` (and in a parameter vector)."""
        return {n: k for k, n in enumerate(self.names)}

    def element_of(self) -> dict[str, int]:
        """Parameter name → element index."""
        return {self.names[p]: k for k, p in enumerate(self.parameter) if p >= 0}

    @property
    def joint_element(self) -> np.ndarray:
        """Shape (n_joints,): the element each joint reading moves."""
        out = np.empty(self.n_joints, dtype=int)
        moving = np.flatnonzero(self.joint >= 0)
        out[self.joint[moving]] = moving
        return out

    def element_values(self, values: np.ndarray) -> np.ndarray:
        """Every element's value (K,) from the parameter values (P,) in ``names`` order."""
        out = self.constant.copy()
        named = self.parameter >= 0
        out[named] = np.asarray(values, dtype=float)[self.parameter[named]]
        return out


class _Builder:
    """Collects elements in product order."""

    def __init__(self) -> None:
        self.names: list[str] = []
        self.kinds: list[str] = []
        self.joints: list[int] = []
        self.parameters: list[int] = []
        self.constants: list[float] = []

    def add(self, name: str | None, kind: str, joint: int = -1, constant: float = 0.0) -> None:
        self.kinds.append(kind)
        self.joints.append(joint)
        if name is None:
            self.parameters.append(-1)
            self.constants.append(constant)
        else:
            self.parameters.append(len(self.names))
            self.names.append(name)
            self.constants.append(0.0)

    def frame(self, prefix: str) -> None:
        for key, kind in _FRAME_ETS:
            self.add(f"{prefix}.{key}", kind)

    def build(self, n_joints: int) -> Chain:
        return Chain(
            names=tuple(self.names),
            axis=np.array([_AXIS[k[1]] for k in self.kinds], dtype=int),
            rotation=np.array([k[0] == "r" for k in self.kinds], dtype=bool),
            joint=np.array(self.joints, dtype=int),
            parameter=np.array(self.parameters, dtype=int),
            constant=np.array(self.constants, dtype=float),
            n_joints=n_joints,
        )


def _urdf_joint(chain: _Builder, i: int, joint: Joint) -> None:
    """URDF joint i: its origin ``Trans · Rz · Ry · Rx`` (six parameters), then the motion.

    A motion about / along a coordinate axis is one joint element. Any other unit axis u is
    lowered as ``C · M_z(q) · Cᵀ`` with ``C = Rz(azimuth) · Ry(polar)`` taking z to u (two
    constant elementary rotations each side): the motion about / along u, at no cost per pose,
    since constant elements fold into the transforms between joints.
    """
    for key, kind in _FRAME_ETS:
        chain.add(f"j{i + 1}.{key}", kind)
    motion = "r" if joint.type == "revolute" else "t"
    u = np.array(joint.axis)
    for a, name in enumerate("xyz"):
        if np.abs(u - np.eye(3)[a]).max() <= AXIS_TOLERANCE:
            chain.add(None, motion + name, i)
            return
    # C = Rz(azimuth) · Ry(polar) takes z to u = (sin p cos a, sin p sin a, cos p) exactly.
    polar = float(np.arctan2(np.hypot(u[0], u[1]), u[2]))
    azimuth = float(np.arctan2(u[1], u[0]))
    chain.add(None, "rz", constant=azimuth)
    chain.add(None, "ry", constant=polar)
    chain.add(None, motion + "z", i)
    chain.add(None, "ry", constant=-polar)
    chain.add(None, "rz", constant=-azimuth)


def compile_chain(model: RobotModel) -> Chain:
    """Lower ``model`` (any convention) to its elementary-transform sequence.

    Element order equals the model's product order; the parameter names equal
    ``model.parameter_names()`` (every geometric parameter is one element).
    """
    chain = _Builder()
    chain.frame("base")
    for i, joint in enumerate(model.joints):
        if model.convention == "urdf":
            _urdf_joint(chain, i, joint)
            continue
        moving = _MOVING_FIELD[joint.type]
        for key, kind in _JOINT_ETS[model.convention]:
            chain.add(f"j{i + 1}.{key}", kind, i if key == moving else -1)
    chain.frame("tool")
    return chain.build(model.n_joints)
