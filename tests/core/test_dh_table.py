import csv
import io

import pytest

from core.dh_table import DH_COLUMNS, dh_table_csv
from core.errors import ModelError
from core.robot import Joint, RobotModel, load_example


def test_rows_are_the_joints_in_interface_units():
    model = load_example("seed", "real")
    rows = list(csv.DictReader(io.StringIO(dh_table_csv(model))))
    assert tuple(rows[0]) == DH_COLUMNS and len(rows) == model.n_joints
    assert float(rows[1]["a_mm"]) == model.joints[1].a
    assert float(rows[0]["alpha_deg"]) == model.joints[0].alpha
    assert float(rows[0]["min"]) == -170.0


def test_prismatic_joint_and_missing_limits():
    joints = (Joint(type="prismatic", min=0, max=800), Joint(alpha=90))
    rows = list(csv.DictReader(io.StringIO(dh_table_csv(RobotModel("t", "dh", joints)))))
    assert rows[0]["type"] == "prismatic" and rows[0]["max"] == "800.0"
    assert rows[1]["min"] == "" and rows[1]["type"] == "revolute"


def test_urdf_robot_has_no_dh_table():
    with pytest.raises(ModelError, match="URDF"):
        dh_table_csv(load_example("iiwa14"))
