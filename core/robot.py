"""Robot models: serial revolute chains in the ``dh_hayati`` and ``mdh`` conventions.

A :class:`RobotModel` holds numbers exactly as CONVENTIONS.md defines them, in interface units
(mm, degrees). The engine works on a flat parameter vector in internal units (mm, radians),
named ``base.x … base.rz``, ``j{i}.theta|d|a|alpha|beta``, ``tool.x … tool.rz``;
:meth:`RobotModel.parameter_vector` and :meth:`RobotModel.with_parameters` convert between them.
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

CONVENTIONS = CONVENTION_NAMES
FRAME_FIELDS = ("x", "y", "z", "rx", "ry", "rz")
JOINT_FIELDS = ("theta", "d", "a", "alpha", "beta")
#: Fields that are angles (stored in degrees, radians inside the engine).
ANGLE_FIELDS = frozenset({"theta", "alpha", "beta", "rx", "ry", "rz"})
#: A joint's compliance (CONVENTIONS.md): µrad/(N·m) in the model, rad/(N·m) inside the engine.
COMPLIANCE_FIELD = "compliance"
#: rad/(N·m) per µrad/(N·m).
RAD_PER_MICRORAD = 1e-6


def _finite(value: Any, where: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"expected a number, got {value!r}", field=where) from None
    if not math.isfinite(out):
        raise ModelError(f"expected a finite number, got {out}", field=where)
    return out


def _shown(key: str, value: float) -> float:
    """Internal value → model units (degrees for angles, µrad/(N·m) for compliance)."""
    if key == COMPLIANCE_FIELD:
        return value / RAD_PER_MICRORAD
    return math.degrees(value) if key in ANGLE_FIELDS else value


def _direction(value: Any, where: str) -> tuple[float, float, float]:
    """A nonzero 3-vector, normalized (a gravity direction)."""
    if isinstance(value, str) or not isinstance(value, Sequence | np.ndarray) or len(value) != 3:
        raise ModelError(f"expected three numbers (a direction), got {value!r}", field=where)
    vec = [_finite(v, f"{where}[{i}]") for i, v in enumerate(value)]
    norm = math.sqrt(sum(v * v for v in vec))
    if norm == 0.0:
        raise ModelError("expected a nonzero direction, got (0, 0, 0)", field=where)
    return (vec[0] / norm, vec[1] / norm, vec[2] / norm)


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


@dataclass(frozen=True)
class Joint:
    """One revolute joint: ``theta, d, a, alpha, beta`` (degrees, mm), limits in degrees, and
    its ``compliance`` (µrad per N·m of the torque it carries; 0: rigid; core.compliance)."""

    theta: float = 0.0
    d: float = 0.0
    a: float = 0.0
    alpha: float = 0.0
    beta: float = 0.0
    min: float | None = None
    max: float | None = None
    compliance: float = 0.0

    def __post_init__(self) -> None:
        for name in (*JOINT_FIELDS, COMPLIANCE_FIELD):
            object.__setattr__(self, name, _finite(getattr(self, name), name))
        for name in ("min", "max"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _finite(value, name))
        if self.min is not None and self.max is not None and self.min > self.max:
            raise ModelError(
                f"joint limits: min ({self.min}) is greater than max ({self.max})", field="min"
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "joint") -> Joint:
        """Build from ``{"theta", "d", "a", "alpha", "beta"?, "min"?, "max"?, "compliance"?}``."""
        if not isinstance(data, Mapping):
            raise ModelError(f"expected an object, got {type(data).__name__}", field=where)
        allowed = set(JOINT_FIELDS) | {"min", "max", COMPLIANCE_FIELD}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise ModelError(f"unknown field(s) {unknown}; expected {sorted(allowed)}", field=where)
        values: dict[str, Any] = {}
        for k, v in data.items():
            if k in ("min", "max", COMPLIANCE_FIELD) and v is None:
                continue
            values[k] = _finite(v, f"{where}.{k}")
        try:
            return cls(**values)
        except ModelError as exc:
            raise ModelError(
                exc.message, field=f"{where}.{exc.field}" if exc.field else where
            ) from None

    def to_dict(self) -> dict[str, float | None]:
        """Joint fields in degrees and mm, compliance in µrad/(N·m); limits only when set."""
        out: dict[str, float | None] = {k: getattr(self, k) for k in JOINT_FIELDS}
        if self.min is not None:
            out["min"] = self.min
        if self.max is not None:
            out["max"] = self.max
        out[COMPLIANCE_FIELD] = self.compliance
        return out


@dataclass(frozen=True)
class RobotModel:
    """A serial revolute robot ``T(q) = Base · A_1(q_1) ··· A_n(q_n) · Tool`` (CONVENTIONS.md).

    ``gravity`` is the direction of gravity in the base frame (three numbers, normalized) when
    the robot is not floor-mounted (wall, ceiling); None means −z (core.compliance).
    """

    name: str
    convention: str
    joints: tuple[Joint, ...]
    base: Frame = field(default_factory=Frame)
    tool: Frame = field(default_factory=Frame)
    gravity: tuple[float, float, float] | None = None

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
            if self.convention == "mdh" and joint.beta != 0.0:
                raise ModelError(
                    f"must be 0 in the 'mdh' convention, got {joint.beta}",
                    field=f"joints[{i}].beta",
                )
        if self.gravity is not None:
            object.__setattr__(self, "gravity", _direction(self.gravity, "gravity"))

    # ------------------------------------------------------------------ construction and I/O
    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RobotModel:
        """Build from the API's ``Robot`` shape (CONVENTIONS.md units)."""
        if not isinstance(data, Mapping):
            raise ModelError(f"expected an object, got {type(data).__name__}", field="robot")
        joints = data.get("joints")
        if not isinstance(joints, Sequence) or isinstance(joints, str):
            raise ModelError("expected a list of joints", field="joints")
        return cls(
            name=str(data.get("name", "robot")),
            convention=str(data.get("convention", "")),
            joints=tuple(Joint.from_dict(j, f"joints[{i}]") for i, j in enumerate(joints)),
            base=Frame.from_dict(data.get("base"), "base"),
            tool=Frame.from_dict(data.get("tool"), "tool"),
            gravity=data.get("gravity"),
        )

    def to_dict(self) -> dict[str, Any]:
        """The API's ``Robot`` shape (mm, degrees); ``gravity`` only when given."""
        out: dict[str, Any] = {
            "name": self.name,
            "convention": self.convention,
            "joints": [j.to_dict() for j in self.joints],
            "base": self.base.to_dict(),
            "tool": self.tool.to_dict(),
        }
        if self.gravity is not None:
            out["gravity"] = list(self.gravity)
        return out

    # ------------------------------------------------------------------ parameters
    @property
    def n_joints(self) -> int:
        """Number of joints n."""
        return len(self.joints)

    def joint_fields(self) -> tuple[str, ...]:
        """The geometric joint parameters of this convention (``beta`` only in ``dh_hayati``)."""
        return JOINT_FIELDS if self.convention == "dh_hayati" else JOINT_FIELDS[:4]

    def parameter_names(self) -> list[str]:
        """Every geometric parameter, in engine order: base, joints 1..n, tool."""
        names = [f"base.{k}" for k in FRAME_FIELDS]
        for i in range(1, self.n_joints + 1):
            names += [f"j{i}.{k}" for k in self.joint_fields()]
        names += [f"tool.{k}" for k in FRAME_FIELDS]
        return names

    def compliance_names(self) -> list[str]:
        """``j{i}.compliance`` of every joint, base to tool (not in :meth:`parameter_names`:
        they are not geometric; :meth:`parameter_vector` and :meth:`with_parameters` take them)."""
        return [f"j{i}.{COMPLIANCE_FIELD}" for i in range(1, self.n_joints + 1)]

    def compliance_rad(self) -> np.ndarray:
        """Joint compliances in rad/(N·m), shape (n,)."""
        return np.array([j.compliance for j in self.joints]) * RAD_PER_MICRORAD

    @property
    def has_compliance(self) -> bool:
        """True when some joint has a nonzero compliance."""
        return any(j.compliance != 0.0 for j in self.joints)

    def parameter_vector(self, names: Sequence[str] | None = None) -> np.ndarray:
        """Values of ``names`` (default: all geometric) in internal units: mm, radians and
        rad/(N·m) for ``j{i}.compliance``, shape (L,)."""
        names = self.parameter_names() if names is None else list(names)
        return np.array([self._get(n) for n in names], dtype=float)

    def with_parameters(self, names: Sequence[str], values: np.ndarray) -> RobotModel:
        """A copy with ``names`` set to ``values`` (internal units: mm, radians, rad/(N·m))."""
        values = np.asarray(values, dtype=float)
        if values.shape != (len(names),):
            raise ModelError(f"expected shape ({len(names)},), got {values.shape}", field="values")
        joints = [dict(j.__dict__) for j in self.joints]
        base, tool = self.base.to_dict(), self.tool.to_dict()
        for name, value in zip(names, values, strict=True):
            owner, key = self._split(name)
            shown = _shown(key, float(value))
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

    def check_parameter_names(
        self, names: Sequence[str], where: str = "parameters", compliance: bool = False
    ) -> list[str]:
        """Return ``names`` as a list, raising :class:`ModelError` on unknown or repeated ones;
        ``j{i}.compliance`` names are known only with ``compliance=True``."""
        known = set(self.parameter_names())
        if compliance:
            known |= set(self.compliance_names())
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
        keys = (*self.joint_fields(), COMPLIANCE_FIELD)
        if owner.startswith("j") and owner[1:].isdigit() and key in keys:
            index = int(owner[1:]) - 1
            if 0 <= index < self.n_joints:
                return index, key
        raise ModelError(f"unknown parameter name {name!r}", field="parameters")

    def _get(self, name: str) -> float:
        owner, key = self._split(name)
        holder = self.base if owner == "base" else self.tool if owner == "tool" else None
        value = getattr(holder if holder is not None else self.joints[cast(int, owner)], key)
        if key == COMPLIANCE_FIELD:
            return float(value) * RAD_PER_MICRORAD
        return math.radians(value) if key in ANGLE_FIELDS else float(value)

    # ------------------------------------------------------------------ joint readings
    def joint_limits_deg(self) -> np.ndarray:
        """Joint limits, shape (n, 2), degrees; a missing limit is ±180."""
        lo = [-180.0 if j.min is None else j.min for j in self.joints]
        hi = [180.0 if j.max is None else j.max for j in self.joints]
        return np.column_stack([lo, hi])

    def check_q(self, q_deg: Any, where: str = "q") -> np.ndarray:
        """Coerce joint readings to float64, shape (N, n), degrees; names the problem if bad."""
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
                f"expected a finite angle, got {q[pose, joint]}", field=f"{where}[{pose}][{joint}]"
            )
        return q


def _examples() -> dict[str, Any]:
    text = resources.files("core.data").joinpath("examples.json").read_text(encoding="utf-8")
    return json.loads(text)


def example_names() -> list[str]:
    """Names of the built-in example robots (each has a ``nominal`` and a ``real`` model)."""
    return sorted(_examples())


def load_example(name: str = "seed", variant: str = "nominal") -> RobotModel:
    """A built-in example robot: ``variant`` is ``"nominal"`` or ``"real"`` (the simulated truth).

    ``"seed"`` is the seed paper's robot with an axial-offset wrist (Table 1, CONVENTIONS.md).
    """
    examples = _examples()
    if name not in examples:
        raise ModelError(
            f"unknown example robot {name!r}; expected one of {sorted(examples)}", field="name"
        )
    if variant not in ("nominal", "real"):
        raise ModelError(f"expected 'nominal' or 'real', got {variant!r}", field="variant")
    return RobotModel.from_dict(examples[name][variant])
