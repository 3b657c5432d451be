"""Hypothesis strategies: random robot models in both conventions, joint readings."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from core.robot import Frame, Joint, RobotModel

angle = st.floats(-180, 180, allow_nan=False)
small_angle = st.floats(-5, 5, allow_nan=False)
length = st.floats(-500, 500, allow_nan=False)


@st.composite
def frames(draw: st.DrawFn) -> Frame:
    return Frame(draw(length), draw(length), draw(length), draw(angle), draw(angle), draw(angle))


@st.composite
def models(draw: st.DrawFn, min_joints: int = 1, max_joints: int = 7) -> RobotModel:
    convention = draw(st.sampled_from(["dh_hayati", "mdh"]))
    n = draw(st.integers(min_joints, max_joints))
    joints = []
    for _ in range(n):
        beta = draw(small_angle) if convention == "dh_hayati" else 0.0
        joints.append(Joint(draw(angle), draw(length), draw(length), draw(angle), beta))
    return RobotModel("random", convention, tuple(joints), draw(frames()), draw(frames()))


def joint_readings(model: RobotModel, n_poses: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-180, 180, (n_poses, model.n_joints))
