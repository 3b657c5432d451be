import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from lxml import etree
from pytransform3d.urdf import UrdfTransformManager

from core.errors import ModelError
from core.kinematics import forward_kinematics
from core.robot import Frame, RobotModel, load_example
from core.urdf import (
    MAX_URDF_BYTES,
    MEASUREMENT_LINK,
    TCP_LINK,
    load_urdf_file,
    robot_from_urdf,
    urdf_from_robot,
)
from tests.core.strategies import joint_readings, models

DATA = Path(__file__).resolve().parents[2] / "core" / "data"
#: (file, tip_link): the shipped URDFs; puma560_track has a prismatic axis and a fixed joint
#: between two movable ones, ur10 a branching tree, iiwa14 rpy origins with π turns.
SHIPPED = [("ur10.urdf", "tool0"), ("puma560_track.urdf", None), ("iiwa14.urdf", None)]


def _reference(document, q, model, frame_to, frame_from):
    """pytransform3d's FK (an independent URDF implementation), metres → mm, per pose."""
    tm = UrdfTransformManager()
    tm.load_urdf(document)
    out = []
    for row in q:
        for i, (joint, value) in enumerate(zip(model.joints, row, strict=True)):
            name = joint.name or f"j{i + 1}"  # generated URDFs name unnamed joints j{i}
            tm.set_joint(name, value / 1000.0 if joint.prismatic else math.radians(value))
        t = tm.get_transform(frame_to, frame_from).copy()
        t[:3, 3] *= 1000.0
        out.append(t)
    return np.array(out)


def _limited_readings(model, n, seed):
    limits = model.joint_limits_deg()
    return np.random.default_rng(seed).uniform(limits[:, 0], limits[:, 1], (n, model.n_joints))


@pytest.mark.parametrize("name, tip", SHIPPED)
def test_imported_fk_equals_pytransform3d(name, tip):
    document = (DATA / name).read_text()
    model = robot_from_urdf(document, tip_link=tip)
    q = _limited_readings(model, 50, 1)
    ref = _reference(document, q, model, model.urdf.tip_link, model.urdf.base_link)
    ours = forward_kinematics(model, q)
    assert np.abs(ours[:, :3, 3] - ref[:, :3, 3]).max() < 1e-6  # mm: 1e-9 m
    assert np.abs(ours[:, :3, :3] - ref[:, :3, :3]).max() < 1e-9


def test_import_folds_fixed_joints_keeps_names_and_converts_units():
    model = load_urdf_file(DATA / "puma560_track.urdf")
    assert [j.name for j in model.joints][:3] == ["track", "joint1", "joint2"]
    assert model.joints[0].prismatic and (model.joints[0].min, model.joints[0].max) == (0, 2000)
    assert model.joints[0].axis == (1.0, 0.0, 0.0)
    # the 0.6 m pedestal (fixed) folds into joint1's origin; the flange into the tool
    assert model.joints[1].z == pytest.approx(600.0)
    assert model.tool.z == pytest.approx(56.0)
    assert model.joints[2].rx == pytest.approx(-90.0)
    assert model.joints[1].min == pytest.approx(-160.0)
    assert (model.urdf.base_link, model.urdf.tip_link) == ("floor", "flange")
    assert model.parameter_names()[6:12] == [f"j1.{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]


def test_continuous_is_revolute_without_limits_and_tool_is_after_the_tip():
    document = _doc(
        _joint("a", "continuous", "l0", "l1", axis="0 0 1"),
        _joint("b", "revolute", "l1", "l2", xyz="0.1 0 0", axis="0 1 0", limit=(-1, 1)),
        links=3,
    )
    model = robot_from_urdf(document, tool=Frame(z=50))
    assert model.joints[0].min is None and model.joints[0].type == "revolute"
    assert model.joints[1].max == pytest.approx(math.degrees(1))
    np.testing.assert_allclose(forward_kinematics(model, [0, 0])[0, :3, 3], [100, 0, 50])


# ------------------------------------------------------------------ random documents
@st.composite
def documents(draw):
    """A random serial URDF: movable joints (any axis, revolute / prismatic / continuous)
    with fixed joints anywhere between them, and a branch off the chain."""
    n = draw(st.integers(1, 6))
    joints, link = [], 0
    num = st.floats(-1, 1, allow_nan=False)
    ang = st.floats(-math.pi, math.pi, allow_nan=False)
    for i in range(n):
        for _ in range(draw(st.integers(0, 2))):
            xyz = " ".join(repr(draw(num)) for _ in range(3))
            rpy = " ".join(repr(draw(ang)) for _ in range(3))
            joints.append(_joint(f"fixed{link}", "fixed", f"l{link}", f"l{link + 1}", xyz, rpy))
            link += 1
        kind = draw(st.sampled_from(["revolute", "prismatic", "continuous"]))
        axis = draw(
            st.one_of(
                st.sampled_from(["1 0 0", "0 1 0", "0 0 1", "0 0 -1"]),
                st.tuples(num, num, num)
                .filter(lambda v: np.linalg.norm(v) > 0.1)
                .map(lambda v: " ".join(map(repr, v))),
            )
        )
        xyz = " ".join(repr(draw(num)) for _ in range(3))
        rpy = " ".join(repr(draw(ang)) for _ in range(3))
        limit = None if kind == "continuous" else (-0.5, 0.5)
        joints.append(_joint(f"m{i}", kind, f"l{link}", f"l{link + 1}", xyz, rpy, axis, limit))
        link += 1
    joints.append(_joint("side", "fixed", "l0", "side_link", "0 1 0"))
    return _doc(*joints, links=link + 1, extra='<link name="side_link"/>'), f"l{link}"


@settings(max_examples=40, deadline=None)
@given(documents(), st.integers(0, 2**31))
def test_random_documents_fk_equals_pytransform3d_and_export_round_trips(doc, seed):
    document, tip = doc
    model = robot_from_urdf(document, tip_link=tip)
    q = _limited_readings(model, 5, seed)  # pytransform3d clips readings to the limits
    ref = _reference(document, q, model, tip, "l0")
    ours = forward_kinematics(model, q)
    np.testing.assert_allclose(ours[:, :3, 3], ref[:, :3, 3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(ours[:, :3, :3], ref[:, :3, :3], rtol=0, atol=1e-9)
    exported = urdf_from_robot(model)
    again = robot_from_urdf(exported, base_link="l0", tip_link=tip)
    np.testing.assert_allclose(forward_kinematics(again, q), ours, rtol=0, atol=1e-9)


# ------------------------------------------------------------------ export
def _perturbed(model, seed, mm=1.0, deg=0.3):
    rng = np.random.default_rng(seed)
    names = model.parameter_names()
    values = model.parameter_vector(names)
    angular = np.array(
        [n.split(".")[1] in ("rx", "ry", "rz", "theta", "alpha", "beta") for n in names]
    )
    values = values + np.where(angular, math.radians(deg), mm) * rng.standard_normal(len(names))
    return model.with_parameters(names, values)


@pytest.mark.parametrize("name, tip", SHIPPED)
def test_exported_calibrated_urdf_gives_the_model_fk(name, tip):
    calibrated = _perturbed(load_urdf_file(DATA / name, tip_link=tip), 3)
    exported = urdf_from_robot(calibrated)
    q = _limited_readings(calibrated, 30, 2)
    ours = forward_kinematics(calibrated, q)
    ref = _reference(exported, q, calibrated, TCP_LINK, MEASUREMENT_LINK)
    np.testing.assert_allclose(ref, ours, rtol=0, atol=1e-6)
    # reloaded with its own chain ends (and the base, which lives outside the arm)
    source = calibrated.urdf
    again = robot_from_urdf(exported, base_link=source.base_link, tip_link=TCP_LINK)
    again = RobotModel.from_dict({**again.to_dict(), "base": calibrated.base.to_dict()})
    np.testing.assert_allclose(forward_kinematics(again, q), ours, rtol=0, atol=1e-9)


def test_export_touches_only_the_movable_origins_and_adds_two_frames():
    nominal = load_urdf_file(DATA / "ur10.urdf", tip_link="tool0")
    exported = etree.fromstring(urdf_from_robot(_perturbed(nominal, 4)).encode())
    original = etree.fromstring(nominal.urdf.document.encode())
    movable = {j.name for j in nominal.joints}

    def strip(root):
        for joint in root.findall("joint"):
            if joint.get("name") in movable:
                joint.remove(joint.find("origin"))
        return etree.tostring(root)

    added = [e for e in exported if e.get("name", "").startswith("observa_")]
    assert len(added) == 4  # two links, two joints
    for e in added:
        exported.remove(e)
    assert strip(exported) == strip(original)
    assert original.find("joint/origin") is not None


@settings(max_examples=30, deadline=None)
@given(models(max_joints=6, conventions=("dh", "dh_hayati", "mdh")), st.integers(0, 2**31))
def test_dh_to_urdf_to_fk_equals_dh_fk(model, seed):
    document = urdf_from_robot(model)
    q = joint_readings(model, 4, seed)
    ours = forward_kinematics(model, q)
    ref = _reference(document, q, model, TCP_LINK, MEASUREMENT_LINK)
    np.testing.assert_allclose(ref[:, :3, 3], ours[:, :3, 3], rtol=0, atol=1e-6)
    np.testing.assert_allclose(ref[:, :3, :3], ours[:, :3, :3], rtol=0, atol=1e-9)
    imported = robot_from_urdf(document, base_link="base_link", tip_link=TCP_LINK)
    imported = RobotModel.from_dict({**imported.to_dict(), "base": model.base.to_dict()})
    np.testing.assert_allclose(forward_kinematics(imported, q), ours, rtol=0, atol=1e-9)


def test_example_robots_export_as_urdf():
    for name in ("seed", "puma560"):
        assert "<robot" in urdf_from_robot(load_example(name))


# ------------------------------------------------------------------ malformed documents
def _joint(name, kind, parent, child, xyz="0 0 0", rpy="0 0 0", axis=None, limit=None, body=""):
    axis_tag = f'<axis xyz="{axis}"/>' if axis else ""
    limit_tag = (
        f'<limit lower="{limit[0]}" upper="{limit[1]}" effort="1" velocity="1"/>' if limit else ""
    )
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="{rpy}"/>{axis_tag}{limit_tag}{body}</joint>'
    )


def _doc(*joints, links=3, extra=""):
    names = "".join(f'<link name="l{i}"/>' for i in range(links))
    return f'<?xml version="1.0"?><robot name="t">{names}{extra}{"".join(joints)}</robot>'


_MIMIC = '<mimic joint="a"/>'


def _b(**kwargs):
    return _joint("b", "continuous", "l1", "l2", **kwargs)


_OK = (_joint("a", "revolute", "l0", "l1", limit=(-1, 1)), _joint("b", "continuous", "l1", "l2"))


@pytest.mark.parametrize(
    "document, kwargs, field, words",
    [
        ('<robot name="t"><link name="l0"/>', {}, "urdf", "not well-formed XML"),
        (
            _doc(_OK[0], _OK[1], _joint("c", "fixed", "l0", "l2")),
            {},
            "urdf",
            "two joints",
        ),
        (_doc(_OK[0], _joint("b", "continuous", "l1", "l9")), {}, "urdf", "'l9'"),
        (
            _doc(_OK[0], _OK[1], _joint("c", "fixed", "l1", "l3"), links=4),
            {},
            "tip_link",
            "branches at link 'l1'",
        ),
        (
            _doc(
                _OK[0], _joint("b", "revolute", "l1", "l2", limit=(0, 1), body='<mimic joint="a"/>')
            ),
            {},
            "urdf",
            "joint 'b' has a <mimic>",
        ),
        (_doc(_OK[0], _joint("b", "floating", "l1", "l2")), {}, "urdf", "joint 'b' is floating"),
        (_doc(_OK[0], _joint("b", "planar", "l1", "l2")), {}, "urdf", "joint 'b' is planar"),
        (
            _doc(_OK[0], _joint("b", "continuous", "l1", "l2", xyz="0 nan 0")),
            {},
            "urdf",
            "joint 'b' origin xyz",
        ),
        (
            _doc(_OK[0], _joint("b", "continuous", "l1", "l2", rpy="0 0")),
            {},
            "urdf",
            "joint 'b' origin rpy",
        ),
        (_doc(_OK[0], _joint("b", "prismatic", "l1", "l2")), {}, "urdf", "joint 'b' is prismatic"),
        (_doc(*_OK), {"tip_link": "nope"}, "tip_link", "'nope'"),
        (_doc(*_OK), {"base_link": "l1", "tip_link": "l0"}, "tip_link", "not below"),
        (_doc(_joint("a", "fixed", "l0", "l1"), links=2), {}, "tip_link", "no movable joint"),
        (
            '<?xml version="1.0"?><!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
            '<robot name="t"><link name="l0"/></robot>',
            {},
            "urdf",
            "DOCTYPE",
        ),
        ("<robotx/>", {}, "urdf", "<robot>"),
    ],
)
def test_malformed_documents_raise_model_errors_naming_the_element(document, kwargs, field, words):
    with pytest.raises(ModelError, match=words) as info:
        robot_from_urdf(document, **kwargs)
    assert info.value.field == field


def test_cycle_is_named():
    # l1 → l2 → l1 (and l0 alone): no root reaches l1, l2
    document = _doc(
        _joint("a", "revolute", "l1", "l2", limit=(0, 1)),
        _joint("b", "revolute", "l2", "l1", limit=(0, 1)),
    )
    with pytest.raises(ModelError, match="cycle through link 'l1'"):
        robot_from_urdf(document)


def test_oversized_document_is_refused_before_parsing():
    padding = "<!--" + "x" * (5 * 1024 * 1024) + "-->"
    with pytest.raises(ModelError, match=str(MAX_URDF_BYTES)) as info:
        robot_from_urdf(_doc(*_OK, extra=padding))
    assert info.value.field == "urdf"


def test_huge_numbers_are_refused_naming_the_joint():
    with pytest.raises(ModelError, match="joint 'b' origin xyz"):
        robot_from_urdf(_doc(_OK[0], _b(xyz="1e300 0 0")))
    big = _joint("a", "revolute", "l0", "l1", limit=(-1e300, 1e300))
    with pytest.raises(ModelError, match="joint 'a' limit lower"):
        robot_from_urdf(_doc(big, _OK[1]))


def test_text_that_is_not_unicode_or_utf8_is_refused():
    with pytest.raises(ModelError, match="Unicode"):
        robot_from_urdf(_doc(*_OK).replace('name="t"', 'name="\ud800"'))
    declared = '<?xml version="1.0" encoding="ISO-8859-1"?>'
    latin = declared + _doc(*_OK).replace('name="t"', 'name="é"')
    with pytest.raises(ModelError, match="UTF-8"):
        robot_from_urdf(latin.replace('<?xml version="1.0"?>', "").encode("latin-1"))
