"""Joint compliance: the robot bends under its payload (CONVENTIONS.md, "Joint compliance").

A payload of mass m (kg) at a point fixed in the tool frame (``payload_com_mm``, default the TCP)
weighs ``F = m·g·u`` (N), g = 9.81 m/s², u the unit gravity direction in the base frame (default
−z). Its joint torques are the virtual-work map

    τ = J_posᵀ · F                                                      (1)

with J_pos (3 × n, m/rad) the position Jacobian of the loaded point with respect to the joint
readings; the arm's own links, when a mass table is given, add their own term (1) at their
centres of mass. Joint i, of compliance c_i (rad/(N·m)), then turns by

    δq_i = c_i · τ_i(q)                                                 (2)

and the measured TCP is ``T(q + δq)``. This is first order in δq: τ is evaluated at the
commanded q, not at the deflected pose (the change of τ over δq ≈ 1 mrad is ~1e-3 relative).

Error propagation (exact for the model (2)): ``∂p/∂c_i = ∂p/∂q_i(q + δq) · τ_i(q)``          (3)
— joint i's column of the TCP Jacobian (position rows mm/rad, and for a ``pose`` its angular
column, the joint axis) times its torque, stacked per measurement kind like
:func:`core.jacobian.error_propagation`. Every convention (DH family, URDF) is served through
the one chain's joint columns (:func:`core.jacobian.joint_jacobian`). Compliance is defined for
revolute joints only: a prismatic joint has none (its generalized force, the weight along its
axis in N, is still reported by :func:`gravity_torques`).

Units: mm and degrees at the interfaces, radians and rad/(N·m) inside; torques in N·m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from core.errors import MeasurementError, ModelError
from core.jacobian import ErrorPropagation, joint_jacobian, stacked_jacobian
from core.kinematics import forward_kinematics
from core.measurement_set import MeasurementSet
from core.measurements import Noise, check_kinds, row_layout
from core.robot import Frame, RobotModel

#: Standard gravity, m/s² (CONVENTIONS.md).
GRAVITY_M_S2 = 9.81
#: Gravity direction in the base frame unless the robot gives another one (floor mount).
DOWN = (0.0, 0.0, -1.0)
#: Millimetres per metre: Jacobian columns are mm/rad, equation (1) wants m/rad.
MM_PER_M = 1000.0
#: rad/(N·m) per µrad/(N·m), the interface unit of ``j{i}.compliance``.
RAD_PER_MICRORAD = 1e-6


def compliance_names(model: RobotModel) -> list[str]:
    """``j{i}.compliance`` for every joint that can carry one (revolute joints), base to tool."""
    return [f"j{i + 1}.compliance" for i in _revolute(model)]


def _revolute(model: RobotModel) -> list[int]:
    """Indices of the revolute joints (a prismatic joint has no compliance here)."""
    return [i for i, j in enumerate(model.joints) if not j.prismatic]


def _vector3(value: Any, field: str, error: type[ModelError | MeasurementError]) -> np.ndarray:
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise error(f"expected three numbers, got {value!r}", field) from None
    if out.shape != (3,):
        raise error(f"expected three numbers, got shape {out.shape}", field)
    bad = np.flatnonzero(~np.isfinite(out))
    if bad.size:
        raise error(f"expected finite numbers, got {out[bad[0]]}", f"{field}[{bad[0]}]")
    return out


def _mass(value: Any, field: str) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise MeasurementError(f"expected a mass in kg, got {value!r}", field) from None
    if not math.isfinite(out) or out < 0:
        raise MeasurementError(f"expected a finite mass ≥ 0 kg, got {out}", field)
    return out


def gravity_direction(value: Any = DOWN, field: str = "gravity") -> np.ndarray:
    """Unit gravity direction in the base frame, shape (3,), from any nonzero vector."""
    u = _vector3(value, field, ModelError)
    norm = float(np.linalg.norm(u))
    if norm == 0.0:
        raise ModelError("expected a nonzero direction, got (0, 0, 0)", field)
    return u / norm


@dataclass(frozen=True)
class Payload:
    """A payload: ``mass_kg`` ≥ 0 at ``com_mm`` (x, y, z in the tool frame, mm; default the
    TCP), weighing along ``gravity`` (unit vector in the base frame, default −z)."""

    mass_kg: float = 0.0
    com_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: tuple[float, float, float] = DOWN

    def __post_init__(self) -> None:
        object.__setattr__(self, "mass_kg", _mass(self.mass_kg, "payload_kg"))
        com = _vector3(self.com_mm, "payload_com_mm", MeasurementError)
        object.__setattr__(self, "com_mm", tuple(float(v) for v in com))
        object.__setattr__(
            self, "gravity", tuple(float(v) for v in gravity_direction(self.gravity))
        )


@dataclass(frozen=True)
class LinkMass:
    """The weight of link ``link`` (1..n, the body joint ``link`` moves): ``mass_kg`` at
    ``com_mm`` in frame ``link`` (``Base·A_1···A_link``, mm), e.g. a URDF inertial."""

    link: int
    mass_kg: float
    com_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.link, int | np.integer) or self.link < 1:
            raise ModelError(f"expected a link number ≥ 1, got {self.link!r}", "links.link")
        object.__setattr__(self, "link", int(self.link))
        object.__setattr__(self, "mass_kg", _mass(self.mass_kg, f"links[{self.link}].mass_kg"))
        com = _vector3(self.com_mm, f"links[{self.link}].com_mm", ModelError)
        object.__setattr__(self, "com_mm", tuple(float(v) for v in com))


@dataclass(frozen=True)
class Loads:
    """What weighs on the joints at N poses.

    Attributes
    ----------
    mass_kg : array (N,), the payload of each pose, kg.
    com_mm : array (N, 3), its centre of mass in the tool frame, mm.
    gravity : array (3,), unit gravity direction in the base frame.
    links : the arm's own link masses (the same at every pose); empty when not modelled.
    """

    mass_kg: np.ndarray
    com_mm: np.ndarray
    gravity: np.ndarray
    links: tuple[LinkMass, ...] = ()

    @property
    def n_poses(self) -> int:
        """Number of poses N."""
        return int(self.mass_kg.shape[0])

    @property
    def any_weight(self) -> bool:
        """True when something weighs on the arm at some pose."""
        return bool(np.any(self.mass_kg > 0) or any(m.mass_kg > 0 for m in self.links))

    def subset(self, indices: Sequence[int] | np.ndarray) -> Loads:
        """The loads of the poses ``indices``."""
        idx = np.asarray(indices, dtype=int)
        return replace(self, mass_kg=self.mass_kg[idx], com_mm=self.com_mm[idx])


def check_loads(
    payload_kg: Any,
    n_poses: int,
    payload_com_mm: Any = None,
    gravity: Any = DOWN,
    links: Sequence[LinkMass] = (),
) -> Loads:
    """Loads for N poses from one payload or one per pose (the API's ``payload_kg``).

    Parameters
    ----------
    payload_kg : a number or N numbers, kg, each finite and ≥ 0 (else MeasurementError naming
        ``payload_kg[i]``).
    n_poses : N.
    payload_com_mm : None (the TCP), three numbers, or (N, 3), mm in the tool frame.
    gravity : gravity direction in the base frame (any nonzero vector; normalized).
    links : the arm's link masses.
    """
    try:
        mass = np.asarray(payload_kg, dtype=float)
    except (TypeError, ValueError):
        raise MeasurementError(f"expected numbers (kg), got {payload_kg!r}", "payload_kg") from None
    if mass.ndim == 0:
        mass = np.full(n_poses, float(mass))
    if mass.shape != (n_poses,):
        raise MeasurementError(
            f"expected one payload or {n_poses} (one per pose), got shape {mass.shape}",
            "payload_kg",
        )
    bad = np.flatnonzero(~np.isfinite(mass) | (mass < 0))
    if bad.size:
        raise MeasurementError(
            f"expected a finite mass ≥ 0 kg, got {mass[bad[0]]}", f"payload_kg[{bad[0]}]"
        )
    if payload_com_mm is None:
        com = np.zeros((n_poses, 3))
    else:
        try:
            com = np.asarray(payload_com_mm, dtype=float)
        except (TypeError, ValueError):
            raise MeasurementError(
                f"expected x, y, z in mm, got {payload_com_mm!r}", "payload_com_mm"
            ) from None
        if com.shape == (3,):
            com = np.tile(com, (n_poses, 1))
        if com.shape != (n_poses, 3):
            raise MeasurementError(
                f"expected three numbers or ({n_poses}, 3), got shape {com.shape}",
                "payload_com_mm",
            )
        bad_rows = np.argwhere(~np.isfinite(com))
        if bad_rows.size:
            i, k = (int(v) for v in bad_rows[0])
            raise MeasurementError(
                f"expected a finite coordinate, got {com[i, k]}", f"payload_com_mm[{i}][{k}]"
            )
    for m in links:
        if not isinstance(m, LinkMass):
            raise ModelError(f"expected LinkMass entries, got {type(m).__name__}", "links")
    return Loads(mass_kg=mass, com_mm=com, gravity=gravity_direction(gravity), links=tuple(links))


def loads_from_payloads(payloads: Sequence[Payload], links: Sequence[LinkMass] = ()) -> Loads:
    """Loads for N poses from one :class:`Payload` per pose (one gravity direction for all)."""
    if not payloads:
        raise MeasurementError("expected at least one payload", "payload_kg")
    gravity = payloads[0].gravity
    for i, p in enumerate(payloads):
        if p.gravity != gravity:
            raise ModelError(
                f"one gravity direction per robot, got {p.gravity} and {gravity}",
                f"payloads[{i}].gravity",
            )
    return check_loads(
        [p.mass_kg for p in payloads],
        len(payloads),
        [p.com_mm for p in payloads],
        gravity,
        links,
    )


def check_compliance(model: RobotModel, compliance: Any) -> np.ndarray:
    """Joint compliances c as a float array, shape (n,), rad/(N·m); 0 for prismatic joints."""
    try:
        c = np.asarray(compliance, dtype=float)
    except (TypeError, ValueError):
        raise ModelError(
            f"expected {model.n_joints} numbers, got {compliance!r}", "compliance"
        ) from None
    if c.shape != (model.n_joints,):
        raise ModelError(
            f"expected one compliance per joint ({model.n_joints}), got shape {c.shape}",
            "compliance",
        )
    bad = np.flatnonzero(~np.isfinite(c))
    if bad.size:
        raise ModelError(
            f"expected a finite compliance, got {c[bad[0]]}", f"j{bad[0] + 1}.compliance"
        )
    fixed = [i for i in range(model.n_joints) if i not in set(_revolute(model)) and c[i] != 0.0]
    if fixed:
        raise ModelError(
            "compliance is defined for revolute joints only; this joint is prismatic",
            f"j{fixed[0] + 1}.compliance",
        )
    return c


def point_jacobian(
    model: RobotModel, q_deg: np.ndarray, point_mm: np.ndarray, link: int | None = None
) -> np.ndarray:
    """Position Jacobian of a point fixed in a body, w.r.t. the joint readings (mm/rad).

    Parameters
    ----------
    model : the robot.
    q_deg : array, shape (N, n), degrees.
    point_mm : array, shape (3,) or (N, 3), the point in the body's frame, mm.
    link : None for the tool frame (the payload), else 1..n for frame ``Base·A_1···A_link``.

    Returns
    -------
    array, shape (N, 3, n); columns of joints beyond ``link`` are zero (mm/mm for a prismatic
    joint).

    From the frame's own Jacobian (core.jacobian, joint columns: ``∂p/∂q_j`` and the joint's
    angular column ``ω_j``, zero for a prismatic joint): the point ``p + R·d`` has columns
    ``∂p/∂q_j + ω_j × (R·d)``.
    """
    q = model.check_q(q_deg)
    n = model.n_joints
    if link is None:
        body = model
    else:
        if not 1 <= link <= n:
            raise ModelError(f"expected a link in 1..{n}, got {link}", "links.link")
        body = replace(model, joints=model.joints[:link], tool=Frame())
    k = body.n_joints
    blocks, _ = joint_jacobian(body, q[:, :k], orientation=True)
    rot = forward_kinematics(body, q[:, :k])[:, :3, :3]
    d = np.broadcast_to(np.asarray(point_mm, dtype=float), (q.shape[0], 3))
    r = np.einsum("nij,nj->ni", rot, d)  # the point's offset from the frame, base frame, mm
    lever = np.cross(blocks[:, 3:].transpose(0, 2, 1), r[:, None, :]).transpose(0, 2, 1)
    out = np.zeros((q.shape[0], 3, n))
    out[:, :, :k] = blocks[:, :3] + lever
    return out


def gravity_torques(model: RobotModel, q_deg: np.ndarray, loads: Loads) -> np.ndarray:
    """Joint torques of the payload's (and links') weight, equation (1), N·m, shape (N, n).

    Positive τ_i turns joint i in its positive sense (it is the generalized force of the weight
    on q_i: τ_i = ∂(F·p)/∂q_i, the negative gradient of the potential energy); for a prismatic
    joint it is the weight's force along the axis, N.
    """
    q = model.check_q(q_deg)
    if loads.n_poses != q.shape[0]:
        raise MeasurementError(
            f"expected {q.shape[0]} payloads (one per pose), got {loads.n_poses}", "payload_kg"
        )
    tau = np.zeros(q.shape)
    force_dir = GRAVITY_M_S2 * loads.gravity  # N per kg
    # Columns are mm/rad (revolute: → m/rad) or mm/mm (prismatic: dimensionless).
    per_column = np.where(model.prismatic(), 1.0, 1.0 / MM_PER_M)
    if np.any(loads.mass_kg > 0):
        j_point = point_jacobian(model, q, loads.com_mm)
        tau += loads.mass_kg[:, None] * np.einsum("nij,i->nj", j_point, force_dir) * per_column
    for m in loads.links:
        if m.link > model.n_joints:
            raise ModelError(f"expected a link in 1..{model.n_joints}, got {m.link}", "links.link")
        if m.mass_kg > 0:
            j_point = point_jacobian(model, q, np.array(m.com_mm), link=m.link)
            tau += m.mass_kg * np.einsum("nij,i->nj", j_point, force_dir) * per_column
    return tau


def deflection_rad(compliance: np.ndarray, torques: np.ndarray) -> np.ndarray:
    """δq = c · τ, equation (2): (n,) rad/(N·m) times (N, n) N·m → (N, n) rad."""
    return np.asarray(torques) * np.asarray(compliance)[None, :]


def deflected_q_deg(
    model: RobotModel, q_deg: np.ndarray, compliance: Any, loads: Loads
) -> np.ndarray:
    """The joint readings the arm actually holds, ``q + δq``, degrees, shape (N, n)."""
    q = model.check_q(q_deg)
    c = check_compliance(model, compliance)
    if not np.any(c) or not loads.any_weight:
        return q
    # rad → degrees (δq of a prismatic joint is 0: it has no compliance)
    return q + deflection_rad(c, gravity_torques(model, q, loads)) / model.joint_scale()


def deflected_forward_kinematics(
    model: RobotModel, q_deg: np.ndarray, compliance: Any, loads: Loads
) -> np.ndarray:
    """TCP transforms ``T(q + δq)`` under the loads, shape (N, 4, 4), mm (first order, (2))."""
    return forward_kinematics(model, deflected_q_deg(model, q_deg, compliance, loads))


def is_compliance(name: str) -> bool:
    """True for a ``j{i}.compliance`` name."""
    return name.endswith(".compliance")


def compliant_stacked_jacobian(
    model: RobotModel,
    q_deg: np.ndarray,
    compliance: np.ndarray,
    loads: Loads,
    names: Sequence[str],
    row_pose: np.ndarray,
    row_comp: np.ndarray,
    sigma: np.ndarray | None = None,
    torques: np.ndarray | None = None,
) -> np.ndarray:
    """E (m, L) of the deflected model for checked inputs, columns in ``names`` order: a
    geometric name's column at the deflected pose q + δq, a ``j{i}.compliance`` column by
    equation (3) (per rad/(N·m)); rows as :func:`core.jacobian.stacked_jacobian` (whitened by
    ``sigma`` when given; ``torques``: τ (N, n) already computed for this model and these
    loads). Geometric columns neglect ∂τ/∂geometry (relative order c·τ)."""
    names = list(names)
    tau = gravity_torques(model, q_deg, loads) if torques is None else torques
    q_defl = q_deg + deflection_rad(compliance, tau) / model.joint_scale()
    geometric = [k for k, n in enumerate(names) if not is_compliance(n)]
    joint_of = {k: int(n.split(".")[0][1:]) - 1 for k, n in enumerate(names) if is_compliance(n)}
    out = np.empty((row_pose.size, len(names)), order="F")
    if geometric:
        e_g, _ = stacked_jacobian(
            model, q_defl, [names[k] for k in geometric], row_pose, row_comp, sigma
        )
        out[:, geometric] = e_g
    if joint_of:
        blocks, _ = joint_jacobian(model, q_defl, orientation=bool(np.any(row_comp >= 3)))
        joints = list(joint_of.values())
        cols = blocks[row_pose, row_comp][:, joints] * tau[row_pose][:, joints]
        if sigma is not None:
            cols /= sigma[:, None]
        out[:, list(joint_of)] = cols
    return out


def compliance_error_propagation(
    model: RobotModel,
    q_deg: np.ndarray,
    compliance: Any,
    loads: Loads,
    kinds: str | Sequence[str] | np.ndarray = "position",
    parameters: Sequence[str] | None = None,
    compliances: Sequence[str] | None = None,
    noise: Noise | None = None,
) -> ErrorPropagation:
    """E of the deflected model: geometric columns, then compliance columns, equation (3).

    Parameters
    ----------
    model, q_deg : the robot and joint readings (N, n), degrees.
    compliance : array (n,), the model's compliances, rad/(N·m) (the linearization point).
    loads : what weighs at each pose.
    kinds, noise : as :func:`core.jacobian.error_propagation`.
    parameters : geometric column names (default every geometric parameter); may be empty.
    compliances : ``j{i}.compliance`` column names (default :func:`compliance_names`).

    Geometric columns are taken at the deflected pose q + δq (they neglect ∂τ/∂geometry, a
    term of order c·τ relative); compliance columns are joint i's reading column at q + δq
    times τ_i(q), per rad/(N·m).
    """
    q = model.check_q(q_deg)
    c = check_compliance(model, compliance)
    names = list(compliance_names(model) if compliances is None else compliances)
    known = compliance_names(model)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ModelError(
            f"unknown compliance name(s) {unknown}; expected some of {known}", "parameters"
        )
    geometric = model.parameter_names() if parameters is None else list(parameters)
    geometric = model.check_parameter_names(geometric)
    if loads.n_poses != q.shape[0]:
        raise MeasurementError(
            f"expected {q.shape[0]} payloads (one per pose), got {loads.n_poses}", "payload_kg"
        )
    kinds_arr = check_kinds(kinds, q.shape[0])
    row_pose, row_comp = row_layout(kinds_arr)
    sigma = None if noise is None else noise.row_sigma(row_comp)
    all_names = geometric + names
    E = compliant_stacked_jacobian(model, q, c, loads, all_names, row_pose, row_comp, sigma)
    tcp = forward_kinematics(model, deflected_q_deg(model, q, c, loads))
    return ErrorPropagation(
        E=E,
        parameters=tuple(all_names),
        row_pose=row_pose,
        row_component=row_comp,
        kinds=kinds_arr,
        tcp_mm=tcp[:, :3, 3],
        noise=noise,
    )


# ---------------------------------------------------------------------- a robot's own compliance
def model_loads(
    model: RobotModel,
    payload_kg: Any,
    n_poses: int,
    payload_com_mm: Any = None,
    links: Sequence[LinkMass] = (),
) -> Loads:
    """:func:`check_loads` with the robot's gravity direction (−z unless it gives one)."""
    gravity = DOWN if model.gravity is None else model.gravity
    return check_loads(payload_kg, n_poses, payload_com_mm, gravity, links)


def measurement_loads(model: RobotModel, measurements: MeasurementSet) -> Loads:
    """The loads of a measurement set's payloads (``payload_kg``, ``payload_com_mm``)."""
    return model_loads(
        model,
        measurements.payload_kg,
        measurements.n_measurements,
        measurements.payload_com_mm,
    )


def robot_q_deg(model: RobotModel, q_deg: np.ndarray, loads: Loads | None) -> np.ndarray:
    """The joint readings the robot holds under ``loads`` with its own compliances
    (``j{i}.compliance``), degrees, (N, n); ``q`` itself when rigid or unloaded."""
    q = model.check_q(q_deg)
    if loads is None or not model.has_compliance:
        return q
    return deflected_q_deg(model, q, model.compliance_rad(), loads)


def robot_forward_kinematics(
    model: RobotModel, q_deg: np.ndarray, loads: Loads | None
) -> np.ndarray:
    """TCP transforms of the robot under ``loads``, ``T(q + δq)`` with its own compliances,
    shape (N, 4, 4), mm; the rigid FK when it has none."""
    return forward_kinematics(model, robot_q_deg(model, q_deg, loads))


def measurement_jacobian(
    model: RobotModel,
    measurements: MeasurementSet,
    names: Sequence[str],
    noise: Noise | None = None,
) -> np.ndarray:
    """E (m, L) of ``measurements`` for ``names`` (geometric and ``j{i}.compliance``), under
    their payloads when the names or the model call for it, whitened by ``noise`` when given
    (:func:`compliant_stacked_jacobian`; rigid: :func:`core.jacobian.stacked_jacobian`)."""
    q = model.check_q(measurements.q_deg)
    row_pose, row_comp = row_layout(measurements.kinds)
    sigma = None if noise is None else noise.row_sigma(row_comp)
    names = list(names)
    if measurements.has_payload and (model.has_compliance or any(map(is_compliance, names))):
        loads = measurement_loads(model, measurements)
        return compliant_stacked_jacobian(
            model, q, model.compliance_rad(), loads, names, row_pose, row_comp, sigma
        )
    checked = model.check_parameter_names(names)
    return stacked_jacobian(model, q, checked, row_pose, row_comp, sigma)[0]
