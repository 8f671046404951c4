<!-- Single-link arm on a horizontal hinge, driven through a gearmotor.
     Every number here is the nominal default of armsim.params (ArmParams, MotorParams);
     armsim.model overwrites them from the parameters when it builds the model, and
     tests/test_core_arm.py checks that the two agree. Sources: arm_models/README.md. -->
<mujoco model="arm">
  <compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" density="0"/>
    </default>
    <!-- armature = N^2 * J_rotor = 43^2 * 142e-7 = 0.0262558 kg*m^2 (maxon RE 40 + GP 42 C 43:1)
         damping = bearing viscous term (assumed); frictionloss = no-load current * Kt * N.
         armsim builds the model with damping 0 and rigid friction rows: the coupled motor step
         carries b, and adds the gearbox's loss to frictionloss every step (README.md) -->
    <default class="gearmotor">
      <joint type="hinge" axis="0 1 0" armature="0.0262558" damping="0.01" frictionloss="0.18"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.5">
      <geom class="visual" name="post" type="box" pos="0 0.06 -0.25" size="0.02 0.02 0.25"
            rgba="0.35 0.35 0.4 1"/>
      <geom class="visual" name="motor_can" type="cylinder" pos="0 0.05 0" euler="1.5708 0 0"
            size="0.02 0.03" rgba="0.2 0.2 0.2 1"/>
      <body name="link">
        <joint class="gearmotor" name="shoulder"/>
        <!-- thin rod, 0.2 kg, 0.3 m: I_com = m l^2 / 12 = 0.0015 kg*m^2 about x and y -->
        <inertial pos="0 0 -0.15" mass="0.2" diaginertia="0.0015 0.0015 1e-6"/>
        <geom class="visual" name="link_geom" type="capsule" fromto="0 0 0 0 0 -0.3" size="0.012"
              rgba="0.85 0.45 0.1 1"/>
        <body name="payload" pos="0 0 -0.3">
          <!-- solid sphere, r = 0.025 m: I = 2/5 m r^2; mass set by armsim at build and run time -->
          <inertial pos="0 0 0" mass="0.5" diaginertia="0.000125 0.000125 0.000125"/>
          <geom class="visual" name="payload_geom" type="sphere" size="0.025"
                rgba="0.15 0.4 0.85 1"/>
        </body>
      </body>
    </body>

    <!-- Visual-only ghost that shows the commanded angle: a mocap body at the hinge. -->
    <body name="ghost" mocap="true" pos="0 0 0.5">
      <geom class="visual" name="ghost_link" type="capsule" fromto="0 0 0 0 0 -0.3" size="0.011"
            rgba="0.2 0.8 0.3 0.35"/>
    </body>
  </worldbody>

  <actuator>
    <!-- joint torque (N*m) computed by the Python motor model (armsim.motor) each physics step -->
    <motor name="motor" joint="shoulder" gear="1"/>
  </actuator>
</mujoco>
