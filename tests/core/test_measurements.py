import numpy as np
import pytest

from core.measurements import Noise, check_kinds, row_layout, rows_per_pose


def test_row_layout_for_mixed_kinds():
    kinds = check_kinds(["pose", "x", "position", "z"], 4)
    pose, comp = row_layout(kinds)
    assert list(pose) == [0] * 6 + [1] + [2] * 3 + [3]
    assert list(comp) == [0, 1, 2, 3, 4, 5, 0, 0, 1, 2, 2]
    assert list(rows_per_pose(kinds)) == [6, 1, 3, 1]


def test_one_kind_broadcasts_and_bad_kinds_are_named():
    assert list(check_kinds("y", 3)) == ["y", "y", "y"]
    with pytest.raises(ValueError, match=r"measure\[1\]"):
        check_kinds(["x", "q"], 2)
    with pytest.raises(ValueError, match="3 measurement kinds"):
        check_kinds(["x"], 3)


def test_noise_validation():
    with pytest.raises(ValueError, match="position_mm"):
        Noise(position_mm=0)
    np.testing.assert_allclose(Noise(0.1, 1.0).row_sigma(np.array([0, 4])), [0.1, np.radians(1)])
