"""The reference model: one recursion for the metric, the controllers' prefilter and the
Gymnasium observation, exact against the continuous model's closed form."""

import math

import numpy as np
import pytest

from armsim.reference_model import ReferenceModel
from armsim.references import RandomStepsReference


def test_a_step_follows_the_closed_form_at_every_sample():
    """Critically damped: y(t) = 1 - (1 + wn t) exp(-wn t) for a unit step from rest; the
    zero-order-hold discretisation is exact for a constant input."""
    wn, dt = 3.0, 1e-3
    y = ReferenceModel(wn, 1.0).simulate(np.ones(5000), dt, y0=0.0)
    t = np.arange(5000) * dt
    np.testing.assert_allclose(y, 1 - (1 + wn * t) * np.exp(-wn * t), rtol=0, atol=1e-12)


@pytest.mark.parametrize("zeta", [0.5, 1.0, 2.0])
def test_speed_and_acceleration_are_the_model_s_own(zeta):
    """From the state: y_m'' + 2 zeta wn y_m' + wn^2 y_m = wn^2 r at every sample."""
    m, dt = ReferenceModel(4.0, zeta), 1e-3
    k = m.coefficients(dt)
    r = RandomStepsReference(seed=3, min_hold_s=0.2, max_hold_s=0.5).sample(np.arange(3000) * dt)
    x = (0.0, 0.0)
    worst = 0.0
    for rk in r:
        y, v, a = k.output(*x), k.velocity(*x), k.acceleration(*x, rk)
        worst = max(worst, abs(a + 2 * zeta * 4.0 * v + 16.0 * y - 16.0 * rk))
        x = k.step(*x, rk)
    assert worst < 1e-9


def test_columns_of_a_batch_are_the_single_runs_to_the_bit():
    dt = 1e-3
    t = np.arange(4000) * dt
    r = np.column_stack([RandomStepsReference(seed=s).sample(t) for s in range(5)])
    m = ReferenceModel()
    batch = m.simulate(r, dt, y0=0.1)
    for j in range(5):
        assert np.array_equal(batch[:, j], m.simulate(r[:, j], dt, y0=0.1))


def test_rest_stays_at_rest_and_the_default_start_is_the_first_reference():
    m = ReferenceModel()
    assert np.all(m.simulate(np.full(100, 0.4), 1e-3, y0=0.4) == pytest.approx(0.4, abs=1e-15))
    assert m.simulate(np.array([0.7, 0.7]), 1e-3)[0] == pytest.approx(0.7)
    assert m.coefficients(1e-3) is m.coefficients(1e-3)  # computed once


def test_the_observation_carries_the_model_s_next_sample():
    from armsim.envs.task import ObservationSpec, Observer

    spec = ObservationSpec(sample_time_s=0.02)
    obs = Observer(spec)
    r = np.r_[np.zeros(5), np.full(200, 0.5)]
    y = ReferenceModel().simulate(np.r_[r, r[-1]], 0.02, y0=0.0)
    names = [f[0] for f in spec.features]
    got = [float(obs.observe(rk, 0.0)[names.index("model_next_rad")]) for rk in r]
    assert np.array_equal(got, y[1:])
    assert math.isfinite(obs.model_rad_s)


@pytest.mark.parametrize("wn, zeta, dt", [(3.0, 1.0, 1e-3), (3.0, 1.0, 0.02), (5.0, 0.7, 1e-3),
                                          (1.5, 2.0, 0.005), (40.0, 0.3, 0.01)])
def test_the_coefficients_are_python_controls_c2d_to_the_bit(wn, zeta, dt):
    """The runtime discretisation (scipy's expm, without importing python-control) gives the
    bits of python-control's c2d(ss(tf), zoh) and its continuous realization."""
    import control as ct

    model = ReferenceModel(wn, zeta)
    cont = model.continuous()
    sysd = ct.c2d(cont, dt, method="zoh")
    a, b = np.asarray(sysd.A).ravel(), np.asarray(sysd.B).ravel()
    ac, bc = np.asarray(cont.A), np.asarray(cont.B).ravel()
    cc = np.asarray(cont.C).ravel()
    k = model.coefficients(dt)
    assert k.a == tuple(a.tolist()) and k.b == tuple(b.tolist())
    assert k.c == tuple(np.asarray(sysd.C).ravel().tolist())
    assert k.cv == tuple((cc @ ac).tolist()) and k.ca == tuple((cc @ ac @ ac).tolist())
    assert k.car == float(cc @ ac @ bc)
    for mine, theirs in zip(model.matrices(), (ac, bc, cc), strict=True):
        assert np.array_equal(mine.reshape(theirs.shape), theirs)
