"""PeakCurrentHeld: the current's peak outside the first 50 ms of the run and after each step
(a step may take the drive to its limit; a limit cycle later may not)."""

import numpy as np
import pytest

from armsim.metrics import STEP_CURRENT_S, tracking_metrics

DT = 1e-3


def run(spike_at_s: float):
    t = np.arange(3001) * DT
    r = np.where(t < 1.0, 0.0, 0.4)
    i = np.full_like(t, 2.0)
    i[int(round(spike_at_s / DT))] = -9.5
    i[:5] = 10.0  # the first step from rest
    return tracking_metrics(t, r, r, np.zeros_like(t), i, r)


@pytest.mark.parametrize("spike_at_s, held_a", [
    (1.0 + STEP_CURRENT_S - 2 * DT, 2.0),  # inside the step's 50 ms: left out
    (1.0 + STEP_CURRENT_S + 2 * DT, 9.5),  # after them: counted
    (2.5, 9.5),  # in the hold
])
def test_only_the_current_right_after_a_step_is_left_out(spike_at_s, held_a):
    m = run(spike_at_s)
    assert m["PeakCurrent"] == 10.0
    assert m["PeakCurrentHeld"] == held_a
