"""URDF in and out: a serial chain of a URDF document as a ``urdf`` robot, and back.

Import (:func:`robot_from_urdf`): the document is parsed by yourdfpy (joints, types, parents,
children, axes, limits, mimic tags) after a strict, safe XML parse (no DOCTYPE, no recovery
from broken XML, at most :data:`MAX_URDF_BYTES`), and checked for what yourdfpy does not
check: missing links, cycles, a second parent, non-finite numbers, unsupported joint types.
The chain runs from ``base_link`` (default: the root) to ``tip_link`` (default: the one leaf
below ``base_link``). Fixed joints fold into the next movable joint's origin, those after the
last movable joint into the tool (CONVENTIONS.md, ``urdf``). Lengths become mm, angles
degrees; a joint's origin keeps the document's ``rpy`` numbers when no fixed joint folds in.

Export (:func:`urdf_from_robot`): a URDF robot's own document with its movable joints' origins
rewritten (``O_doc = F⁻¹ · O_model``, F the fixed joints folded into it, so that those stay as
they are), everything else untouched; any other robot as a generated URDF with one link per
joint frame. Both add two frames: ``observa_tcp`` (the TCP, a fixed child of ``tip_link``) and
``observa_measurement`` (the measurement frame, a fixed child of the base link, at Base⁻¹), so
that the transform of ``observa_tcp`` in ``observa_measurement`` is the robot's FK
``T(q) = Base · A_1 ··· A_n · Tool``; without base and tool, ``tip_link`` in ``base_link`` is
the arm itself.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lxml import etree  # type: ignore[import-untyped]

from core.chain import compile_chain
from core.errors import ModelError
from core.frames import frame_from_transform, transform_from_frame
from core.kinematics import elementary_transform
from core.robot import MIN_AXIS_NORM, Frame, Joint, RobotModel, UrdfSource

#: Largest URDF document accepted, bytes (kinematic URDFs are a few kB; meshes live elsewhere).
MAX_URDF_BYTES = 2_000_000
#: Largest magnitude of a number in a URDF (m or rad): 1e6 m is the API's 1e9 mm bound.
MAX_MAGNITUDE = 1e6
#: URDF lengths are metres, ours mm.
MM_PER_M = 1000.0
#: Frames added on export (see the module docstring).
TCP_LINK = "observa_tcp"
MEASUREMENT_LINK = "observa_measurement"
_MOVABLE = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
_REFUSED = {
    "floating": "a floating joint has 6 degrees of freedom",
    "planar": "a planar joint has 3 degrees of freedom",
}


@dataclass(frozen=True)
class _UrdfJoint:
    """One joint of the document: yourdfpy's reading plus the origin numbers as written."""

    name: str
    type: str
    parent: str
    child: str
    frame: np.ndarray  # (6,) origin x, y, z (mm), rx, ry, rz (degrees)
    axis: np.ndarray  # (3,)
    lower: float | None
    upper: float | None
    mimic: bool


@dataclass(frozen=True)
class _Chain:
    """The serial path from the base link to the tip link: movable joints, each with the fixed
    joints folded into it (``before``, 4 × 4, mm), and the fixed joints after the last one."""

    movable: tuple[_UrdfJoint, ...]
    before: tuple[np.ndarray, ...]
    after: np.ndarray
    base_link: str
    tip_link: str


def _error(message: str, field: str = "urdf") -> ModelError:
    return ModelError(message, field=field)


def _numbers(text: str | None, count: int, where: str, default: str) -> np.ndarray:
    """``count`` finite numbers from an attribute (``default`` when absent)."""
    parts = (default if text is None else text).split()
    try:
        values = np.array([float(p) for p in parts])
    except ValueError:
        raise _error(f"{where}: expected {count} numbers, got {text!r}") from None
    if values.shape != (count,):
        raise _error(f"{where}: expected {count} numbers, got {text!r}")
    if not np.all(np.isfinite(values)):
        raise _error(f"{where}: expected finite numbers, got {text!r}")
    if np.any(np.abs(values) > MAX_MAGNITUDE):
        raise _error(f"{where}: numbers beyond ±{MAX_MAGNITUDE:g} (m, rad), got {text!r}")
    return values


def _finite_or_none(value: object, where: str) -> float | None:
    if value is None:
        return None
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise _error(f"{where}: expected a number, got {value!r}") from None
    if not math.isfinite(out):
        raise _error(f"{where}: expected a finite number, got {value!r}")
    if abs(out) > MAX_MAGNITUDE:
        raise _error(f"{where}: beyond ±{MAX_MAGNITUDE:g} (m, rad), got {value!r}")
    return out


def _attributes(element: etree._Element | None) -> Mapping[str, str]:
    return {} if element is None else element.attrib


def _parse_xml(document: str | bytes) -> etree._Element:
    """The document's root element, parsed strictly and safely."""
    if not isinstance(document, str | bytes):
        raise _error(f"expected the URDF document as text, got {type(document).__name__}")
    try:
        data = document.encode("utf-8") if isinstance(document, str) else document
    except UnicodeError:
        raise _error("the document is not valid Unicode text") from None
    if len(data) > MAX_URDF_BYTES:
        raise _error(
            f"the URDF document has {len(data)} bytes, more than the {MAX_URDF_BYTES} accepted "
            "(MAX_URDF_BYTES); a kinematic URDF needs no inline data"
        )
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False
    )
    try:
        root = etree.fromstring(data, parser)
    except etree.XMLSyntaxError as exc:
        raise _error(f"not well-formed XML: {exc}") from None
    if root.getroottree().docinfo.doctype:
        raise _error("a DOCTYPE is not accepted in a URDF document (entities are refused)")
    if root.tag != "robot":
        raise _error(f"the root element must be <robot>, got <{root.tag}>")
    return root


def _read_joints(root: etree._Element) -> tuple[set[str], dict[str, _UrdfJoint]]:
    """Links and joints of the document (yourdfpy), checked element by element."""
    for k, element in enumerate(root.findall("link")):
        if not element.get("name"):
            raise _error(f"<link> number {k + 1} has no name")
    # What yourdfpy would stumble over (or read as NaN) is checked first, naming the joint.
    numbers: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for k, element in enumerate(root.findall("joint")):
        name = element.get("name")
        if not name:
            raise _error(f"<joint> number {k + 1} has no name")
        if name in numbers:
            raise _error(f"joint {name!r} is defined twice")
        for tag in ("parent", "child"):
            sub = element.find(tag)
            if sub is None or not sub.get("link"):
                raise _error(f"joint {name!r}: <{tag} link=...> is missing")
        where = f"joint {name!r}"
        origin = _attributes(element.find("origin"))
        xyz = _numbers(origin.get("xyz"), 3, f"{where} origin xyz", "0 0 0")
        rpy = _numbers(origin.get("rpy"), 3, f"{where} origin rpy", "0 0 0")
        # URDF's default axis is x (the spec; yourdfpy agrees).
        axis_xyz = _attributes(element.find("axis")).get("xyz")
        axis = _numbers(axis_xyz, 3, f"{where} axis", "1 0 0")
        if np.linalg.norm(axis) < MIN_AXIS_NORM:
            raise _error(f"{where} axis: must not be zero, got {axis_xyz!r}")
        numbers[name] = (np.concatenate([xyz * MM_PER_M, np.degrees(rpy)]), axis)
    import yourdfpy  # type: ignore[import-untyped]  # imported on use: trimesh takes seconds

    try:
        parsed = yourdfpy.URDF.load(
            io.BytesIO(etree.tostring(root)),
            build_scene_graph=False,
            build_collision_scene_graph=False,
            load_meshes=False,
            load_collision_meshes=False,
        )
    except (ValueError, TypeError, KeyError, AttributeError, IndexError) as exc:
        raise _error(f"yourdfpy could not read the document: {exc}") from None
    links: set[str] = set()
    for link in parsed.robot.links:
        if link.name in links:
            raise _error(f"link {link.name!r} is defined twice")
        links.add(link.name)
    joints: dict[str, _UrdfJoint] = {}
    for j in parsed.robot.joints:
        where = f"joint {j.name!r}"
        frame, axis = numbers[j.name]
        limit = j.limit
        joints[j.name] = _UrdfJoint(
            name=j.name,
            type=str(j.type),
            parent=j.parent,
            child=j.child,
            frame=frame,
            axis=axis,
            lower=None if limit is None else _finite_or_none(limit.lower, f"{where} limit lower"),
            upper=None if limit is None else _finite_or_none(limit.upper, f"{where} limit upper"),
            mimic=j.mimic is not None,
        )
    return links, joints


def _serial_chain(
    links: set[str], joints: Mapping[str, _UrdfJoint], base_link: str | None, tip_link: str | None
) -> tuple[list[_UrdfJoint], str, str]:
    """The joints from ``base_link`` to ``tip_link`` in order, checking the tree on the way."""
    parent_joint: dict[str, _UrdfJoint] = {}
    children: dict[str, list[_UrdfJoint]] = {name: [] for name in links}
    for j in joints.values():
        for end in (j.parent, j.child):
            if end not in links:
                raise _error(f"joint {j.name!r} refers to link {end!r}, which is not a <link>")
        if j.child in parent_joint:
            raise _error(
                f"link {j.child!r} is the child of two joints ({parent_joint[j.child].name!r} and "
                f"{j.name!r}); a URDF is a tree"
            )
        parent_joint[j.child] = j
        children[j.parent].append(j)
    roots = sorted(links - set(parent_joint))
    reached: set[str] = set()
    stack = list(roots)
    while stack:
        link = stack.pop()
        reached.add(link)
        stack += [j.child for j in children[link]]
    if reached != links:
        stuck = sorted(links - reached)[0]
        raise _error(
            f"the joints form a cycle through link {stuck!r} (joint "
            f"{parent_joint[stuck].name!r}); a URDF is a tree"
        )
    if base_link is None:
        if len(roots) != 1:
            raise _error(f"the document has {len(roots)} root links {roots}; give base_link")
        base_link = roots[0]
    elif base_link not in links:
        raise _error(f"no link named {base_link!r} in the document", "base_link")
    if tip_link is None:
        link = base_link
        while children[link]:
            if len(children[link]) > 1:
                raise _error(
                    f"the tree branches at link {link!r} (joints "
                    f"{sorted(j.name for j in children[link])}); give tip_link, the link at "
                    "the end of the chain to calibrate",
                    "tip_link",
                )
            link = children[link][0].child
        tip_link = link
    elif tip_link not in links:
        raise _error(f"no link named {tip_link!r} in the document", "tip_link")
    path: list[_UrdfJoint] = []
    link = tip_link
    while link != base_link:
        if link not in parent_joint:
            raise _error(f"link {tip_link!r} is not below base_link {base_link!r}", "tip_link")
        path.append(parent_joint[link])
        link = parent_joint[link].parent
    return path[::-1], base_link, tip_link


def _chain_of(root: etree._Element, base_link: str | None, tip_link: str | None) -> _Chain:
    """The serial chain of a parsed document, fixed joints grouped with their movable joint."""
    links, joints = _read_joints(root)
    path, base_link, tip_link = _serial_chain(links, joints, base_link, tip_link)
    movable: list[_UrdfJoint] = []
    before: list[np.ndarray] = []
    fixed = np.eye(4)
    for j in path:
        if j.type in _REFUSED:
            raise _error(f"joint {j.name!r} is {j.type}: {_REFUSED[j.type]}, not supported")
        if j.mimic:
            raise _error(
                f"joint {j.name!r} has a <mimic>: a joint that follows another is not supported"
            )
        if j.type == "fixed":
            fixed = fixed @ transform_from_frame(j.frame)
        elif j.type in _MOVABLE:
            movable.append(j)
            before.append(fixed)
            fixed = np.eye(4)
        else:
            raise _error(f"joint {j.name!r}: unknown joint type {j.type!r}")
    if not movable:
        raise _error(f"no movable joint between {base_link!r} and {tip_link!r}", "tip_link")
    return _Chain(tuple(movable), tuple(before), fixed, base_link, tip_link)


def _joint(j: _UrdfJoint, before: np.ndarray) -> Joint:
    """Our joint from a URDF movable joint, the fixed joints before it folded into its origin."""
    frame = j.frame if np.array_equal(before, np.eye(4)) else None
    if frame is None:
        frame = frame_from_transform(before @ transform_from_frame(j.frame))
    kind = _MOVABLE[j.type]
    limits: dict[str, float] = {}
    if j.type != "continuous" and j.lower is not None and j.upper is not None:
        scale = MM_PER_M if kind == "prismatic" else 180.0 / math.pi
        limits = {"min": j.lower * scale, "max": j.upper * scale}
    elif kind == "prismatic":
        raise _error(f"joint {j.name!r} is prismatic and needs <limit lower=... upper=...>")
    try:
        return Joint(
            type=kind,
            name=j.name,
            axis=(float(j.axis[0]), float(j.axis[1]), float(j.axis[2])),
            **dict(zip(("x", "y", "z", "rx", "ry", "rz"), (float(v) for v in frame), strict=True)),
            **limits,
        )
    except ModelError as exc:
        raise _error(f"joint {j.name!r}: {exc}") from None


def robot_from_urdf(
    document: str | bytes,
    name: str | None = None,
    base_link: str | None = None,
    tip_link: str | None = None,
    tool: Frame | None = None,
) -> RobotModel:
    """A ``urdf`` robot from the serial chain ``base_link`` → ``tip_link`` of a URDF document.

    Parameters
    ----------
    document : the URDF (XML text, at most :data:`MAX_URDF_BYTES`).
    name : the robot's label (default: the ``<robot name>``).
    base_link, tip_link : the chain's ends (defaults: the root, and the one leaf below it).
    tool : the TCP in the ``tip_link`` frame (mm, degrees; default: ``tip_link`` itself).

    Raises
    ------
    ModelError : naming the element at fault (``field`` ``urdf``, ``base_link`` or ``tip_link``).
    """
    root = _parse_xml(document)
    chain = _chain_of(root, base_link, tip_link)
    tool_t = transform_from_frame(np.array(list((tool or Frame()).to_dict().values())))
    try:
        text = document if isinstance(document, str) else document.decode("utf-8")
    except UnicodeError:
        raise _error("the document must be UTF-8 text (it is kept for export)") from None
    return RobotModel(
        name=name or root.get("name") or "robot",
        convention="urdf",
        joints=tuple(_joint(j, b) for j, b in zip(chain.movable, chain.before, strict=True)),
        base=Frame(),
        tool=Frame(*frame_from_transform(chain.after @ tool_t)),
        urdf=UrdfSource(text, chain.base_link, chain.tip_link),
    )


def load_urdf_file(path: str | Path, **kwargs: object) -> RobotModel:
    """:func:`robot_from_urdf` of a file (keyword arguments as there)."""
    return robot_from_urdf(Path(path).read_bytes(), **kwargs)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------- export
def _fmt(values: np.ndarray) -> str:
    """Numbers as URDF attribute text, exact (shortest repr that reads back the same)."""
    return " ".join(repr(float(v) + 0.0) for v in values)  # + 0.0: no "-0.0"


def _set_origin(element: etree._Element, frame: np.ndarray) -> None:
    """Write ``frame`` (mm, degrees) as the element's ``<origin xyz rpy>`` (m, rad)."""
    origin = element.find("origin")
    if origin is None:
        origin = etree.Element("origin")
        parent = element.find("child")
        parent.addnext(origin)
    origin.set("xyz", _fmt(np.asarray(frame[:3]) / MM_PER_M))
    origin.set("rpy", _fmt(np.radians(frame[3:])))


def _frame_of(frame: Frame) -> np.ndarray:
    return np.array([getattr(frame, k) for k in ("x", "y", "z", "rx", "ry", "rz")])


def _unique(root: etree._Element, name: str, tag: str) -> str:
    taken = {e.get("name") for e in root.findall(tag)}
    out, k = name, 1
    while out in taken:
        k += 1
        out = f"{name}_{k}"
    return out


def _add_fixed(root: etree._Element, parent: str, child: str, transform: np.ndarray) -> None:
    """Append link ``child`` and the fixed joint ``{child}_joint`` from ``parent`` to it."""
    child = _unique(root, child, "link")
    _newline(etree.SubElement(root, "link", name=child))
    joint = etree.SubElement(root, "joint", name=_unique(root, f"{child}_joint", "joint"))
    _newline(joint)
    joint.set("type", "fixed")
    etree.SubElement(joint, "parent", link=parent)
    etree.SubElement(joint, "child", link=child)
    _set_origin(joint, frame_from_transform(transform))


def _newline(element: etree._Element) -> None:
    """One added element per line (the document's own layout is left as it was)."""
    previous = element.getprevious()
    if previous is not None and "\n" not in (previous.tail or ""):
        previous.tail = "\n"
    element.tail = "\n"


def _add_observa_frames(
    root: etree._Element, base_link: str, tip_link: str, base: np.ndarray, tool: np.ndarray
) -> None:
    """The measurement frame (Base⁻¹ in ``base_link``) and the TCP (``tool`` in ``tip_link``)."""
    _add_fixed(root, base_link, MEASUREMENT_LINK, np.linalg.inv(base))
    _add_fixed(root, tip_link, TCP_LINK, tool)


def _serialize(root: etree._Element, pretty: bool = False) -> str:
    return etree.tostring(root, encoding="unicode", pretty_print=pretty) + "\n"


def _patched_document(model: RobotModel) -> str:
    """The robot's own document with its movable joints' origins set to the model's."""
    source = model.urdf
    assert source is not None  # urdf_from_robot's dispatch
    root = _parse_xml(source.document)
    chain = _chain_of(root, source.base_link, source.tip_link)
    if len(chain.movable) != model.n_joints:
        raise _error(
            f"the stored document has {len(chain.movable)} movable joints between "
            f"{source.base_link!r} and {source.tip_link!r}, the robot {model.n_joints}"
        )
    by_name = {e.get("name"): e for e in root.findall("joint")}
    for joint, j, before in zip(model.joints, chain.movable, chain.before, strict=True):
        frame = _frame_of_joint(joint)
        if not np.array_equal(before, np.eye(4)):
            frame = frame_from_transform(np.linalg.inv(before) @ transform_from_frame(frame))
        _set_origin(by_name[j.name], frame)
    tool = np.linalg.inv(chain.after) @ transform_from_frame(_frame_of(model.tool))
    _add_observa_frames(
        root, chain.base_link, chain.tip_link, transform_from_frame(_frame_of(model.base)), tool
    )
    return _serialize(root)


def _frame_of_joint(joint: Joint) -> np.ndarray:
    return np.array([getattr(joint, k) for k in ("x", "y", "z", "rx", "ry", "rz")])


def _generated_document(model: RobotModel) -> str:
    """A URDF of any model from its chain: one link per joint frame.

    Constant elements accumulate into one transform; at joint i's element (value v, axis a)
    the URDF joint's origin is that transform times ``E_a(v)`` and its motion is about / along
    a (``E_a(v + q) = E_a(v) · E_a(q)``); what follows the last joint goes into the TCP frame.
    """
    chain = compile_chain(model)
    values = chain.element_values(model.parameter_vector(chain.names))
    root = etree.Element("robot", name=model.name)
    etree.SubElement(root, "link", name="base_link")
    n_base = 6  # base.x … base.rx lead every chain (core.chain)
    base = np.eye(4)
    for k in range(n_base):
        base = base @ elementary_transform(int(chain.axis[k]), bool(chain.rotation[k]), values[k])
    pending = np.eye(4)
    parent = "base_link"
    for k in range(n_base, len(values)):
        constant = elementary_transform(int(chain.axis[k]), bool(chain.rotation[k]), values[k])
        pending = pending @ constant
        i = int(chain.joint[k])
        if i < 0:
            continue
        spec = model.joints[i]
        child = f"link{i + 1}"
        etree.SubElement(root, "link", name=child)
        element = etree.SubElement(root, "joint", name=spec.name or f"j{i + 1}")
        unlimited = not spec.prismatic and spec.min is None and spec.max is None
        element.set("type", "continuous" if unlimited else spec.type)
        etree.SubElement(element, "parent", link=parent)
        etree.SubElement(element, "child", link=child)
        _set_origin(element, frame_from_transform(pending))
        etree.SubElement(element, "axis", xyz=_fmt(np.eye(3)[int(chain.axis[k])]))
        if not unlimited:
            lo, hi = model.joint_limits_deg()[i]
            scale = 1.0 / MM_PER_M if spec.prismatic else math.pi / 180.0
            etree.SubElement(
                element,
                "limit",
                lower=repr(float(lo * scale)),
                upper=repr(float(hi * scale)),
                effort="0",
                velocity="0",
            )
        pending = np.eye(4)
        parent = child
    _add_observa_frames(root, "base_link", parent, base, pending)
    return _serialize(root, pretty=True)


def urdf_from_robot(model: RobotModel) -> str:
    """A URDF document of ``model`` (module docstring): its own document with the model's joint
    origins written in for a robot imported from a URDF, else a generated one."""
    if model.urdf is not None:
        return _patched_document(model)
    return _generated_document(model)
