"""Every metric pinned on one synthetic run: a change to any definition (or to a constant it
uses) changes a value here. The run has four steps of a piecewise-constant reference, an arm
that follows a slower second-order model with a wrong-way dip after the second step, a
25 Hz oscillation in the third hold, an offset in the last, a chattering clipped voltage
and a current that sits at its 10 A limit part of the time. The values were computed once
from the definitions in armsim/metrics.py (and checked against the hand-made features: the
30 mrad dip less the arm's own motion, a 3 mrad / 25 Hz cycle in one of five holds, 4 steps
of which 3 settle); the per-feature tests are in tests/test_metrics.py."""

import math

import numpy as np
import pytest

from armsim.metrics import METRIC_UNITS, tracking_metrics
from armsim.reference_model import ReferenceModel

DT = 1e-3
GOLDEN = {
    'RiseTime': 0.9865000000000004,
    'SettlingTime': 1.5030000000000001,
    'Overshoot': 1.822802363890541,
    'SteadyStateError': 0.005402147649051663,
    'Steps': 4,
    'StepsSettled': 3,
    'SettledFraction': 0.75,
    'IAE': 1.362670106802279,
    'ISE': 0.5357185271710546,
    'MSE': 0.04463949064003454,
    'ReferenceModelMSE': 0.00028908557042159674,
    'HoldOffset': 0.008063079322536776,
    'HoldOffsetMax': 0.014553650544020868,
    'WrongWayKick': 0.024324205291249346,
    'WrongWayKickMedian': 0.0,
    'WrongWayFraction': 0.25,
    'PeakVoltage': 24.0,
    'MeanAbsVoltage': 6.014277588203253,
    'VoltageTotalVariation': 94.7603651172832,
    'PeakCurrent': 10.0,
    'PeakCurrentHeld': 10.0,
    'RMSCurrent': 7.8000233607480025,
    'TimeAtCurrentLimit': 0.3749687526039497,
    'LimitCycle': 1.0,
    'LimitCycleFraction': 0.2,
    'LimitCycleFrequency': 25.00337172833329,
    'LimitCycleAmplitude': 0.00299998930903433,
    'LimitCycleCurrentAmplitude': 5.074330398565068,
}


def golden_run():
    t = np.arange(12001) * DT
    r = np.select([t < 1, t < 4, t < 7, t < 9.5], [0.0, 0.5, -0.3, 0.2], 0.45)
    ym = ReferenceModel().simulate(r, DT, y0=0.0)
    lag = ReferenceModel(2.5, 0.8).simulate(r, DT, y0=0.0)
    dip = np.where((t >= 4) & (t <= 4.1), 0.03 * np.sin(np.pi * (t - 4) / 0.1) ** 2, 0.0)
    cycle = np.where((t > 8) & (t < 9.5), 3e-3 * np.sin(2 * np.pi * 25 * t), 0.0)
    y = lag + dip + cycle + np.where(t >= 9.5, 0.01, 0.0)
    v = np.clip(40 * (r - y) + 3 * np.sign(np.sin(2 * np.pi * 7 * t)), -24, 24)
    i = np.clip(12 * np.sin(2 * np.pi * 0.8 * t)
                + 8 * np.sin(2 * np.pi * 25 * t) * (t > 8) * (t < 9.5), -10, 10)
    return t, r, y, v, i, ym


def test_every_metric_is_pinned():
    t, r, y, v, i, ym = golden_run()
    m = tracking_metrics(t, r, y, v, i, ym, current_limit_a=10.0)
    assert set(GOLDEN) == set(METRIC_UNITS) == set(m)
    for key, want in GOLDEN.items():
        if isinstance(want, float) and math.isnan(want):
            assert math.isnan(m[key]), key
        else:
            assert m[key] == pytest.approx(want, rel=1e-9, abs=1e-12), key


def test_the_golden_run_has_its_features():
    """The hand-made features, measured by the code now (not read from GOLDEN), so the
    pinned values are not just whatever the code once gave."""
    t, r, y, v, i, ym = golden_run()
    m = tracking_metrics(t, r, y, v, i, ym, current_limit_a=10.0)
    assert m["Steps"] == 4 and m["StepsSettled"] == 3  # the offset step never settles
    assert m["WrongWayFraction"] == 0.25  # one step of four dips the wrong way
    assert 0.02 < m["WrongWayKick"] < 0.03  # the 30 mrad dip less the arm's own motion
    assert m["LimitCycleFraction"] == 0.2  # one hold of five (the initial hold counts)
    assert m["LimitCycleFrequency"] == pytest.approx(25.0, abs=0.05)
    assert m["LimitCycleAmplitude"] == pytest.approx(3e-3, rel=1e-3)
    assert m["PeakVoltage"] == 24.0 and m["PeakCurrent"] == 10.0
    # and without the features, the metrics see none of them
    clean = tracking_metrics(t, r, ym, None, None, ym)
    assert clean["ReferenceModelMSE"] == 0.0 and clean["WrongWayKick"] < 1e-9
    assert clean["LimitCycleFraction"] == 0.0
