"""Robot models: serial chains of revolute and prismatic joints in the ``dh``, ``dh_hayati``,
``mdh`` and ``urdf`` conventions (CONVENTIONS.md).

A :class:`RobotModel` holds numbers exactly as CONVENTIONS.md defines them, in interface units
(mm, degrees). The engine works on a flat parameter vector in internal units (mm, radians),
named ``base.x … base.rz``, ``j{i}.theta|d|a|alpha|beta`` (DH family) or ``j{i}.x … j{i}.rz``
(URDF joint origins), ``tool.x … tool.rz``; :meth:`RobotModel.parameter_vector` and
:meth:`RobotModel.with_parameters` convert between them. Joint readings are degrees for
revolute joints and mm for prismatic ones; :meth:`RobotModel.q_internal` makes them rad / mm.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from typing import Any, cast

import numpy as np

from core.errors import ModelError
from core.vocabulary import CONVENTION_NAMES

CONVENTIONS = CONVENTION_NAMES  # dh_hayati, mdh, dh, urdf
#: Conventions whose joints are described by DH link parameters.
DH_CONVENTIONS = ("dh_hayati", "mdh", "dh")
JOINT_TYPES = ("revolute", "prismatic")
FRAME_FIELDS = ("x", "y", "z", "rx", "ry", "rz")
JOINT_FIELDS = ("theta", "d", "a", "alpha", "beta")
#: A URDF joint's error parameters: its origin frame (CONVENTIONS.md, ``urdf``).
URDF_FIELDS = FRAME_FIELDS
#: Fields that are angles (stored in degrees, radians inside the engine).
ANGLE_FIELDS = frozenset({"theta", "alpha", "beta", "rx", "ry", "rz"})
#: A URDF joint axis shorter than this is not a direction.
MIN_AXIS_NORM = 1e-9
_DEFAULT_AXIS = (0.0, 0.0, 1.0)


def _finite(value: Any, where: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"expected a number, got {value!r}", field=where) from None
    if not math.isfinite(out):
        raise ModelError(f"expected a finite number, got {out}", field=where)
    return out


@dataclass(frozen=True)
class Frame:
    """A frame ``Trans(x, y, z) · Rz(rz) · Ry(ry) · Rx(rx)``; lengths in mm, angles in degrees."""

    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0

    def __post_init__(self) -> None:
        for name in FRAME_FIELDS:
            object.__setattr__(self, name, _finite(getattr(self, name), name))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, where: str = "frame") -> Frame:
        """Build from ``{"x", …, "rz"}`` (missing keys are 0); unknown keys are rejected."""
        data = dict(data or {})
        unknown = sorted(set(data) - set(FRAME_FIELDS))
        if unknown:
            raise ModelError(
                f"unknown field(s) {unknown}; expected {list(FRAME_FIELDS)}", field=where
            )
        return cls(**{k: _finite(v, f"{where}.{k}") for k, v in data.items()})

    def to_dict(self) -> dict[str, float]:
        """``{"x", "y", "z", "rx", "ry", "rz"}`` in mm and degrees."""
        return {k: getattr(self, k) for k in FRAME_FIELDS}


def _axis(value: Any, where: str) -> tuple[float, float, float]:
    """A unit 3-vector from three finite numbers (normalized), naming ``where`` if bad."""
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray) or len(value) != 3:
        raise ModelError(f"expected three numbers [x, y, z], got {value!r}", field=where)
    vec = np.array([_finite(v, f"{where}[{k}]") for k, v in enumerate(value)])
    norm = float(np.linalg.norm(vec))
    if norm < MIN_AXIS_NORM:
        raise ModelError(f"the joint axis must not be zero, got {list(vec)}", field=where)
    unit = vec / norm
    return (float(unit[0]), float(unit[1]), float(unit[2]))


@dataclass(frozen=True)
class Joint:
    """One joint. ``type`` is ``"revolute"`` (reading in degrees) or ``"prismatic"`` (mm).

    DH family: link parameters ``theta, d, a, alpha, beta`` (degrees, mm). URDF: the origin
    frame ``x, y, z, rx, ry, rz`` (mm, degrees; ``Trans · Rz · Ry · Rx``) and the unit ``axis``
    in the joint frame; ``name`` keeps the URDF joint's name. Limits ``min, max`` are in the
    joint's unit (degrees or mm); a prismatic joint needs both.
    """

    theta: float = 0.0
    d: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    min: float | None = None
    max: float | None = None
    type: str = "revolute"
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    rx: float = 0.0
    ry: float = 0.0
    rz: float = 0.0
    axis: tuple[float, float, float] = _DEFAULT_AXIS
    name: str | None = None

    def __post_init__(self) -> None:
        for name in JOINT_FIELDS + URDF_FIELDS:
            object.__setattr__(self, name, _finite(getattr(self, name), name))
        for name in ("min", "max"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _finite(value, name))
        if self.type not in JOINT_TYPES:
            raise ModelError(
                f"expected one of {list(JOINT_TYPES)}, got {self.type!r}", field="type"
            )
        object.__setattr__(self, "axis", _axis(self.axis, "axis"))
        if self.name is not None and not isinstance(self.name, str):
            raise ModelError(f"expected a string, got {self.name!r}", field="name")
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ModelError(
                f"joint limits: min ({self.min}) is greater than max ({self.max})", field="min"
            )
        if self.prismatic and (self.min is None or self.max is None):
            raise ModelError("a prismatic joint needs both limits, min and max (mm)", field="min")

    @property
    def prismatic(self) -> bool:
        """True when the joint translates (reading in mm)."""
        return self.type == "prismatic"

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "joint") -> Joint:
        """Build from ``{"type"?, "theta", "d", "a", "alpha", "beta"?, "min"?, "max"?}`` or,
        for URDF joints, ``{"type"?, "name"?, "x", …, "rz", "axis"?, "min"?, "max"?}``."""
        if not isinstance(data, Mapping):
            raise ModelError(f"expected an object, got {type(data).__name__}", field=where)
        allowed = set(JOINT_FIELDS) | set(URDF_FIELDS) | {"min", "max", "type", "axis", "name"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ModelError(f"unknown field(s) {unknown}; expected {sorted(allowed)}", field=where)
        values: dict[str, Any] = {}
        for k, v in data.items():
            if k in ("min", "max", "name", "axis") and v is None:
                continue
            if k == "type":
                values[k] = v
            elif k == "name":
                values[k] = v if isinstance(v, str) else str(v)
            elif k == "axis":
                values[k] = _axis(v, f"{where}.axis")
            else:
                values[k] = _finite(v, f"{where}.{k}")
        try:
            return cls(**values)
        except ModelError as exc:
            raise ModelError(
                exc.message, field=f"{where}.{exc.field}" if exc.field else where
            ) from None

    def to_dict(self, convention: str = "dh_hayati") -> dict[str, Any]:
        """The API's Joint shape for ``convention`` (degrees and mm); limits only when set."""
        out: dict[str, Any] = {"type": self.type}
        if convention == "urdf":
            if self.name is not None:
                out["name"] = self.name
            out.update({k: getattr(self, k) for k in URDF_FIELDS})
            out["axis"] = list(self.axis)
        else:
            out.update({k: getattr(self, k) for k in JOINT_FIELDS})
        if self.min is not None:
            out["min"] = self.min
        if self.max is not None:
            out["max"] = self.max
        return out


@dataclass(frozen=True)
class UrdfSource:
    """Where a URDF robot came from: the document (kept whole, for export) and the chain's ends."""

    document: str
    base_link: str
    tip_link: str


@dataclass(frozen=True)
class RobotModel:
    """A serial robot ``T(q) = Base · A_1(q_1) ··· A_n(q_n) · Tool`` (CONVENTIONS.md).

    ``urdf`` is set for robots imported from a URDF (convention ``urdf``): the document and the
    chain's ``base_link``/``tip_link``, kept for export (:mod:`core.urdf`).
    """

    name: str
    convention: str
    joints: tuple[Joint, ...]
    base: Frame = field(default_factory=Frame)
    tool: Frame = field(default_factory=Frame)
    urdf: UrdfSource | None = None

    def __post_init__(self) -> None:
        if self.convention not in CONVENTIONS:
            raise ModelError(
                f"unknown convention {self.convention!r}; expected one of {list(CONVENTIONS)}",
                field="convention",
            )
        object.__setattr__(self, "joints", tuple(self.joints))
        if len(self.joints) == 0:
            raise ModelError("a robot needs at least one joint", field="joints")
        for i, joint in enumerate(self.joints):
            if not isinstance(joint, Joint):
                raise ModelError(
                    f"expected a Joint, got {type(joint).__name__}", field=f"joints[{i}]"
                )
            self._check_joint_family(i, joint)
        if self.urdf is not None and self.convention != "urdf":
            raise ModelError(
                f"a URDF document belongs to a 'urdf' robot, not {self.convention!r}",
                field="urdf",
            )

    def _check_joint_family(self, i: int, joint: Joint) -> None:
        """Only the fields of this convention may be set (the others keep their defaults)."""
        if self.convention in ("mdh", "dh") and joint.beta != 0.0:
            raise ModelError(
                f"must be 0 in the {self.convention!r} convention, got {joint.beta}",
                field=f"joints[{i}].beta",
            )
        if self.convention == "urdf":
            foreign = [k for k in JOINT_FIELDS if getattr(joint, k) != 0.0]
        else:
            foreign = [k for k in URDF_FIELDS if getattr(joint, k) != 0.0]
            if joint.axis != _DEFAULT_AXIS:
                foreign.append("axis")
        if foreign:
            raise ModelError(
                f"not a field of a {self.convention!r} joint (DH conventions use "
                f"{list(JOINT_FIELDS)}, 'urdf' {list(URDF_FIELDS) + ['axis']})",
                field=f"joints[{i}].{foreign[0]}",
            )

    # ------------------------------------------------------------------ construction and I/O
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RobotModel:
        """Build from the API's ``Robot`` shape (CONVENTIONS.md units)."""
        if not isinstance(data, Mapping):
            raise ModelError(f"expected an object, got {type(data).__name__}", field="robot")
        joints = data.get("joints")
        if not isinstance(joints, Sequence) or isinstance(joints, str):
            raise ModelError("expected a list of joints", field="joints")
        source = None
        if data.get("urdf") is not None:
            texts: list[str] = []
            for key in ("urdf", "base_link", "tip_link"):
                text = data.get(key)
                if not isinstance(text, str):
                    raise ModelError(f"expected a string, got {text!r}", field=key)
                texts.append(text)
            source = UrdfSource(*texts)
        return cls(
            name=str(data.get("name", "robot")),
            convention=str(data.get("convention", "")),
            joints=tuple(Joint.from_dict(j, f"joints[{i}]") for i, j in enumerate(joints)),
            base=Frame.from_dict(data.get("base"), "base"),
            tool=Frame.from_dict(data.get("tool"), "tool"),
            urdf=source,
        )

    def to_dict(self) -> dict[str, Any]:
        """The API's ``Robot`` shape (mm, degrees)."""
        out: dict[str, Any] = {
            "name": self.name,
            "convention": self.convention,
            "joints": [j.to_dict(self.convention) for j in self.joints],
            "base": self.base.to_dict(),
            "tool": self.tool.to_dict(),
        }
        if self.urdf is not None:
            out.update(
                urdf=self.urdf.document, base_link=self.urdf.base_link, tip_link=self.urdf.tip_link
            )
        return out

    # ------------------------------------------------------------------ parameters
    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return len(self.joints)

    def joint_fields(self) -> tuple[str, ...]:
        """The geometric joint parameters of this convention (``beta`` only in ``dh_hayati``;
        a URDF joint's origin frame ``x … rz``)."""
        if self.convention == "urdf":
            return URDF_FIELDS
        return JOINT_FIELDS if self.convention == "dh_hayati" else JOINT_FIELDS[:4]

    def parameter_names(self) -> list[str]:
        """Every geometric parameter, in engine order: base, joints 1..n, tool."""
        names = [f"base.{k}" for k in FRAME_FIELDS]
        for i in range(1, self.n_joints + 1):
            names += [f"j{i}.{k}" for k in self.joint_fields()]
        names += [f"tool.{k}" for k in FRAME_FIELDS]
        return names

    def parameter_vector(self, names: Sequence[str] | None = None) -> np.ndarray:
        """Values of ``names`` (default: all) in internal units: mm and radians, shape (L,)."""
        names = self.parameter_names() if names is None else list(names)
        return np.array([self._get(n) for n in names], dtype=float)

    def with_parameters(self, names: Sequence[str], values: np.ndarray) -> RobotModel:
        """A copy with ``names`` set to ``values`` (internal units: mm, radians)."""
        values = np.asarray(values, dtype=float)
        if values.shape != (len(names),):
            raise ModelError(f"expected shape ({len(names)},), got {values.shape}", field="values")
        joints = [dict(j.__dict__) for j in self.joints]
        base, tool = self.base.to_dict(), self.tool.to_dict()
        for name, value in zip(names, values, strict=True):
            owner, key = self._split(name)
            shown = math.degrees(value) if key in ANGLE_FIELDS else float(value)
            if owner == "base":
                base[key] = shown
            elif owner == "tool":
                tool[key] = shown
            else:
                joints[cast(int, owner)][key] = shown
        return replace(
            self,
            joints=tuple(Joint(**j) for j in joints),
            base=Frame(**base),
            tool=Frame(**tool),
        )

    def check_parameter_names(self, names: Sequence[str], where: str = "parameters") -> list[str]:
        """Return ``names`` as a list, raising :class:`ModelError` on unknown or repeated ones."""
        known = set(self.parameter_names())
        names = list(names)
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ModelError(
                f"unknown parameter name(s) {unknown} for this {self.convention} robot "
                f"with {self.n_joints} joints (e.g. 'j1.theta', 'tool.x')",
                field=where,
            )
        repeated = sorted({n for n in names if names.count(n) > 1})
        if repeated:
            raise ModelError(f"parameter name(s) given more than once: {repeated}", field=where)
        return names

    def _split(self, name: str) -> tuple[int | str, str]:
        owner, _, key = name.partition(".")
        if owner in ("base", "tool") and key in FRAME_FIELDS:
            return owner, key
        if owner.startswith("j") and owner[1:].isdigit() and key in self.joint_fields():
            index = int(owner[1:]) - 1
            if 0 <= index < self.n_joints:
                return index, key
        raise ModelError(f"unknown parameter name {name!r}", field="parameters")

    def _get(self, name: str) -> float:
        owner, key = self._split(name)
        holder = self.base if owner == "base" else self.tool if owner == "tool" else None
        value = getattr(holder if holder is not None else self.joints[cast(int, owner)], key)
        return math.radians(value) if key in ANGLE_FIELDS else float(value)

    # ------------------------------------------------------------------ joint readings
    def prismatic(self) -> np.ndarray:
        """Shape (n,) bool: which joints translate (readings in mm, not degrees)."""
        return np.array([j.prismatic for j in self.joints], dtype=bool)

    def joint_scale(self) -> np.ndarray:
        """Shape (n,): internal units per interface unit of each joint reading (π/180 for a
        revolute joint, degrees → rad; 1 for a prismatic one, mm)."""
        return np.where(self.prismatic(), 1.0, math.pi / 180.0)

    def q_internal(self, q: np.ndarray) -> np.ndarray:
        """Joint readings (N, n) from interface units (degrees / mm) to the engine's (rad / mm)."""
        return np.asarray(q, dtype=float) * self.joint_scale()

    def joint_limits_deg(self) -> np.ndarray:
        """Joint limits, shape (n, 2), in each joint's unit (degrees; mm for a prismatic joint,
        which always has both); a missing revolute limit is ±180."""
        lo = [-180.0 if j.min is None else j.min for j in self.joints]
        hi = [180.0 if j.max is None else j.max for j in self.joints]
        return np.column_stack([lo, hi])

    def check_q(self, q_deg: Any, where: str = "q") -> np.ndarray:
        """Coerce joint readings to float64, shape (N, n), degrees (mm for prismatic joints);
        names the problem if bad."""
        try:
            q = np.asarray(q_deg, dtype=float)
        except (TypeError, ValueError):
            raise ModelError(f"expected numbers, shape (N, {self.n_joints})", field=where) from None
        if q.ndim == 1:
            q = q[None, :]
        if q.ndim != 2 or q.shape[1] != self.n_joints:
            raise ModelError(
                f"expected {self.n_joints} joint values per pose (the robot has "
                f"{self.n_joints} joints), got shape {q.shape}",
                field=where,
            )
        bad = ~np.isfinite(q)
        if bad.any():
            pose, joint = (int(v) for v in np.argwhere(bad)[0])
            raise ModelError(
                f"expected a finite joint value, got {q[pose, joint]}",
                field=f"{where}[{pose}][{joint}]",
            )
        return q


def _examples() -> dict[str, Any]:
    text = resources.files("core.data").joinpath("examples.json").read_text(encoding="utf-8")
    return json.loads(text)


def example_names() -> list[str]:
    """Names of the built-in example robots (each has a ``nominal`` and a ``real`` model)."""
    return sorted(_examples())


#: Fixed random errors of the simulated 'real' variant of a URDF example (σ per parameter).
URDF_EXAMPLE_ERRORS = {"mm": 0.5, "deg": 0.1}


def _with_fixed_errors(model: RobotModel, seed: int) -> RobotModel:
    """``model`` with reproducible random errors on every parameter (URDF_EXAMPLE_ERRORS)."""
    rng = np.random.default_rng(seed)
    names = model.parameter_names()
    angular = np.array([n.split(".", 1)[1] in ANGLE_FIELDS for n in names])
    sigma = np.where(angular, math.radians(URDF_EXAMPLE_ERRORS["deg"]), URDF_EXAMPLE_ERRORS["mm"])
    values = model.parameter_vector(names) + sigma * rng.standard_normal(len(names))
    return model.with_parameters(names, values)


def load_example(name: str = "seed", variant: str = "nominal") -> RobotModel:
    """A built-in example robot: ``variant`` is ``"nominal"`` or ``"real"`` (the simulated truth).

    ``"seed"`` is the seed paper's robot with an axial-offset wrist (Table 1, CONVENTIONS.md).
    URDF examples (``ur10_urdf``, ``puma560_track``, ``iiwa14``) are read from their shipped
    documents; their 'real' variant has fixed random errors (URDF_EXAMPLE_ERRORS).
    """
    examples = _examples()
    if name not in examples:
        raise ModelError(
            f"unknown example robot {name!r}; expected one of {sorted(examples)}", field="name"
        )
    if variant not in ("nominal", "real"):
        raise ModelError(f"expected 'nominal' or 'real', got {variant!r}", field="variant")
    entry = examples[name]
    if "urdf" in entry:
        from core.urdf import robot_from_urdf  # core.urdf builds on this module

        document = resources.files("core.data").joinpath(entry["urdf"]).read_text("utf-8")
        model = robot_from_urdf(
            document,
            name=f"{name}-{variant}",
            tip_link=entry.get("tip_link"),
            tool=Frame.from_dict(entry.get("tool"), "tool"),
        )
        return _with_fixed_errors(model, entry["real_seed"]) if variant == "real" else model
    return RobotModel.from_dict(entry[variant])
