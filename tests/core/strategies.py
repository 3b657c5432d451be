"""Hypothesis strategies: random robot models in every convention (revolute and prismatic
joints; URDF joints about / along coordinate and general axes), joint readings."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from core.robot import Frame, Joint, RobotModel

angle = st.floats(-180, 180, allow_nan=False)
small_angle = st.floats(-5, 5, allow_nan=False)
length = st.floats(-500, 500, allow_nan=False)
#: Prismatic joints travel within these limits (mm).
PRISMATIC_LIMITS = (-400.0, 400.0)
_COORDINATE_AXES = [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)]


@st.composite
def frames(draw: st.DrawFn) -> Frame:
    return Frame(draw(length), draw(length), draw(length), draw(angle), draw(angle), draw(angle))


@st.composite
def axes(draw: st.DrawFn) -> tuple[float, float, float]:
    """A coordinate axis, or a general direction (normalized by Joint)."""
    general = st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 3).filter(
        lambda v: np.linalg.norm(v) > 0.1
    )
    return draw(st.one_of(st.sampled_from(_COORDINATE_AXES), general))


def _kind(draw: st.DrawFn, prismatic: bool) -> dict:
    if prismatic and draw(st.booleans()):
        return {"type": "prismatic", "min": PRISMATIC_LIMITS[0], "max": PRISMATIC_LIMITS[1]}
    return {}


@st.composite
def models(
    draw: st.DrawFn,
    min_joints: int = 1,
    max_joints: int = 7,
    conventions: tuple[str, ...] = ("dh_hayati", "mdh", "dh", "urdf"),
    prismatic: bool = True,
) -> RobotModel:
    convention = draw(st.sampled_from(conventions))
    n = draw(st.integers(min_joints, max_joints))
    joints = []
    for _ in range(n):
        kind = _kind(draw, prismatic)
        if convention == "urdf":
            f = draw(frames())
            joints.append(
                Joint(x=f.x, y=f.y, z=f.z, rx=f.rx, ry=f.ry, rz=f.rz, axis=draw(axes()), **kind)
            )
        else:
            beta = draw(small_angle) if convention == "dh_hayati" else 0.0
            joints.append(Joint(draw(angle), draw(length), draw(length), draw(angle), beta, **kind))
    return RobotModel("random", convention, tuple(joints), draw(frames()), draw(frames()))


def joint_readings(model: RobotModel, n_poses: int, seed: int) -> np.ndarray:
    """Uniform readings: ±180° for revolute joints, within the limits (mm) for prismatic ones."""
    rng = np.random.default_rng(seed)
    limits = np.where(model.prismatic()[:, None], model.joint_limits_deg(), [-180.0, 180.0])
    return rng.uniform(limits[:, 0], limits[:, 1], (n_poses, model.n_joints))
