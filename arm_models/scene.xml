<!-- Scene for armsim: the arm plus floor, light, camera, and settings that render fast in
     software GL (no shadow map, no multisampling). -->
<mujoco model="arm scene">
  <include file="arm.xml"/>

  <option timestep="0.001" gravity="0 0 -9.81" integrator="Euler"/>

  <visual>
    <global offwidth="1920" offheight="1080"/>
    <quality shadowsize="0" offsamples="0"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.68 0.85" rgb2="0.95 0.95 0.97"
             width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.82 0.82 0.85"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 -1 2" dir="0 0.5 -1" castshadow="false"/>
    <geom class="visual" name="floor" type="plane" size="2 2 0.05" material="grid"/>
    <!-- looks along +y at the hinge, so the arm swings in the image plane -->
    <camera name="side" pos="0 -1.05 0.5" xyaxes="1 0 0 0 0 1" fovy="45"/>
  </worldbody>
</mujoco>
