"""The one chain representation: a flat elementary-transform sequence (ETS).

Every model convention is lowered here into a sequence of elementary transforms
(``tx, ty, tz, rx, ry, rz``), each tied to one named geometric parameter and optionally to a
joint reading (``Rz(q_i + theta_i)``). Forward kinematics and every error-propagation column are
then computed by one routine, :func:`core.kinematics.walk_chain`; a new convention is a new
lowering rule below, not a new Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.robot import RobotModel

_AXIS = {"x": 0, "y": 1, "z": 2}

# (parameter field, transform) per joint, in product order, for each convention.
_JOINT_ETS = {
    # A_i = Rz(q_i + theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i) Ry(beta_i)
    "dh_hayati": (("theta", "rz"), ("d", "tz"), ("a", "tx"), ("alpha", "rx"), ("beta", "ry")),
    # A_i = Rx(alpha_i) Tx(a_i) Rz(q_i + theta_i) Tz(d_i)   (Craig's alpha_{i-1}, a_{i-1})
    "mdh": (("alpha", "rx"), ("a", "tx"), ("theta", "rz"), ("d", "tz")),
}
# Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)
_FRAME_ETS = (("x", "tx"), ("y", "ty"), ("z", "tz"), ("rz", "rz"), ("ry", "ry"), ("rx", "rx"))


@dataclass(frozen=True)
class Chain:
    """An ETS: element k is a translation or rotation along/about local axis ``axis[k]`` by the
    value of parameter ``names[k]`` (mm or rad), plus joint reading ``joint[k]`` when ≥ 0."""

    names: tuple[str, ...]
    axis: np.ndarray  # (K,) int, 0 = x, 1 = y, 2 = z
    rotation: np.ndarray  # (K,) bool
    joint: np.ndarray  # (K,) int, -1 when the element does not move with a joint
    n_joints: int

    def index_of(self) -> dict[str, int]:
        """Parameter name → element index."""
        return {n: k for k, n in enumerate(self.names)}


def compile_chain(model: RobotModel) -> Chain:
    """Lower ``model`` (either convention) to its elementary-transform sequence.

    Element order equals the model's product order; the set of names equals
    ``model.parameter_names()`` (every geometric parameter is one element).
    """
    names: list[str] = []
    kinds: list[str] = []
    joints: list[int] = []

    def add(name: str, kind: str, joint: int = -1) -> None:
        names.append(name)
        kinds.append(kind)
        joints.append(joint)

    for key, kind in _FRAME_ETS:
        add(f"base.{key}", kind)
    for i in range(model.n_joints):
        for key, kind in _JOINT_ETS[model.convention]:
            add(f"j{i + 1}.{key}", kind, i if key == "theta" else -1)
    for key, kind in _FRAME_ETS:
        add(f"tool.{key}", kind)
    return Chain(
        names=tuple(names),
        axis=np.array([_AXIS[k[1]] for k in kinds], dtype=int),
        rotation=np.array([k[0] == "r" for k in kinds], dtype=bool),
        joint=np.array(joints, dtype=int),
        n_joints=model.n_joints,
    )
