"""core.limits: the violation mask against a per-element loop, the first violation named with
its field, and the radian patterns recognised (and not raised for degrees)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from core.limits import (
    OutsideLimitsError,
    check_within_limits,
    limit_violations,
    radian_warnings,
    readings_look_like_radians,
    robot_looks_like_radians,
)
from core.robot import Joint, load_example

SEED = load_example("seed")


def test_violation_mask_matches_a_loop():
    q = np.random.default_rng(0).uniform(-200, 200, size=(50, 6))
    limits = SEED.joint_limits_deg()
    expected = np.array(
        [[not (limits[j, 0] <= q[i, j] <= limits[j, 1]) for j in range(6)] for i in range(50)]
    )
    np.testing.assert_array_equal(limit_violations(SEED, q), expected)
    edge = np.array([limits[:, 0], limits[:, 1]])  # limits themselves are inside
    assert not limit_violations(SEED, edge).any()


def test_first_violation_is_named_with_its_field():
    q = np.zeros((4, 6))
    q[2, 1], q[3, 4] = 170.0, -130.0
    with pytest.raises(OutsideLimitsError) as err:
        check_within_limits(SEED, q, ["a", "b", "c", "d"], "candidates", ["l1", "l2", "l3", "l4"])
    e = err.value
    assert (e.pose, e.joint, e.field) == (2, 1, "candidates[2].q[1]")
    assert "pose 'c' (l3): q2 = 170° is outside joint 2's limits [-120, 120]°" in e.message
    assert "2 pose(s)" in e.message
    check_within_limits(SEED, np.zeros((3, 6)), ["a", "b", "c"])  # inside: no error


def test_radian_patterns():
    rng = np.random.default_rng(1)
    degrees = rng.uniform(-90, 90, size=(20, 6))
    assert not readings_look_like_radians(degrees)
    assert readings_look_like_radians(np.radians(degrees))
    assert not readings_look_like_radians(np.radians(degrees[:3]))  # too few to tell
    assert not readings_look_like_radians(np.zeros((20, 6)))  # home, not radians
    assert not robot_looks_like_radians(SEED)
    rad = replace(SEED, joints=tuple(replace(j, min=-2.97, max=2.97) for j in SEED.joints))
    assert robot_looks_like_radians(rad)
    no_limits = replace(SEED, joints=tuple(Joint(j.theta, j.d, j.a, j.alpha) for j in SEED.joints))
    assert not robot_looks_like_radians(no_limits)
    assert len(radian_warnings(rad, np.radians(degrees))) == 2
    assert radian_warnings(SEED, degrees) == []
    # Prismatic joints (mm) are not angles: a track within ±π mm is not "radians".
    track = replace(
        rad, joints=(replace(rad.joints[0], type="prismatic", min=-3.0, max=3.0), *rad.joints[1:])
    )
    readings = np.radians(degrees)
    assert readings_look_like_radians(readings, track.prismatic())
    assert not readings_look_like_radians(readings[:, :1], np.array([True]))
