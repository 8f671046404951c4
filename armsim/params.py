"""Physical parameters and simulation settings, in SI units, validated on construction.

Every default cites its source. One source per number: the MJCF in ``arm_models/`` carries the
same nominal values, and ``tests/test_core_arm.py`` checks that the two agree.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

from armsim.errors import UserError, short
from armsim.quantity import PAYLOAD_MASS

GRAVITY_M_S2 = 9.81  # matches <option gravity="0 0 -9.81"> in arm_models/scene.xml


class ParamError(UserError):
    """A parameter is out of its allowed range (the message says which and what is allowed)."""


def _check(name: str, value: float, *, low: float = 0.0, low_open: bool = True,
           high: float = math.inf) -> None:
    try:
        finite = math.isfinite(value)
    except (TypeError, OverflowError):  # not a number, or an int too large for a float
        finite = False
    if not isinstance(value, int | float) or isinstance(value, bool) or not finite:
        raise ParamError(f"{name} must be a finite number, got {short(value)}")
    bad_low = value <= low if low_open else value < low
    if bad_low or value > high:
        lo = "(" if low_open else "["
        raise ParamError(f"{name} must be in {lo}{low}, {high}], got {short(value)}")


class _Params:
    """Mixin: dict view for manifests."""

    def to_dict(self) -> dict:
        return asdict(self)  # type: ignore[call-overload]

    @classmethod
    def from_dict(cls, d: dict):
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(d) - names
        if unknown:
            raise ParamError(f"unknown {cls.__name__} field(s): {', '.join(sorted(unknown))}; "
                             f"allowed: {', '.join(sorted(names))}")
        return cls(**d)


DRIVES = ("voltage", "current")
GEAR_LOADS = ("current", "transmitted")


@dataclass(frozen=True)
class MotorParams(_Params):
    """Brushed DC motor with a gearhead and a current-limited voltage drive.

    Defaults: maxon RE 40, 150 W, graphite brushes, 24 V winding (order no. 148877), maxon
    catalogue data sheet, with a maxon GP 42 C planetary gearhead 43:1 (3 stages, 3.5^3, maximum
    efficiency 72 %). A 24 V supply and a 10 A drive current limit (between the motor's maximum
    continuous current, about 5.8 A, and the 15 A peak of a typical 50 V/5 A servo amplifier).

    At 5.77 A continuous the output holds 43 * 0.72 * 0.0302 * 5.77 = 5.4 N*m, against 3.2 N*m
    needed to hold the default link with a 1 kg payload horizontally (margin 1.65).
    """

    resistance_ohm: float = 0.299  # terminal resistance, data sheet line 10
    inductance_h: float = 0.082e-3  # terminal inductance 0.082 mH, line 11
    torque_constant_nm_per_a: float = 0.0302  # 30.2 mN*m/A, line 12
    back_emf_constant_v_s_per_rad: float = 0.0302  # = 1/(317 rpm/V) in SI; equals Kt in SI
    rotor_inertia_kg_m2: float = 142e-7  # 142 g*cm^2, line 16
    gear_ratio: float = 43.0  # GP 42 C, 3.5^3:1
    gear_efficiency: float = 0.72  # GP 42 C 3-stage maximum efficiency
    supply_voltage_v: float = 24.0  # nominal voltage of the winding
    current_limit_a: float = 10.0  # drive current limit (see class docstring)
    # "voltage": the command is the armature voltage (V; a PWM H-bridge: duty x supply);
    # "current": the command is the current (A), held by the amplifier's inner current loop,
    # so no back-EMF reaches the mechanics (the voltage recorded is the one the drive applied)
    drive: str = "voltage"
    # the gear's static loss: at rest the gear's load-dependent friction is this fraction of
    # the transmitted torque N Kt |i| above its sliding level, decaying with the arm's
    # Stribeck curve (ArmParams.stribeck_speed_rad_s); 0: the efficiency alone
    gear_static_loss: float = 0.0
    # the torque the gear's load-dependent friction grows with: "current", the motor's N Kt i;
    # "transmitted", what the gear passes to the link, N Kt i less the rotor's inertial torque
    # N^2 J_rotor a (the same at rest; with the drive off, the rotor's inertia alone)
    gear_load: str = "current"

    def __post_init__(self) -> None:
        _check("resistance_ohm", self.resistance_ohm)
        _check("inductance_h", self.inductance_h)
        _check("torque_constant_nm_per_a", self.torque_constant_nm_per_a)
        _check("back_emf_constant_v_s_per_rad", self.back_emf_constant_v_s_per_rad)
        _check("rotor_inertia_kg_m2", self.rotor_inertia_kg_m2)
        _check("gear_ratio", self.gear_ratio, low=1.0, low_open=False)
        _check("gear_efficiency", self.gear_efficiency, high=1.0)
        _check("supply_voltage_v", self.supply_voltage_v, high=1000.0)
        _check("current_limit_a", self.current_limit_a)
        if self.drive not in DRIVES:
            raise ParamError(f"drive must be one of {', '.join(DRIVES)}, got {short(self.drive)}")
        _check("gear_static_loss", self.gear_static_loss, low_open=False, high=10.0)
        if self.gear_load not in GEAR_LOADS:
            raise ParamError(f"gear_load must be one of {', '.join(GEAR_LOADS)}, got "
                             f"{short(self.gear_load)}")

    @property
    def electrical_time_constant_s(self) -> float:
        """L/R (s)."""
        return self.inductance_h / self.resistance_ohm

    @property
    def reflected_inertia_kg_m2(self) -> float:
        """Rotor inertia seen at the joint, N^2 * J_rotor (kg*m^2)."""
        return self.gear_ratio**2 * self.rotor_inertia_kg_m2

    @property
    def ideal_joint_torque_per_amp_nm_per_a(self) -> float:
        """N * Kt (N*m/A at the joint): the torque an ideal gear would pass, what the motor's
        actuator applies; the gear's loss is a friction on the joint (``armsim.motor``)."""
        return self.gear_ratio * self.torque_constant_nm_per_a

    @property
    def joint_torque_per_amp_nm_per_a(self) -> float:
        """N * efficiency * Kt (N*m/A at the joint): the output torque per amp while the motor
        drives the load. Back-driven, the output is N Kt / efficiency per amp; at standstill
        anything between (the gear's static band, ``armsim.motor``)."""
        return self.gear_ratio * self.gear_efficiency * self.torque_constant_nm_per_a

    @property
    def no_load_speed_rad_s(self) -> float:
        """Joint speed at supply voltage with no load torque, V/(Ke*N) (rad/s)."""
        return self.supply_voltage_v / (self.back_emf_constant_v_s_per_rad * self.gear_ratio)

    @property
    def stall_current_a(self) -> float:
        """V/R at the supply voltage (A), before the drive's current limit."""
        return self.supply_voltage_v / self.resistance_ohm


# The flexible joint's suite settings (issue 21): the link-side (locked-motor) resonance at
# 15 Hz with the 0.5 kg payload, damping ratio 0.05 (a lightly damped gear/shaft compliance;
# structural damping ratios of geared joints lie around 0.02-0.1, an assumption, no data sheet).
FLEX_FREQUENCY_HZ = 15.0
FLEX_DAMPING_RATIO = 0.05
MAX_JOINT_STIFFNESS_NM_PER_RAD = 1e7
# Backlash (gear free play): the contact's stiffness and damping when a flank engages. A small
# planetary gearhead's torsional stiffness at its output is of the order 1e3-1e4 N*m/rad (no
# figure in the GP 42 C data sheet: an assumption); 2000 N*m/rad puts the link's locked-motor
# contact mode at 31 Hz with the 0.5 kg payload (54 Hz against the free reflected rotor). The
# damping, 1 N*m*s/rad, is a damping ratio of 0.05 of the locked-motor mode (0.085 of the free
# one; lubricated metal flanks, an assumption).
BACKLASH_CONTACT_STIFFNESS_NM_PER_RAD = 2000.0
BACKLASH_CONTACT_DAMPING_NM_S_PER_RAD = 1.0
MAX_BACKLASH_RAD = 0.5


@dataclass(frozen=True)
class ArmParams(_Params):
    """Single-link arm on a horizontal hinge; angle 0 hangs straight down.

    Defaults: a 0.3 m aluminium tube link of 0.2 kg (a thin rod, I_com = m*l^2/12), a payload
    modelled as a solid sphere of radius 0.025 m at the tip (I_com = 2/5*m*r^2). The Coulomb
    friction is the motor's no-load current (137 mA, RE 40 data sheet line 3) times Kt, times
    N, referred to the joint: 0.137 * 0.0302 * 43 = 0.18 N*m. The viscous damping is a small
    bearing term, 0.01 N*m*s/rad, an assumption (the data sheet gives none).

    **Flexible joint** (off by default). ``joint_stiffness_nm_per_rad`` k (N*m/rad) and
    ``joint_damping_nm_s_per_rad`` c (N*m*s/rad) put a torsional spring and damper between the
    gearbox output and the link: the model gets a second hinge, ``flex``, on the link body
    (``armsim.model``). The motor side (the shoulder hinge) then carries the reflected rotor
    inertia N^2 J_rotor, the bearing's viscous and Coulomb friction and the gear's loss; the link
    (and payload) inertia I_link rides on the angle shoulder + flex. ``None`` (the default, or
    ``math.inf``, which is stored as None) is today's rigid arm, with no second hinge.

    With a flexible joint every angle the plant reports (the encoder's reading, the
    trajectory's ``angle_rad`` and ``velocity_rad_s``, the metrics, the render) is the *link's*
    absolute angle, q_shoulder + q_flex: the encoder sits at the link (non-collocated), while
    the motor's back-EMF and friction see the motor-side speed (the shoulder's).
    :meth:`with_flexible_joint` sets k and c from a target frequency and damping ratio.

    **Backlash** (off by default). ``backlash_rad`` w (rad, total free play at the joint)
    puts a gear free play between the gearbox output and the link, on the same second hinge
    ``flex``: inside +-w/2 no torque passes; beyond it a flank engages with the contact's
    ``backlash_stiffness_nm_per_rad`` and ``backlash_damping_nm_s_per_rad`` (a unilateral
    spring-damper: it pushes, never pulls). The motor side and the link are then as with a
    flexible joint (angles reported are the link's). One of the two at a time: a flexible
    joint or backlash. 0 (the default) is the rigid arm, with no second hinge.
    """

    link_length_m: float = 0.3
    link_mass_kg: float = 0.2
    payload_kg: float = 0.5
    payload_radius_m: float = 0.025
    viscous_damping_nm_s_per_rad: float = 0.01
    coulomb_friction_nm: float = 0.18
    joint_stiffness_nm_per_rad: float | None = None  # None: rigid (no flexible joint)
    joint_damping_nm_s_per_rad: float = 0.0  # of the flexible joint; 0 when rigid
    # Stribeck friction (off by default): at rest the friction reaches coulomb_friction_nm +
    # static_friction_nm, the excess decaying as exp(-(|w|/stribeck_speed_rad_s)^
    # stribeck_exponent) with the motor-side speed w
    static_friction_nm: float = 0.0
    stribeck_speed_rad_s: float = 0.1
    stribeck_exponent: float = 2.0
    # the Coulomb level is coulomb_friction_nm (1 + friction_asymmetry) turning positively,
    # (1 - friction_asymmetry) turning negatively
    friction_asymmetry: float = 0.0
    offset_torque_nm: float = 0.0  # a constant torque on the joint (N*m; a cable, a spring)
    backlash_rad: float = 0.0  # total gear free play at the joint (rad); 0: none
    backlash_stiffness_nm_per_rad: float = BACKLASH_CONTACT_STIFFNESS_NM_PER_RAD  # flank contact
    backlash_damping_nm_s_per_rad: float = BACKLASH_CONTACT_DAMPING_NM_S_PER_RAD  # flank contact

    def __post_init__(self) -> None:
        if self.joint_stiffness_nm_per_rad == math.inf:  # rigid, in its one stored form
            object.__setattr__(self, "joint_stiffness_nm_per_rad", None)
        _check("link_length_m", self.link_length_m, high=10.0)
        _check("link_mass_kg", self.link_mass_kg, high=100.0)
        _check("payload_kg", self.payload_kg, low_open=False, high=PAYLOAD_MASS.high)
        _check("payload_radius_m", self.payload_radius_m, high=1.0)
        _check("viscous_damping_nm_s_per_rad", self.viscous_damping_nm_s_per_rad,
               low_open=False, high=1e3)
        _check("coulomb_friction_nm", self.coulomb_friction_nm, low_open=False, high=1e3)
        if self.joint_stiffness_nm_per_rad is not None:
            _check("joint_stiffness_nm_per_rad", self.joint_stiffness_nm_per_rad,
                   high=MAX_JOINT_STIFFNESS_NM_PER_RAD)
        _check("joint_damping_nm_s_per_rad", self.joint_damping_nm_s_per_rad, low_open=False,
               high=1e3)
        _check("static_friction_nm", self.static_friction_nm, low_open=False, high=1e3)
        _check("stribeck_speed_rad_s", self.stribeck_speed_rad_s, low=1e-6, high=1e3)
        _check("stribeck_exponent", self.stribeck_exponent, low=0.1, low_open=False, high=10.0)
        _check("friction_asymmetry", self.friction_asymmetry, low=-0.99, low_open=False,
               high=0.99)
        _check("offset_torque_nm", self.offset_torque_nm, low=-1e4, low_open=False, high=1e4)
        if self.joint_stiffness_nm_per_rad is None and self.joint_damping_nm_s_per_rad != 0:
            raise ParamError(f"joint_damping_nm_s_per_rad ({short(self.joint_damping_nm_s_per_rad)}"
                             f") needs a flexible joint: set joint_stiffness_nm_per_rad too "
                             f"(null/inf = rigid, damping 0)")
        _check("backlash_rad", self.backlash_rad, low_open=False, high=MAX_BACKLASH_RAD)
        _check("backlash_stiffness_nm_per_rad", self.backlash_stiffness_nm_per_rad,
               high=MAX_JOINT_STIFFNESS_NM_PER_RAD)
        _check("backlash_damping_nm_s_per_rad", self.backlash_damping_nm_s_per_rad,
               low_open=False, high=1e3)
        if self.backlash_rad > 0 and self.flexible:
            raise ParamError("backlash_rad and joint_stiffness_nm_per_rad both set: the arm has "
                             "one second hinge, a flexible joint or a backlash; set one (the "
                             "other null or 0)")

    @property
    def flexible(self) -> bool:
        """Whether the arm has the flexible joint (a finite ``joint_stiffness_nm_per_rad``)."""
        return self.joint_stiffness_nm_per_rad is not None

    @property
    def has_backlash(self) -> bool:
        """Whether the arm has a gear free play (``backlash_rad`` > 0)."""
        return self.backlash_rad > 0

    @property
    def two_hinges(self) -> bool:
        """Whether the link rides on a second hinge (a flexible joint or backlash)."""
        return self.flexible or self.has_backlash

    def static_deflection_rad(self, torque_nm):
        """The second hinge's deflection (rad) that holds the link against ``torque_nm``
        (N*m, on the link, a float or an array): tau / k for the flexible joint; with backlash
        the flank's, sign(tau) (w/2 + |tau| / k_contact), 0 at no torque."""
        import numpy as np

        tau = np.asarray(torque_nm, dtype=float)
        if self.flexible:
            return tau / self.joint_stiffness_nm_per_rad
        half = 0.5 * self.backlash_rad
        return np.sign(tau) * (half + np.abs(tau) / self.backlash_stiffness_nm_per_rad)

    def payload_inertia_kg_m2(self, payload_kg: float | None = None) -> float:
        """Payload inertia about its own centre, 2/5*m*r^2 (kg*m^2)."""
        m = self.payload_kg if payload_kg is None else payload_kg
        return 0.4 * m * self.payload_radius_m**2

    def link_inertia_about_joint_kg_m2(self, payload_kg: float | None = None) -> float:
        """Link + payload inertia about the hinge axis, without the motor (kg*m^2)."""
        m = self.payload_kg if payload_kg is None else payload_kg
        link = self.link_mass_kg * self.link_length_m**2 / 3.0
        return link + m * self.link_length_m**2 + self.payload_inertia_kg_m2(m)

    def gravity_moment_nm(self, payload_kg: float | None = None) -> float:
        """m*g*l_c summed over link and payload: the holding torque with the arm horizontal."""
        m = self.payload_kg if payload_kg is None else payload_kg
        return GRAVITY_M_S2 * (self.link_mass_kg * self.link_length_m / 2.0
                               + m * self.link_length_m)

    # -- the flexible joint ------------------------------------------------------------------
    def locked_motor_frequency_hz(self, payload_kg: float | None = None) -> float:
        """The flexible joint's link-side natural frequency, sqrt(k / I_link) / (2 pi) (Hz):
        the link ringing on the spring against a motor held still, gravity and damping left
        out (gravity adds m g l_c = 1.8 N*m/rad at the hanging angle: +0.2 % at the
        recommended k). This is the frequency :meth:`with_flexible_joint` targets."""
        k = self._stiffness()
        return math.sqrt(k / self.link_inertia_about_joint_kg_m2(payload_kg)) / (2 * math.pi)

    def free_frequency_hz(self, motor: MotorParams, payload_kg: float | None = None) -> float:
        """The free two-inertia resonance, sqrt(k (1/I_link + 1/(N^2 J_rotor))) / (2 pi) (Hz):
        motor side and link swinging against each other with no torque on the motor (a current
        drive at zero current); gravity and damping left out."""
        k, i_link = self._stiffness(), self.link_inertia_about_joint_kg_m2(payload_kg)
        return math.sqrt(k * (1 / i_link + 1 / motor.reflected_inertia_kg_m2)) / (2 * math.pi)

    def with_flexible_joint(self, frequency_hz: float = FLEX_FREQUENCY_HZ,
                            damping_ratio: float = FLEX_DAMPING_RATIO,
                            payload_kg: float | None = None) -> ArmParams:
        """This arm with a flexible joint whose locked-motor frequency
        (:meth:`locked_motor_frequency_hz`) is ``frequency_hz`` at ``payload_kg`` (default the
        arm's): k = I_link (2 pi f)^2, c = 2 zeta sqrt(k I_link) (``damping_ratio`` zeta of
        that mode). Defaults: the "unseen dynamics" suite's 15 Hz at zeta 0.05 (at 0.5 kg:
        k = 454 N*m/rad, c = 0.48 N*m*s/rad)."""
        _check("frequency_hz", frequency_hz, high=1e4)
        _check("damping_ratio", damping_ratio, low_open=False, high=10.0)
        i_link = self.link_inertia_about_joint_kg_m2(payload_kg)
        k = i_link * (2 * math.pi * frequency_hz) ** 2
        return replace(self, joint_stiffness_nm_per_rad=k,
                       joint_damping_nm_s_per_rad=2 * damping_ratio * math.sqrt(k * i_link))

    def _stiffness(self) -> float:
        if self.joint_stiffness_nm_per_rad is None:
            raise ParamError("the arm is rigid: joint_stiffness_nm_per_rad is not set")
        return self.joint_stiffness_nm_per_rad


def check_flexible_step(arm: ArmParams, motor: MotorParams, physics_dt_s: float,
                        where: str = "") -> None:
    """A flexible joint's spring and damper are explicit in MuJoCo's semi-implicit update
    (``armsim.model``), stable while h^2 k/mu + 2 h c/mu < 4, mu the two inertias' reduced
    inertia (smallest at payload 0, the bound checked). Refused beyond a quarter of that
    bound, where the step would misstate the resonance by several per cent. A rigid arm
    passes.

    Raises:
        ParamError: the physics step is too long for the joint (``where``: e.g. ", arm 3").
    """
    if not arm.two_hinges:
        return
    h = physics_dt_s
    mu = 1.0 / (1.0 / arm.link_inertia_about_joint_kg_m2(0.0)
                + 1.0 / motor.reflected_inertia_kg_m2)
    if arm.flexible:
        k, c = arm.joint_stiffness_nm_per_rad, arm.joint_damping_nm_s_per_rad
        what = f"the flexible joint (joint_stiffness_nm_per_rad {k:.4g}, damping {c:.4g}"
    else:
        k, c = arm.backlash_stiffness_nm_per_rad, arm.backlash_damping_nm_s_per_rad
        what = f"the backlash contact (backlash_stiffness_nm_per_rad {k:.4g}, damping {c:.4g}"
    if h * h * k / mu + 2.0 * h * c / mu > 1.0:
        freq = math.sqrt(k / mu) / (2 * math.pi)
        raise ParamError(
            f"{what}{where}) resonates at {freq:.3g} Hz with no payload, too fast for "
            f"physics_dt_s {h:g} s (needs h^2 k/mu + 2 h c/mu <= 1, mu = {mu:.3g} kg*m^2); "
            f"lower the stiffness or the physics step")


MAX_COUNTS_PER_REV = 10**12  # far beyond any encoder; a larger int overflows a float
MAX_DELAY_S = 1.0  # a measurement delay beyond a second is not a sensor's


@dataclass(frozen=True)
class SensorParams(_Params):
    """Joint angle measurement: an incremental encoder, optional noise and delay.

    Default: 512 counts per turn in quadrature (2048 edges per motor revolution, maxon encoder
    MR type ML), i.e. 2048 * 43 = 88064 counts per joint revolution.

    ``delay_s`` (s, a whole number of physics steps, 0 to 1 s): the reading at a control
    instant t is that of the angle at t - delay_s (before the episode's start: the initial
    angle); noise, quantisation and sensor faults are those of the instant t. With a flexible
    joint (``ArmParams.joint_stiffness_nm_per_rad``) the angle read is the link's (an encoder at
    the link, non-collocated, of the same resolution).
    """

    counts_per_rev: int = 2048 * 43  # at the joint; 0 = no quantisation
    noise_std_rad: float = 0.0
    delay_s: float = 0.0  # measurement delay (s), a whole number of physics steps
    # the encoder's zero: the reading is the link's angle + offset_rad (so gravity vanishes
    # where the encoder reads offset_rad); added before the quantisation
    offset_rad: float = 0.0

    def __post_init__(self) -> None:
        c = self.counts_per_rev
        if not isinstance(c, int) or isinstance(c, bool) or not 0 <= c <= MAX_COUNTS_PER_REV:
            raise ParamError(f"counts_per_rev must be an integer in [0, 1e12], got "
                             f"{short(c)}")
        _check("noise_std_rad", self.noise_std_rad, low_open=False, high=1.0)
        _check("delay_s", self.delay_s, low_open=False, high=MAX_DELAY_S)
        _check("offset_rad", self.offset_rad, low=-math.pi, low_open=False, high=math.pi)

    @property
    def resolution_rad(self) -> float:
        return 2 * math.pi / self.counts_per_rev if self.counts_per_rev else 0.0

    def delay_steps(self, physics_dt_s: float) -> int:
        """``delay_s`` in physics steps of ``physics_dt_s`` (s).

        Raises:
            ParamError: the delay is not a whole number of physics steps.
        """
        steps = self.delay_s / physics_dt_s
        if abs(steps - round(steps)) > 1e-6:
            raise ParamError(f"sensor delay_s ({self.delay_s:g} s) must be a whole number of "
                             f"physics steps ({physics_dt_s:g} s); it is {steps:.6g} steps")
        return round(steps)


MAX_STEPS = 20_000_000  # physics steps of one run (5.5 h at 1 ms; 64 bytes a step recorded)


@dataclass(frozen=True)
class SimConfig(_Params):
    """Time stepping: the physics step and a control period that is a whole multiple of it."""

    physics_dt_s: float = 1e-3
    control_dt_s: float = 1e-3
    duration_s: float = 8.0
    initial_angle_rad: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        _check("physics_dt_s", self.physics_dt_s, high=0.1)
        _check("control_dt_s", self.control_dt_s, high=10.0)
        _check("duration_s", self.duration_s, high=1e5)
        _check("initial_angle_rad", self.initial_angle_rad, low=-math.pi, low_open=False,
               high=math.pi)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ParamError(f"seed must be an integer >= 0, got {self.seed!r}")
        if not 2 <= self.n_steps <= MAX_STEPS:
            raise ParamError(f"duration_s {self.duration_s:g} s is {self.n_steps} physics steps "
                             f"of {self.physics_dt_s:g} s; allowed: 2 to {MAX_STEPS:.0e} steps")
        ratio = self.control_dt_s / self.physics_dt_s
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ParamError(
                f"control_dt_s ({self.control_dt_s}) must be a whole multiple of physics_dt_s "
                f"({self.physics_dt_s}); ratio is {ratio:.6g}")

    @property
    def steps_per_control(self) -> int:
        return round(self.control_dt_s / self.physics_dt_s)

    @property
    def n_steps(self) -> int:
        return round(self.duration_s / self.physics_dt_s)
