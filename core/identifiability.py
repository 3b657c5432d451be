"""Identifiable parameters of a stacked error-propagation matrix E (CONVENTIONS.md).

The numerical rank comes from QR with column pivoting (``scipy.linalg.qr``) of E with unit-norm
columns, so that it does not depend on units (mm against rad). Which parameters of a dependent
group are kept is then decided by preference: a parameter nearer the tool is kept over one
nearer the base (tool frame, then joints n..1, then base frame), so ``tool.x`` absorbs ``j6.a``
and ``j3.d`` absorbs ``j2.d`` for parallel axes 2 and 3, as calibration engineers write them.
Each dependent parameter is reported with the identifiable parameters it is a combination of.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from core.errors import IdentifiabilityInputError, InputError

#: Default relative tolerance on |R_kk| / |R_00| of the unit-column QR.
DEFAULT_RTOL = 1e-8
#: Coefficients of a dependent combination smaller than this (unit columns) are not listed.
_COEFF_TOL = 1e-6


@dataclass(frozen=True)
class Dependency:
    """``name``'s column equals ``Σ coefficients[i] · column(combination[i])``.

    Coefficients are in column units (e.g. mm per rad when a rad-parameter is explained by
    mm-parameters). An empty combination means the parameter has no effect on these rows.
    """

    name: str
    combination: tuple[str, ...]
    coefficients: tuple[float, ...]


@dataclass(frozen=True)
class Identifiability:
    """Rank and identifiable set of E.

    Attributes
    ----------
    rank : numerical rank of E.
    identifiable : names of a maximal independent set of columns, in the input column order.
    dependent : the other names, each with its combination.
    rtol : the relative tolerance used.
    singular_ratio : |R_kk| / |R_00| of the pivoted unit-column QR, in pivot order (shape (L,)).
    """

    rank: int
    identifiable: tuple[str, ...]
    dependent: tuple[Dependency, ...]
    rtol: float
    singular_ratio: np.ndarray

    @property
    def unidentifiable(self) -> tuple[str, ...]:
        """Names of the dependent parameters."""
        return tuple(d.name for d in self.dependent)


class IdentifiabilityError(IdentifiabilityInputError):
    """Parameters a caller asked for cannot be identified from the poses at hand.

    ``field`` names the request field at fault (``parameters`` or ``poses``); the message lists
    each dependent parameter with the combination it is confounded with; ``result`` is the
    :class:`Identifiability` behind it.
    """

    def __init__(self, result: Identifiability, field: str = "parameters") -> None:
        self.result = result
        if field == "parameters":
            text = (
                f"these poses cannot identify {len(result.dependent)} of the "
                f"requested parameters: {describe_dependencies(result)}; drop them or add "
                "poses"
            )
        else:
            text = "these poses identify no parameter at all"
        super().__init__(text, field)

    def __reduce__(self) -> tuple[type, tuple[Identifiability, str | None]]:  # type: ignore[override]
        return (type(self), (self.result, self.field))


def describe_dependencies(result: Identifiability, limit: int = 8) -> str:
    """``'j2.d (= 1·j3.d), tool.rx (no effect)'`` for the first ``limit`` dependent names."""
    parts = []
    for dep in result.dependent[:limit]:
        if not dep.combination:
            parts.append(f"{dep.name} (no effect on these measurements)")
        else:
            combo = " + ".join(
                f"{c:.3g}·{n}" for n, c in zip(dep.combination, dep.coefficients, strict=True)
            )
            parts.append(f"{dep.name} (= {combo})")
    more = len(result.dependent) - limit
    return ", ".join(parts) + (f" and {more} more" if more > 0 else "")


def preference_order(names: Sequence[str]) -> list[int]:
    """Column indices in keep-first order: tool frame, joints from last to first, base frame."""

    def rank_of(item: tuple[int, str]) -> tuple[int, int, int]:
        index, name = item
        owner = name.split(".", 1)[0]
        if owner == "tool":
            return (0, 0, index)
        if owner == "base":
            return (2, 0, index)
        joint = int(owner[1:]) if owner[1:].isdigit() else 0
        return (1, -joint, index)

    return [i for i, _ in sorted(enumerate(names), key=rank_of)]


def _kept_in_order(unit: np.ndarray, order: list[int], tol: float, rank: int) -> list[int]:
    """Columns kept greedily in ``order`` while each adds a direction: its residual after
    projecting out the kept ones (twice, for orthogonality) exceeds ``tol``. A rejected column
    adds nothing to the basis, unlike unpivoted QR, whose reflector would then remove a
    rounding-noise direction from every later column."""
    basis = np.zeros((unit.shape[0], 0))
    kept: list[int] = []
    for j in order:
        if len(kept) == rank:
            break
        residual = unit[:, j] - basis @ (basis.T @ unit[:, j])
        residual -= basis @ (basis.T @ residual)
        size = float(np.linalg.norm(residual))
        if size > tol:
            kept.append(j)
            basis = np.column_stack([basis, residual / size])
    return kept


def identify(E: np.ndarray, names: Sequence[str], rtol: float = DEFAULT_RTOL) -> Identifiability:
    """Rank, identifiable set and dependencies of the columns of ``E``.

    Parameters
    ----------
    E : array, shape (m, L), the stacked error-propagation matrix (any row whitening).
    names : the L column names.
    rtol : relative tolerance: a column is dependent when its residual after projecting out the
        kept columns is below ``rtol`` times the largest pivot (unit-norm columns).
    """
    E = np.asarray(E, dtype=float)
    names = list(names)
    if E.ndim != 2 or E.shape[1] != len(names):
        raise InputError(f"expected shape (m, {len(names)}), got {E.shape}", field="E")
    if not np.all(np.isfinite(E)):
        raise InputError("contains NaN or infinity", field="E")
    if not (0.0 < rtol < 1.0):
        raise InputError(f"expected a number in (0, 1), got {rtol}", field="rtol")
    n_cols = len(names)
    norms = np.linalg.norm(E, axis=0)
    # A column at rounding level (e.g. a tool rotation seen by position rows) has no effect.
    norms = np.where(norms > rtol * norms.max(initial=0.0), norms, 0.0)
    unit = np.where(norms > 0, E / np.where(norms > 0, norms, 1.0), 0.0)
    if E.shape[0] == 0 or n_cols == 0:
        return Identifiability(
            0, (), tuple(Dependency(n, (), ()) for n in names), rtol, np.zeros(n_cols)
        )
    # Same Gram matrix, L rows: everything below depends on E only through EᵀE.
    if unit.shape[0] > n_cols:
        unit = scipy.linalg.qr(unit, mode="r")[0][:n_cols]
    _, r_piv, pivots = scipy.linalg.qr(unit, mode="economic", pivoting=True)
    diag = np.abs(np.diag(r_piv))
    ratio = np.zeros(n_cols)
    ratio[: diag.size] = diag / diag[0] if diag[0] > 0 else 0.0
    rank = int(np.sum(ratio > rtol))
    kept = _kept_in_order(unit, preference_order(names), rtol * diag[0], rank)
    if len(kept) != rank:  # borderline tolerance: fall back to the pivoted choice
        kept = list(pivots[:rank])
    kept.sort()
    kept_set = set(kept)
    dependent: list[Dependency] = []
    others = [i for i in range(n_cols) if i not in kept_set]
    if others:
        if kept:
            coef_unit = np.linalg.lstsq(unit[:, kept], unit[:, others], rcond=None)[0]
        else:
            coef_unit = np.zeros((0, len(others)))
        for col, i in enumerate(others):
            if norms[i] == 0.0 or not kept:
                dependent.append(Dependency(names[i], (), ()))
                continue
            c = coef_unit[:, col]
            big = np.flatnonzero(np.abs(c) > _COEFF_TOL)
            dependent.append(
                Dependency(
                    names[i],
                    tuple(names[kept[b]] for b in big),
                    tuple(float(c[b] * norms[i] / norms[kept[b]]) for b in big),
                )
            )
    return Identifiability(rank, tuple(names[i] for i in kept), tuple(dependent), rtol, ratio)
