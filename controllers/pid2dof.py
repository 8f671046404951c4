"""Two-degree-of-freedom PID: the reference model filters the setpoint, a PID follows it.

    r --> [reference model M(s)] --> y_m --> PID (derivative on y) --> u --> plant --> y
                        |                                             ^
                        +--> feedforward  kff_vel y_m' + kff_acc y_m'' +

The reference model is the one the study's neural controller is trained to follow
(``armsim.reference_model.ReferenceModel``, y'' = -2 zeta wn y' - wn^2 y + wn^2 r, by default
wn = 3 rad/s, zeta = 1). Filtering the setpoint through it is the standard way to make a
feedback loop follow a model: the feedback gains then only have to reject what the model
does not predict (gravity, friction, payload), and no reference step ever reaches them.
This is the baseline a model-reference neural controller has to beat.

The prefilter (``controllers.prefilter``) is discretised exactly at the control period
(zero-order hold on r, python-control's ``c2d`` of the model's own state space,
``ReferenceModel.coefficients``), and at sample k it gives the setpoint y_m[k] = C x_k and
then steps x_{k+1} = A x_k + B r_k: the same recursion as ``ReferenceModel.simulate``, which
ReferenceModelMSE is measured against, so the setpoint *is* the model output the metric uses
(at a control period equal to the physics step; ``tests/test_pid2dof.py``). Its state starts
at rest at the first measured angle, as the metric's model starts at the first angle.

The feedback is :class:`controllers.pid.PID` itself (composed, not copied): derivative on
the measurement through its filter, conditional-integration anti-windup, the same gains and
options. The optional feedforward adds kff_vel * y_m' + kff_acc * y_m'' (the model's own
velocity and acceleration, from its state: y_m' = C A_c x, y_m'' = C A_c^2 x + C A_c B_c r
for the continuous realization (A_c, B_c, C), since C B_c = 0) before the saturation, so the
anti-windup sees it. It is off by default. With kff_vel = kd the derivative acts on the
error y_m - y instead of on -y (up to its filter).

Defaults: the study's gains behind the prefilter (``STUDY_GAINS``). The tuned gains ship in
``controllers/gains/pid2dof-tuned.json`` (``scripts/tune_pid.py``).

The law is :func:`pid2dof_arm` (compiled, ``armsim.jit``): the prefilter's and the PID's own
compiled functions on their parts of this controller's arrays.
"""

from __future__ import annotations

import numpy as np
from numba import carray

from armsim.jit import CompiledLaw, LawCall, controller_cfunc, kernel
from armsim.ops import per_arm
from armsim.reference_model import ReferenceModel
from controllers import pid as _pid
from controllers import prefilter as _pf
from controllers.base import Controller
from controllers.pid import DERIVATIVE_FILTER_S, PID, STUDY_GAINS, check_gain
from controllers.prefilter import ModelPrefilter

# PID2DOF.params: the PID's rows, then these (one column per arm), then the prefilter's
# coefficients and the feedforward switch; PID2DOF.state: the PID's rows, the prefilter's
KFF_VEL, KFF_ACC = _pid.N_PARAMS, _pid.N_PARAMS + 1
N_ARM_PARAMS = _pid.N_PARAMS + 2
N_STATE = _pid.N_STATE + _pf.N_STATE


@kernel
def pid2dof_arm(p, s, c, feedforward, i, reference_rad, measured_rad):
    """Arm i's voltage (V): the prefilter's setpoint and feedforward, then the PID (params
    ``p`` and state ``s`` rows as above, ``c`` the prefilter's coefficients)."""
    ps = s[_pid.N_STATE:]
    x0, x1 = _pf.advance_arm(c, ps, i, reference_rad, measured_rad)
    ff = 0.0
    if feedforward:
        ff = p[KFF_VEL, i] * _pf.velocity_of(c, x0, x1) + \
            p[KFF_ACC, i] * _pf.acceleration_of(c, x0, x1, reference_rad)
    return _pid.pid_arm(p, s, i, _pf.output_of(c, x0, x1), measured_rad, ff)


@kernel
def _pid2dof_all(p, s, c, feedforward, reference, measured, out) -> None:
    for i in range(out.size):
        out[i] = pid2dof_arm(p, s, c, feedforward, i, reference[i], measured[i])


def _pid2dof_entry(n, t_s, reference, measured, volts, params, state):
    p = carray(params, (N_ARM_PARAMS, n))
    c = carray(params, N_ARM_PARAMS * n + _pf.N_COEFFICIENTS + 1)[N_ARM_PARAMS * n:]
    s = carray(state, (N_STATE, n))
    r, y, out = carray(reference, n), carray(measured, n), carray(volts, n)
    _pid2dof_all(p, s, c[:_pf.N_COEFFICIENTS], c[_pf.N_COEFFICIENTS] != 0.0, r, y, out)


_PID2DOF_CFUNC = controller_cfunc(_pid2dof_entry)


class PID2DOF(Controller):
    """PID on the reference model's output (a setpoint prefilter), optional feedforward.

    Args:
        dt_s: sample time (s); the prefilter is discretised at it.
        voltage_limit_v: output saturation (V).
        kp, ki, kd, derivative_filter_s: the PID's (``controllers.pid.PID``); defaults the
            study's 25, 17, 11 and 5 ms. A value for every arm or one per arm.
        kff_vel: feedforward of the model's velocity, V/(rad/s) (default 0: off).
        kff_acc: feedforward of the model's acceleration, V/(rad/s^2) (default 0: off).
        model_wn_rad_s, model_zeta: the reference model (default wn = 3 rad/s, zeta = 1, the
            ANN's).
        n_arms: arms driven at once ((n_arms,) arrays in and out if > 1).
    """

    name = "pid2dof"

    def __init__(self, dt_s: float, voltage_limit_v: float, kp: float = STUDY_GAINS["kp"],
                 ki: float = STUDY_GAINS["ki"], kd: float = STUDY_GAINS["kd"],
                 derivative_filter_s: float = DERIVATIVE_FILTER_S, kff_vel: float = 0.0,
                 kff_acc: float = 0.0, model_wn_rad_s: float = 3.0, model_zeta: float = 1.0,
                 n_arms: int = 1) -> None:
        super().__init__(dt_s, voltage_limit_v)
        self.pid = PID(dt_s, voltage_limit_v, kp, ki, kd, derivative_filter_s, n_arms)
        for n, g in (("kff_vel", kff_vel), ("kff_acc", kff_acc)):
            check_gain(n, g)
        self.n_arms = n_arms
        self.kff_vel = per_arm(kff_vel, n_arms, "kff_vel")
        self.kff_acc = per_arm(kff_acc, n_arms, "kff_acc")
        self._feedforward = bool(np.any(np.asarray(self.kff_vel) != 0)
                                 or np.any(np.asarray(self.kff_acc) != 0))
        self.reference_model = ReferenceModel(model_wn_rad_s, model_zeta)
        self.prefilter = ModelPrefilter(self.reference_model, self.dt_s)
        n = n_arms
        # one flat params array and one state (rows: the PID's, then the prefilter's), the
        # parts' own arrays pointing into it
        self.params = np.zeros(N_ARM_PARAMS * n + _pf.N_COEFFICIENTS + 1)
        arm = self.params[:N_ARM_PARAMS * n].reshape(N_ARM_PARAMS, n)
        arm[:_pid.N_PARAMS] = self.pid.params
        arm[KFF_VEL], arm[KFF_ACC] = self.kff_vel, self.kff_acc
        self.params[N_ARM_PARAMS * n:-1] = self.prefilter.coefficients
        self.params[-1] = float(self._feedforward)
        self.state = np.zeros((N_STATE, n))
        self._share_state()
        self._call: LawCall | None = None  # compute's entry, made at its first call
        self.reset()

    def _share_state(self) -> None:
        self.pid.state = self.state[:_pid.N_STATE]
        self.prefilter.state = self.state[_pid.N_STATE:]

    def __setstate__(self, state: dict) -> None:  # unpickled views are copies: share again
        self.__dict__.update(state)
        self._share_state()

    kp = property(lambda self: self.pid.kp)
    ki = property(lambda self: self.pid.ki)
    kd = property(lambda self: self.pid.kd)
    tau_d = property(lambda self: self.pid.tau_d)

    def reset(self) -> None:
        self.pid.reset()
        self.prefilter.reset()  # at rest at the first reading

    def setpoint(self, reference_rad, measured_rad) -> tuple:
        """Advance the prefilter by one sample.

        Returns:
            (y_m, feedforward volts) at this sample: the model output (rad) and
            kff_vel y_m' + kff_acc y_m'' (0.0 when the feedforward is off).
        """
        pf = self.prefilter
        x0, x1 = pf.advance(reference_rad, measured_rad)
        ff = 0.0
        if self._feedforward:
            ff = self.kff_vel * pf.velocity(x0, x1) + \
                self.kff_acc * pf.acceleration(x0, x1, reference_rad)
        return pf.output(x0, x1), ff

    def compute(self, t_s: float, reference_rad, measured_rad):
        if self._call is None:
            self._call = LawCall(self.compiled_law(), self.n_arms)
        return self._call(t_s, reference_rad, measured_rad)

    def compiled_law(self) -> CompiledLaw:
        """:func:`pid2dof_arm` for the plant's compiled loop, on this controller's arrays."""
        return CompiledLaw(_PID2DOF_CFUNC(), self.params, self.state)

    def describe(self) -> dict:
        def plain(g):
            return g if isinstance(g, float) else np.asarray(g).tolist()

        return {**self.pid.describe(), "name": self.name,
                "setpoint_prefilter": {"reference_model": self.reference_model.to_dict(),
                                       "discretisation": f"zero-order hold at {self.dt_s:g} s"},
                "kff_vel_v_s_per_rad": plain(self.kff_vel),
                "kff_acc_v_s2_per_rad": plain(self.kff_acc),
                "reference_model": self.reference_model.to_dict()}
