"""The MJCF model: load a scene, check that it has what armsim needs, write the parameters into
it, and compile one arm or N arms side by side in one model.

Elements are reached by name (``JOINT``, ``LINK``, ...), never by index. The MJCF in
``arm_models/`` carries the nominal values of ``armsim.params``; :func:`apply_params` writes
the parameters of a run over them, so the dataclasses are the one source of every number a
run uses (``tests/test_core_arm.py`` checks that the MJCF's nominal values equal them).

Besides the numbers, every build (the shipped scene or a custom MJCF alike) applies three
settings that the motor coupling of ``armsim.motor`` relies on:

* the joint's ``damping`` is 0: the bearing's viscous term b is part of the coupled motor step,
  which writes it, with the motor's electrical damping, into the armature and ``ctrl`` (the
  XML's ``damping`` attribute still carries the nominal b, the one source of that number);
* the joint's friction rows are rigid (:func:`friction_rows`): the Coulomb friction and the
  gear's loss, written into ``frictionloss`` every step, stop the joint within one step when
  they can, which makes the row's work never positive;
* MuJoCo's collision stage is disabled (``<flag contact="disable"/>``) when no geom pair of
  the model can collide (every geom of the shipped scene is visual: contype = conaffinity = 0,
  no explicit pairs), which saves part of every ``mj_step`` and changes no result. A custom
  MJCF whose geoms can collide keeps its contacts.

**The flexible joint** (``ArmParams.joint_stiffness_nm_per_rad`` set): :func:`apply_params`
adds to the link body a second hinge, ``FLEX`` ("flex"), after the shoulder, on its axis and
anchor, with the spring's stiffness and damping (no armature, friction or limits). The link's
angle is then q_shoulder + q_flex and MuJoCo's joint-space inertia of the pair is

    M = [[I_link + A, I_link], [I_link, I_link]],   A = the shoulder's armature (N^2 J_rotor),

which, in the motor angle theta_m = q_shoulder and the link angle theta_l = q_shoulder + q_flex,
is the two-inertia model A theta_m'' = tau_motor + k q_flex + c q_flex' (+ the shoulder's
friction), I_link theta_l'' = -k q_flex - c q_flex' + tau_gravity (row 1 minus row 2 of
M qacc = f; ``tests/test_flex_delay.py`` checks both frequencies). The MJCF needs no change.
A flexible model integrates joint damping explicitly (``eulerdamp`` disabled): the flex
damper is then part of the same semi-implicit update as everything else, so the rigid arms of
a mixed batch take exactly the steps they take alone and the friction rows keep the metric of
the update (see above); the plant refuses a step too long for that (``armsim.plant``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from armsim.errors import UserError, cut
from armsim.io import input_file
from armsim.params import ArmParams, MotorParams

MODEL_DIR = Path(__file__).resolve().parent.parent / "arm_models"
DEFAULT_XML = MODEL_DIR / "scene.xml"
JOINT, LINK, PAYLOAD, ACTUATOR, GHOST = "shoulder", "link", "payload", "motor", "ghost"
FLEX = "flex"  # the flexible joint's hinge, added by apply_params (never in the MJCF)
PAYLOAD_GEOM, LINK_GEOM, GHOST_GEOM, CAMERA = "payload_geom", "link_geom", "ghost_link", "side"
PAYLOAD_RGBA = (0.15, 0.4, 0.85, 1.0)
ARM_SPACING_M = 0.8  # between the hinges of batched arms, along x
FRICTION_IMPEDANCE = 0.9999  # the friction rows' impedance d: rigid up to 1e-4
BACKLASH_IMPEDANCE = 1e-4  # the backlash flanks' impedance d (mjMINIMP): a pure spring-damper


def friction_rows(physics_dt_s: float) -> tuple[list[float], list[float]]:
    """solreffriction and solimpfriction of the joint: impedance d = 0.9999 at any violation,
    time constant 2h/d, so that MuJoCo's reference damping 2/(d timeconst) is 1/h: "stop the
    joint within this step if the friction can". With it the row's force f and the end speed
    w1 satisfy f w1 <= 0 in every step (the gear's and the Coulomb loss are never negative);
    MuJoCo's default (0.02 s) makes the row a soft velocity servo that can push the joint
    forward while it brakes hard."""
    d = FRICTION_IMPEDANCE
    return [2.0 * physics_dt_s / d, 1.0], [d, d, 0.001, 0.5, 2.0]


class ModelError(UserError):
    """The MJCF file is missing, does not parse, or lacks a named element armsim needs."""


def load_spec(xml_path: Path | str = DEFAULT_XML) -> mujoco.MjSpec:
    """Parse the MJCF and check that it has every named element armsim needs."""
    xml_path = input_file(xml_path, "MJCF file", ModelError)
    try:
        spec = mujoco.MjSpec.from_file(str(xml_path))
    except Exception as exc:  # mujoco raises ValueError with a multi-line text
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ModelError(f"{cut(xml_path)}: does not parse: {cut(first, 200)}") from None
    named = {"joint": (spec.joint, JOINT), "body": (spec.body, LINK),
             "payload body": (spec.body, PAYLOAD), "actuator": (spec.actuator, ACTUATOR),
             "ghost body": (spec.body, GHOST), "payload geom": (spec.geom, PAYLOAD_GEOM),
             "link geom": (spec.geom, LINK_GEOM), "ghost geom": (spec.geom, GHOST_GEOM),
             "camera": (spec.camera, CAMERA)}
    for what, (find, name) in named.items():
        if find(name) is None:
            raise ModelError(f"{cut(xml_path)}: lacks the {what} named '{name}'")
    if spec.joint(FLEX) is not None:
        raise ModelError(f"{cut(xml_path)}: the joint name '{FLEX}' is armsim's flexible joint "
                         f"(ArmParams.joint_stiffness_nm_per_rad); rename that joint")
    return spec


def apply_params(spec: mujoco.MjSpec, arm: ArmParams, motor: MotorParams,
                 physics_dt_s: float) -> None:
    """Write every physical number of the parameters into the spec (geoms only if present)."""
    length = arm.link_length_m
    link = spec.body(LINK)
    link.mass = arm.link_mass_kg
    link.ipos = [0.0, 0.0, -length / 2]
    rod = arm.link_mass_kg * length**2 / 12.0
    link.inertia = [rod, rod, 1e-6]
    payload = spec.body(PAYLOAD)
    payload.pos = [0.0, 0.0, -length]
    payload.mass = arm.payload_kg
    payload.inertia = [arm.payload_inertia_kg_m2()] * 3
    if spec.geom(PAYLOAD_GEOM) is not None:
        spec.geom(PAYLOAD_GEOM).size = [arm.payload_radius_m, 0, 0]
    for name in (LINK_GEOM, GHOST_GEOM):
        if spec.geom(name) is not None:
            spec.geom(name).fromto = [0, 0, 0, 0, 0, -length]
    joint = spec.joint(JOINT)
    joint.armature = motor.reflected_inertia_kg_m2
    # b (arm.viscous_damping_nm_s_per_rad) is part of the coupled motor step (armsim.motor)
    joint.damping = [0.0, 0.0, 0.0]
    joint.frictionloss = arm.coulomb_friction_nm  # the plant adds the gear's loss each step
    joint.solref_friction, joint.solimp_friction = friction_rows(physics_dt_s)
    spec.option.timestep = physics_dt_s
    flex = spec.joint(FLEX)
    if not arm.two_hinges:
        if flex is not None:  # a copy of a flexible arm's spec
            spec.delete(flex)
        return
    if flex is None:
        flex = link.add_joint(name=FLEX, type=mujoco.mjtJoint.mjJNT_HINGE)
    flex.axis, flex.pos = list(joint.axis), list(joint.pos)
    flex.springref, flex.armature, flex.frictionloss = 0.0, 0.0, 0.0
    if arm.flexible:
        flex.stiffness = [arm.joint_stiffness_nm_per_rad, 0.0, 0.0]
        flex.damping = [arm.joint_damping_nm_s_per_rad, 0.0, 0.0]
        flex.limited = False
        return
    flex.stiffness, flex.damping = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]  # free inside the play
    half = 0.5 * arm.backlash_rad
    flex.limited, flex.range, flex.margin = True, [-half, half], 0.0
    flex.solref_limit, flex.solimp_limit = backlash_rows(arm, motor)


def backlash_rows(arm: ArmParams, motor: MotorParams) -> tuple[list[float], list[float]]:
    """solreflimit and solimplimit of the backlash's flanks: a spring-damper of the contact's
    stiffness K (N*m/rad) and damping C (N*m*s/rad) in the flex hinge's torque.

    MuJoCo's soft limit with impedance d (constant: solimp d0 = dwidth = d) and the direct
    solref (-S, -D) gives the force f = -(d a0 + D v + S r) / (d A + (1 - d) A0) at a
    penetration r (< 0) and speed v, with a0 the unconstrained acceleration, A the hinge's
    inverse inertia now and A0 = 1/mu its value at compile time (dof_invweight0; mu the
    reduced inertia of link and reflected rotor, constant for two coaxial hinges). With
    d = 1e-4 (MuJoCo's smallest) the force is -(K r + C v) to 1e-4 for S = K A0 (1 - d) and
    D = C A0 (1 - d), however the coupled motor step changes the shoulder's armature; being a
    limit, it only pushes (the flank never pulls the link back). A0 follows the payload
    (``mj_setConst``): :func:`refresh_backlash_rows` rescales S and D to it.
    ``tests/test_backlash.py`` checks the static deflection, the contact time and the
    restitution."""
    d = BACKLASH_IMPEDANCE
    mu = 1.0 / (1.0 / arm.link_inertia_about_joint_kg_m2() + 1.0 / motor.reflected_inertia_kg_m2)
    scale = (1.0 - d) / mu  # S / K
    return ([-arm.backlash_stiffness_nm_per_rad * scale,
             -arm.backlash_damping_nm_s_per_rad * scale], [d, d, 0.001, 0.5, 2.0])


def refresh_backlash_rows(model: mujoco.MjModel, arms: Sequence[ArmParams],
                          flex_joints: Sequence[int]) -> None:
    """Rescale each backlash flank's solreflimit to the model's dof_invweight0 now (after
    ``mj_setConst``, e.g. a payload change), so that the flank stays -(K r + C v)
    (:func:`backlash_rows`). ``flex_joints``: each arm's flex joint id (-1: none)."""
    scale = 1.0 - BACKLASH_IMPEDANCE
    for arm, j in zip(arms, flex_joints, strict=True):
        if arm.has_backlash and j >= 0:
            a0 = scale * float(model.dof_invweight0[model.jnt_dofadr[j]])
            model.jnt_solref[j] = (-arm.backlash_stiffness_nm_per_rad * a0,
                                   -arm.backlash_damping_nm_s_per_rad * a0)


def prefix(k: int) -> str:
    """Name prefix of arm k in a batched model (arm 0 keeps the plain names)."""
    return "" if k == 0 else f"a{k}_"


def _compile(spec: mujoco.MjSpec, xml_path: Path | str) -> mujoco.MjModel:
    try:
        model = spec.compile()
    except ValueError as exc:  # e.g. an element with impossible attributes
        first = (str(exc).strip().splitlines() or ["ValueError"])[0]
        raise ModelError(f"{cut(xml_path)}: does not compile: {cut(first, 200)}") from None
    if not can_collide(model):
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


def check_model(model: mujoco.MjModel, xml_path: Path | str = DEFAULT_XML) -> None:
    """The named elements must be what the plant assumes, or a run would silently simulate
    other physics: the joint a hinge of the link, the only joint of the link; the payload a
    body fixed to the link; the ghost a mocap body; the actuator a plain motor (gain 1, no
    dynamics, bias or limits) on the joint with gear 1 (armsim's motor model computes the
    joint torque itself, the gearbox included: ``MotorParams.gear_ratio``), and the only
    actuator on that joint.

    Raises:
        ModelError: naming the file, the element and what is required.
    """
    def fail(msg: str) -> ModelError:
        return ModelError(f"{cut(xml_path)}: {msg}")

    obj = mujoco.mjtObj

    def idx(kind, name: str) -> int:
        return mujoco.mj_name2id(model, kind, name)

    joint, link = idx(obj.mjOBJ_JOINT, JOINT), idx(obj.mjOBJ_BODY, LINK)
    payload, ghost = idx(obj.mjOBJ_BODY, PAYLOAD), idx(obj.mjOBJ_BODY, GHOST)
    act = idx(obj.mjOBJ_ACTUATOR, ACTUATOR)
    jtype = mujoco.mjtJoint(int(model.jnt_type[joint])).name.removeprefix("mjJNT_").lower()
    if jtype != "hinge":
        raise fail(f"the joint '{JOINT}' must be a hinge, not a {jtype} joint")
    if model.jnt_bodyid[joint] != link:
        raise fail(f"the joint '{JOINT}' must belong to the body '{LINK}'")
    flex = idx(obj.mjOBJ_JOINT, FLEX)
    joints = 1 if flex < 0 else 2
    if model.body_jntnum[link] != joints:
        raise fail(f"the body '{LINK}' must have one joint, '{JOINT}'; it has "
                   f"{int(model.body_jntnum[link])}")
    if flex >= 0 and not (model.jnt_bodyid[flex] == link and model.jnt_type[flex] ==
                          mujoco.mjtJoint.mjJNT_HINGE and flex == joint + 1 and
                          np.array_equal(model.jnt_axis[flex], model.jnt_axis[joint]) and
                          np.array_equal(model.jnt_pos[flex], model.jnt_pos[joint])):
        raise fail(f"the joint '{FLEX}' must be a hinge of '{LINK}' after '{JOINT}', on its "
                   f"axis and anchor (armsim.model.apply_params adds it)")
    if model.body_parentid[payload] != link or model.body_jntnum[payload] != 0:
        raise fail(f"the body '{PAYLOAD}' must be a child of '{LINK}' without a joint of its "
                   f"own (the payload hangs on the link)")
    if model.body_mocapid[ghost] < 0:
        raise fail(f"the body '{GHOST}' must be a mocap body (mocap=\"true\"): it shows the "
                   f"reference and must not take part in the physics")
    if model.actuator_trntype[act] != mujoco.mjtTrn.mjTRN_JOINT or \
            model.actuator_trnid[act, 0] != joint:
        raise fail(f"the actuator '{ACTUATOR}' must drive the joint '{JOINT}'")
    gear = model.actuator_gear[act]
    if gear[0] != 1.0 or np.any(gear[1:] != 0.0):
        raise fail(f"the actuator '{ACTUATOR}' must have gear=\"1\" (the motor model gives "
                   f"the joint torque, gearbox included: motor.gear_ratio), got gear "
                   f"{gear[0]:g}")
    plain = (model.actuator_dyntype[act] == mujoco.mjtDyn.mjDYN_NONE
             and model.actuator_gaintype[act] == mujoco.mjtGain.mjGAIN_FIXED
             and model.actuator_gainprm[act, 0] == 1.0
             and model.actuator_biastype[act] == mujoco.mjtBias.mjBIAS_NONE)
    if not plain:
        raise fail(f"the actuator '{ACTUATOR}' must be a plain <motor> (torque = control; "
                   f"no gain, bias or dynamics of its own)")
    if model.actuator_ctrllimited[act] or model.actuator_forcelimited[act]:
        raise fail(f"the actuator '{ACTUATOR}' must not limit its control or force "
                   f"(ctrlrange, forcerange): the drive's current limit is motor."
                   f"current_limit_a")
    for k in range(model.nu):
        if k != act and model.actuator_trntype[k] == mujoco.mjtTrn.mjTRN_JOINT and \
                model.actuator_trnid[k, 0] == joint:
            other = mujoco.mj_id2name(model, obj.mjOBJ_ACTUATOR, k) or f"#{k}"
            raise fail(f"only the actuator '{ACTUATOR}' may drive the joint '{JOINT}'; "
                       f"'{cut(other, 40)}' drives it too")


def check_offscreen(model: mujoco.MjModel, width: int, height: int,
                    xml_path: Path | str = DEFAULT_XML, flags: str = "--width/--height"
                    ) -> None:
    """A video of ``width`` x ``height`` must fit the model's offscreen framebuffer
    (``<visual><global offwidth=... offheight=...>``); checked before a run, not after."""
    ow, oh = int(model.vis.global_.offwidth), int(model.vis.global_.offheight)
    if width > ow or height > oh:
        raise ModelError(f"{cut(xml_path)}: a video of {width}x{height} does not fit its "
                         f"offscreen framebuffer of {ow}x{oh}; lower {flags} or raise "
                         f"<visual><global offwidth/offheight> in the MJCF")


def can_collide(model: mujoco.MjModel) -> bool:
    """Whether any geom pair of the model may collide: an explicit pair, or some geom's
    contype sharing a bit with some geom's conaffinity."""
    contype = int(np.bitwise_or.reduce(model.geom_contype)) if model.ngeom else 0
    conaffinity = int(np.bitwise_or.reduce(model.geom_conaffinity)) if model.ngeom else 0
    return model.npair > 0 or (contype & conaffinity) != 0


def build_model(arms: Sequence[ArmParams], motors: Sequence[MotorParams], physics_dt_s: float,
                xml_path: Path | str = DEFAULT_XML, check: bool = True) -> mujoco.MjModel:
    """The scene with one arm per entry of ``arms`` (and of ``motors``, the same length),
    checked by :func:`check_model` (``check=False``: for a test's own variant of the scene,
    such as one with MuJoCo's native ``<dcmotor>``).

    Arm 0 is the scene's own arm, with its geoms, ghost and camera. Arms 1.. are its physics
    only, ``ARM_SPACING_M`` apart along x: the link and payload bodies with their inertials,
    joint and actuator, and no geoms or static bodies (all visual here), which halves the
    kinematics MuJoCo computes per arm. Only arm 0 is ever rendered.
    """
    if len(arms) != len(motors) or not arms:
        raise ValueError("need as many motors as arms, at least one")
    spec = load_spec(xml_path)
    apply_params(spec, arms[0], motors[0], physics_dt_s)
    explicit_damping = any(a.flexible for a in arms)  # see the module docstring
    if len(arms) == 1:
        model = _compile(spec, xml_path)
        if check:
            check_model(model, xml_path)
        if explicit_damping:
            model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
        return model
    if check:
        check_model(_compile(spec.copy(), xml_path), xml_path)  # arm 0; the others are copies
    template = spec.copy()

    def physics_only(arm: ArmParams, motor: MotorParams) -> mujoco.MjSpec:
        copy = template.copy()
        apply_params(copy, arm, motor, physics_dt_s)
        for geom in list(copy.body(LINK).find_all(mujoco.mjtObj.mjOBJ_GEOM)):
            copy.delete(geom)
        return copy

    shared = physics_only(arms[0], motors[0])
    base_pos = np.asarray(shared.body(LINK).parent.pos, dtype=float)
    for k in range(1, len(arms)):
        same = arms[k] == arms[0] and motors[k] == motors[0]
        source = shared.copy() if same else physics_only(arms[k], motors[k])
        frame = spec.worldbody.add_frame(pos=list(base_pos + [ARM_SPACING_M * k, 0.0, 0.0]))
        frame.attach_body(source.body(LINK), prefix(k), "")
    model = _compile(spec, xml_path)
    # The arms never interact, so every arm is its own constraint island; building and solving
    # hundreds of one-row islands costs about twice one Newton solve over all the friction
    # rows at once. That solve shares one line search across arms, so it is run to a tighter
    # tolerance (1e-10 instead of 1e-8) to give each arm its own forces within 1e-9
    # (tests/test_plant.py).
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_ISLAND
    model.opt.tolerance = min(model.opt.tolerance, 1e-10)
    if explicit_damping:
        model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    return model
