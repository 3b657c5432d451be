"""Shapes shared by every resource (API.md): Frame, Joint, Robot, Pose, Noise, Indices."""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.responses import finite_or_none
from core.observability import Indices as CoreIndices

# The closed word sets are core's (core.vocabulary), re-exported for the schemas; never copied.
from core.vocabulary import Convention, Criterion, Measure, Method, RobustLoss  # noqa: F401

#: A finite JSON number (NaN, ±∞, strings and booleans are refused with a 422 naming the field).
#: Magnitudes are bounded (1e9) so that no product of them overflows to ∞ in the engine.
Number = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=-1e9, le=1e9)]
#: A payload mass, kg: finite and ≥ 0 (a negative or NaN payload is a 422 naming the field).
PayloadKg = Annotated[float, Field(strict=True, allow_inf_nan=False, ge=0, le=1e6)]
#: What an id of a stored item may be (also the pattern of form fields holding one).
IDENTIFIER_PATTERN = r"^[A-Za-z0-9_.:-]+$"
Identifier = Annotated[
    str,
    Field(min_length=1, max_length=64, pattern=IDENTIFIER_PATTERN),
]
#: A pose or measurement id: any text (it never appears in a URL).
PoseId = Annotated[str, Field(min_length=1, max_length=128)]
ParameterName = Annotated[str, Field(min_length=1, max_length=32, examples=["j2.a"])]


class Strict(BaseModel):
    """Base of request shapes: unknown fields and non-finite numbers are refused."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def with_example(build: Callable[[], dict[str, Any]]) -> ConfigDict:
    """Model config whose JSON schema carries ``build()`` as its example (built lazily)."""

    def extra(schema: dict[str, Any], _cls: type) -> None:
        schema["examples"] = [build()]

    return ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra=extra)


@lru_cache(maxsize=1)
def seed_robot() -> dict[str, Any]:
    """The seed paper's nominal robot in the API's Robot shape (the worked examples' robot)."""
    from core.robot import load_example

    return load_example("seed").to_dict()


#: Joint readings (degrees) of eight well-spread poses of the seed's robot, for examples.
EXAMPLE_Q: tuple[tuple[float, ...], ...] = (
    (0.0, 10.0, 20.0, 0.0, 30.0, 0.0),
    (45.0, -20.0, 35.0, 60.0, -40.0, 90.0),
    (-60.0, 30.0, -25.0, -90.0, 50.0, -45.0),
    (120.0, -45.0, 60.0, 30.0, 70.0, 135.0),
    (-135.0, 60.0, -70.0, 150.0, -60.0, -120.0),
    (90.0, 0.0, 90.0, -45.0, 20.0, 10.0),
    (-30.0, -60.0, 10.0, 120.0, -80.0, 170.0),
    (160.0, 40.0, -110.0, -150.0, 100.0, -170.0),
)


class Frame(Strict):
    """A frame ``Trans(x, y, z) · Rz(rz) · Ry(ry) · Rx(rx)`` (CONVENTIONS.md)."""

    x: Number = Field(0.0, description="Translation along x, mm.")
    y: Number = Field(0.0, description="Translation along y, mm.")
    z: Number = Field(0.0, description="Translation along z, mm.")
    rx: Number = Field(0.0, description="Roll about x, degrees (applied first).")
    ry: Number = Field(0.0, description="Pitch about y, degrees.")
    rz: Number = Field(0.0, description="Yaw about z, degrees (applied last).")


JointType = Literal["revolute", "prismatic"]


def _is_none(value: object) -> bool:
    """Fields only some robots have are left out of answers where they are unset."""
    return value is None


class Joint(Strict):
    """One joint's link parameters in a DH convention (CONVENTIONS.md link conventions)."""

    type: JointType = Field(
        "revolute",
        description="'revolute' (reading q in degrees) or 'prismatic' (q in mm, added to d).",
    )
    theta: Number = Field(0.0, description="Joint angle offset θ, degrees.")
    d: Number = Field(0.0, description="Link offset d along z, mm.")
    a: Number = Field(0.0, description="Link length a along x, mm (mdh: Craig's a_{i-1}).")
    alpha: Number = Field(0.0, description="Link twist α about x, degrees (mdh: α_{i-1}).")
    beta: Number = Field(0.0, description="Hayati twist β about y, degrees (0 in mdh and dh).")
    min: Number | None = Field(
        None, description="Lower joint limit, degrees (default −180); mm, required, if prismatic."
    )
    max: Number | None = Field(
        None, description="Upper joint limit, degrees (default 180); mm, required, if prismatic."
    )
    compliance: Number = Field(
        0.0,
        description="Joint compliance, µrad per N·m of gravity torque (default 0: rigid;"
        " revolute joints only); the joint turns by compliance·τ under a payload"
        " (CONVENTIONS.md).",
    )


class UrdfJoint(Strict):
    """One movable joint of a ``urdf`` robot: its origin frame, then the motion about / along
    its axis (CONVENTIONS.md ``urdf``); error parameters ``j{i}.x … j{i}.rz``."""

    type: JointType = Field("revolute", description="'revolute' (degrees) or 'prismatic' (mm).")
    name: str | None = Field(
        None, max_length=200, exclude_if=_is_none, description="The URDF joint's name."
    )
    x: Number = Field(0.0, description="Origin x, mm (URDF origin xyz, in the parent frame).")
    y: Number = Field(0.0, description="Origin y, mm.")
    z: Number = Field(0.0, description="Origin z, mm.")
    rx: Number = Field(0.0, description="Origin roll, degrees (URDF rpy; applied first).")
    ry: Number = Field(0.0, description="Origin pitch, degrees.")
    rz: Number = Field(0.0, description="Origin yaw, degrees (applied last).")
    axis: list[Number] = Field(
        default_factory=lambda: [0.0, 0.0, 1.0],
        min_length=3,
        max_length=3,
        description="The joint axis in the joint frame (normalized).",
    )
    min: Number | None = Field(None, description="Lower limit, degrees (mm if prismatic).")
    max: Number | None = Field(None, description="Upper limit, degrees (mm if prismatic).")
    compliance: Number = Field(
        0.0,
        description="Joint compliance, µrad per N·m of gravity torque (default 0: rigid;"
        " revolute joints only); the joint turns by compliance·τ under a payload"
        " (CONVENTIONS.md).",
    )


class Robot(Strict):
    """A serial robot ``T(q) = Base · A_1(q_1) ··· A_n(q_n) · Tool``."""

    model_config = with_example(seed_robot)

    name: str = Field("robot", max_length=200, description="A label for people.")
    convention: Convention = Field(
        description="Link convention: 'dh_hayati' (DH with Hayati's β), 'mdh' (Craig's"
        " modified DH), 'dh' (standard DH as vendors publish it) or 'urdf' (joint origins and"
        " axes, e.g. imported with POST /v1/robots {'urdf': ...})."
    )
    joints: list[Joint | UrdfJoint] = Field(
        min_length=1,
        max_length=32,
        description="Joints from the base outwards (Joint for DH conventions, UrdfJoint for"
        " 'urdf').",
    )
    base: Frame = Field(default_factory=Frame, description="Base frame in the measurement frame.")
    tool: Frame = Field(default_factory=Frame, description="TCP frame in the last link frame.")
    urdf: str | None = Field(
        None,
        exclude_if=_is_none,
        description="'urdf' robots: the URDF document the robot came from (kept for export;"
        " at most 2 MB).",
    )
    base_link: str | None = Field(
        None,
        max_length=200,
        exclude_if=_is_none,
        description="'urdf' robots: the link the chain starts at.",
    )
    tip_link: str | None = Field(
        None,
        max_length=200,
        exclude_if=_is_none,
        description="'urdf' robots: the link the chain ends at.",
    )
    gravity: list[Number] | None = Field(
        None,
        exclude_if=_is_none,  # absent, not null, for floor-mounted robots
        min_length=3,
        max_length=3,
        description="Direction of gravity in the base frame (any nonzero vector; default"
        " [0, 0, -1], floor mount); for wall or ceiling mounts with joint compliance.",
    )


class RobotRef(Strict):
    """Mixin: a request takes either an inline ``robot`` or the ``robot_id`` of a stored one."""

    robot: Robot | None = Field(None, description="The robot model, inline (mm, degrees).")
    robot_id: Identifier | None = Field(
        None, description="Id of a stored robot (e.g. 'seed'), instead of an inline robot."
    )

    @model_validator(mode="after")
    def _one_robot(self) -> RobotRef:
        if (self.robot is None) == (self.robot_id is None):
            raise ValueError("give exactly one of 'robot' (inline model) or 'robot_id'")
        return self


class Pose(Strict):
    """A pose to measure at: joint readings and what is measured there."""

    id: PoseId | None = Field(
        None, description="Pose id (default: its index in the list, as a string)."
    )
    q: list[Number] = Field(
        min_length=1,
        max_length=32,
        description="Joint readings, degrees (mm for prismatic joints), one per joint.",
    )
    measure: Measure = Field(
        "position",
        description="Measured there: 'pose' (position mm + orientation), 'position' (x, y, z mm),"
        " or one coordinate 'x' | 'y' | 'z' (mm; the seed's jig).",
    )


class Noise(Strict):
    """Measurement noise (one standard deviation)."""

    position_mm: Number = Field(1.0, ge=1e-9, le=1e6, description="σ of a position coordinate, mm.")
    orientation_deg: Number = Field(
        1.0, ge=1e-9, le=1e6, description="σ of an orientation component, degrees."
    )


Parameters = Annotated[
    list[ParameterName] | None,
    Field(
        None,
        max_length=400,
        description="Parameter names to identify (e.g. 'j2.a', 'tool.x'); omitted: every"
        " geometric parameter minus those the poses cannot identify.",
    ),
]


class Indices(BaseModel):
    """Observability indices of the stacked error-propagation matrix (CONVENTIONS.md)."""

    O1: float = Field(description="(σ_1···σ_L)^(1/L)/√M, the seed's eq. 16 (whitened E: 1/unit).")
    O2: float = Field(description="σ_L/σ_1, inverse condition number (dimensionless).")
    O3: float = Field(description="σ_L, smallest singular value.")
    O4: float = Field(description="σ_L²/σ_1, noise amplification index.")
    O5: float = Field(description="1/Σ(1/σ_i).")
    logdet: float | None = Field(
        description="ln det(EᵀE) (D-optimality); null when EᵀE is singular (−∞)."
    )

    @classmethod
    def from_core(cls, indices: CoreIndices) -> Indices:
        """The API shape of core's :class:`core.observability.Indices` (logdet −∞ → null)."""
        values = {k: float(v) for k, v in indices.as_dict().items() if k != "logdet"}
        return cls(**values, logdet=finite_or_none(indices.logdet))


class StoredList(BaseModel):
    """Ids of stored results, newest first."""

    items: list[dict[str, str]] = Field(description="{'id', 'created_at' (ISO 8601, UTC)}.")


class Problem(BaseModel):
    """An error that is not about one field (401, 403, 404, 409, 413, 503)."""

    detail: str = Field(description="What went wrong, in a sentence.")


class Defect(BaseModel):
    """A defect of the service (500): never caused by the request; quote the id when reporting."""

    detail: str = Field(description="A generic sentence (no trace, no path).")
    request_id: str = Field(description="The request's id, also in the X-Request-ID header.")


#: Error responses every /v1 route can give (documented in the OpenAPI document).
V1_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {
        "model": Problem,
        "description": "Missing, wrong or revoked API key (when keys are configured).",
    },
    403: {
        "model": Problem,
        "description": "The API key's scope does not allow the method (read: GET only).",
    },
    404: {
        "model": Problem,
        "description": "An id (robot_id, selection, calibration) not stored in the API key's"
        " workspace.",
    },
    413: {"model": Problem, "description": "Request body larger than OBSERVA_MAX_BODY_BYTES."},
    500: {"model": Defect, "description": "A defect of the service, logged with the request id."},
}
