"""Typed engine errors: one base for every caller mistake, with the field it blames as data.

Every error that the engine raises because its *input* is wrong derives from
:class:`InputError` (itself a ``ValueError``, so plain numpy-style callers keep working). The
service maps exactly this base to 422; any other exception escaping the engine is a defect of
ours and becomes a 500 with a request id. Subclasses say which part of the engine refused the
input; none adds behaviour.
"""

from __future__ import annotations


class InputError(ValueError):
    """A caller mistake. ``field`` is the input field at fault as a dotted/indexed path
    (``"joints[2].min"``, ``"candidates[4].q[1]"``) or None when no single field is to blame;
    ``message`` is one sentence a person understands. ``str(err)`` is ``"field: message"``."""

    def __init__(self, message: str, field: str | None = None) -> None:
        self.message = message
        self.field = field
        super().__init__(f"{field}: {message}" if field else message)

    def __reduce__(self) -> tuple[type, tuple[str, str | None]]:
        # Picklable across engine worker processes whatever a subclass's __init__ takes.
        return (_rebuild, (type(self), self.message, self.field))  # type: ignore[return-value]


def _rebuild(cls: type[InputError], message: str, field: str | None) -> InputError:
    err = InputError.__new__(cls)
    InputError.__init__(err, message, field)
    return err


class ModelError(InputError):
    """A robot model, or an input checked against it (joint values, limits), is malformed."""


class MeasurementError(InputError):
    """Measurements (JSON or a file) are malformed."""


class IdentifiabilityInputError(InputError):
    """Parameters asked for cannot be identified from the poses at hand."""


class SelectionError(InputError):
    """A selection request is inconsistent (count, required poses, criterion, time limit)."""


class EstimationError(InputError):
    """A calibration request cannot be estimated (too few measurements, unknown loss, …)."""


class CompensationError(InputError):
    """A compensation request is malformed (targets, nominal commands, options)."""
