"""core.diagnosis against real calibrations: a correct set-up fits (no reasons), radians given
as degrees and a wrong joint order do not, and the warning lists the usual causes."""

from __future__ import annotations

import numpy as np

from core.diagnosis import LIKELY_CAUSES, misfit_reasons, misfit_warning
from core.estimation import calibrate
from core.measurement_set import MeasurementSet
from core.measurements import Noise
from core.robot import load_example
from core.simulation import simulate_measurements

NOMINAL, REAL = load_example("seed"), load_example("seed", "real")
NOISE = Noise(position_mm=0.02)


def _reasons(result, n: int) -> list[str]:
    return misfit_reasons(result.reduced_chi2, True, len(result.outliers), n)


def test_a_right_set_up_fits_and_wrong_ones_do_not():
    q = np.random.default_rng(2).uniform(-100, 100, size=(60, 6))
    ms = simulate_measurements(REAL, q, "position", NOISE, seed=1)
    assert _reasons(calibrate(NOMINAL, ms, noise=NOISE), 60) == []
    as_radians = MeasurementSet(np.radians(ms.q_deg), ms.kinds, ms.values)
    # (A wrong robot of the same structure is absorbed by the 27 free parameters; a wrong
    # joint order is not.)
    swapped = MeasurementSet(ms.q_deg[:, [0, 2, 1, 3, 4, 5]], ms.kinds, ms.values)
    for data in (as_radians, swapped):
        reasons = _reasons(calibrate(NOMINAL, data, noise=NOISE, robust="none"), 60)
        assert reasons and "× the given noise σ" in reasons[0]
        robust = calibrate(NOMINAL, data, noise=NOISE, robust="cauchy")
        assert _reasons(robust, 60), "a robust fit must not hide the misfit behind outliers"


def test_reasons_and_warning_text():
    assert misfit_reasons(1.1, True, 1, 60) == []
    assert misfit_reasons(100.0, False, 0, 60) == []  # σ unknown: χ² is not in σ units
    assert "13 of 60" in misfit_reasons(1.0, True, 13, 60)[0]
    text = misfit_warning(["x"])
    assert all(cause in text for cause in LIKELY_CAUSES)
