<!--
  The paper's 3-DOF spatial arm (section 4.1).

  m1 = m2 = m3 = 1 kg, l2 = l3 = 0.5 m, centre of mass at mid-link,
  I_z1 = I_x2 = I_x3 = 4.15e-4, I_y2 = I_z2 = 2.1e-2, I_y3 = I_z3 = 0.39e-2 kg m^2.
  Frames: shoulder at the origin (link 1 has no length); base yaw joint q1 about z;
  links 2 and 3 lie along their local x axis; q2 is the elevation from the horizontal
  (hinge about -y, so q2 > 0 lifts the arm), q3 is relative to link 2.
  q(0) = [45, 53, -35.4] deg puts the end-effector site at ~[0.55, 0.55, 0.55] m.
  Link 1's I_x1, I_y1 are not given by the paper and never enter the dynamics (link 1
  only turns about z with its centre of mass on the axis); they are set equal to I_z1.
  Contacts are off; the joints are driven by torque motors (gear 1, unlimited).
-->
<mujoco model="ppcr_arm3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable" eulerdamp="disable"/>
  </option>
  <default>
    <joint type="hinge" damping="0" armature="0" limited="false"/>
    <geom contype="0" conaffinity="0" type="capsule" size="0.02" rgba="0.6 0.6 0.7 1" mass="0"/>
    <motor ctrllimited="false" gear="1"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="q1" axis="0 0 1"/>
      <inertial pos="0 0 0" mass="1" diaginertia="4.15e-4 4.15e-4 4.15e-4"/>
      <geom type="cylinder" fromto="0 0 -0.05 0 0 0" size="0.04"/>
      <body name="link2" pos="0 0 0">
        <joint name="q2" axis="0 -1 0"/>
        <inertial pos="0.25 0 0" mass="1" diaginertia="4.15e-4 2.1e-2 2.1e-2"/>
        <geom fromto="0 0 0 0.5 0 0"/>
        <body name="link3" pos="0.5 0 0">
          <joint name="q3" axis="0 -1 0"/>
          <inertial pos="0.25 0 0" mass="1" diaginertia="4.15e-4 0.39e-2 0.39e-2"/>
          <geom fromto="0 0 0 0.5 0 0"/>
          <site name="ee" pos="0.5 0 0" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="q1"/>
    <motor name="tau2" joint="q2"/>
    <motor name="tau3" joint="q3"/>
  </actuator>
</mujoco>
