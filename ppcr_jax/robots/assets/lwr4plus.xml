<!--
  KUKA LWR4+ (7-DOF) for the paper's section 4.2 experiments.

  Where the numbers come from (all of them are in ppcr_jax/data/lwr4plus.json; see
  ppcr_jax/data/SOURCES.md section 1):
  * Body tree, joint axes and inertials: the AUTh-ARL MuJoCo model
    (github.com/iSaran/robamine @ 40cbb5e, robamine/envs/assets/xml/lwr/lwr_robot.xml,
    "Model :: KUKA LWR4+ Source: https://github.com/auth-arl/autharl_core").
    Bodies are translated only (no body rotations): at q = 0 every frame is parallel to
    the world frame and the arm points straight up along +z.
  * Kinematics: the standard DH table of the LWR4+, d = [0.3105, 0, 0.4, 0, 0.39, 0, 0.078] m,
    a = 0, alpha = [pi/2, -pi/2, -pi/2, pi/2, pi/2, -pi/2, 0]. It equals this chain with
    q_DH = q_MJCF and the same flange frame (tests/test_lwr4plus_model.py checks it).
    AUTh has 0.31 m from the base to A2; we replace the lwr_arm_1_link -> lwr_arm_2_link
    offset 0.2 by 0.2005 (base-to-A2 0.11 + 0.2005 = 0.3105 m, as ISIR, Piaggio and every
    DH table have it), following the JSON's recommended_choice. The other offsets are
    AUTh's: 0.2 + 0.2 = 0.4 (A2-A4), 0.2 + 0.19 = 0.39 (A4-A6), 0.078 (A6-flange).
    Pitch axes A2/A4/A6 at 0.3105 / 0.7105 / 1.1005 m, flange at 1.1785 m at q = 0.
  * Inertials: AUTh mass and COM position as written; the tensor is the JSON's
    fullinertia_in_body_frame_DERIVED (= R(quat) diag(diaginertia) R^T of AUTh's
    quat + diaginertia; about the COM, body-frame axes). The AUTh inertias are shape-based
    estimates (MuJoCo mesh inertia of the STL meshes with uniform density, then mass-scaled):
    high confidence that they are the lab's simulator values, LOW confidence that they are
    physically accurate. Moving mass (links 1-7) 13.71026 kg; the fixed base link
    (1.45916 kg) is kept for completeness but never enters the dynamics.

  Names: joints j1..j7 (paper / KUKA A1..A7 numbering). AUTh's 0-based joint names map as
  lwr_arm_{i-1}_joint -> j{i}; body names are AUTh's (lwr_arm_base_link, lwr_arm_1_link ..
  lwr_arm_7_link). The site "flange" is the origin of lwr_arm_7_link (the flange plane;
  z along the A7 axis, pointing out of the flange).

  Departures from AUTh:
  * Joint damping: AUTh has 1e-3 N m s/rad on every joint; we drop it (damping = 0,
    armature = 0) so the controller sees exactly the rigid-body model M(q), C, g(q).
    With no damping, MuJoCo's implicit damping in Euler ("eulerdamp") does nothing, so it
    is disabled: MJX would otherwise factorise M a second time every step.
  * Joint limits +-170 / +-120 deg are declared (limited="true") but constraints are
    disabled in <option><flag>, so neither MuJoCo C nor MJX creates constraint rows:
    the limits are informative only (read them from jnt_range; they are not enforced).
  * Contacts are disabled too; geoms are capsule visuals only (contype = conaffinity = 0,
    mass = 0; AUTh's STL meshes are not available here).
  * Actuators: AUTh defines none; we add one torque motor per joint (gear 1, unlimited).
-->
<mujoco model="lwr4plus">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable" constraint="disable" eulerdamp="disable"/>
  </option>
  <default>
    <joint type="hinge" damping="0" armature="0" limited="true"/>
    <default class="a">
      <joint range="-2.96706 2.96706"/>
    </default>
    <default class="b">
      <joint range="-2.0944 2.0944"/>
    </default>
    <geom contype="0" conaffinity="0" type="capsule" size="0.06" rgba="1 0.45 0.1 1" mass="0"/>
    <motor ctrllimited="false" gear="1"/>
  </default>
  <worldbody>
    <body name="lwr_arm_base_link" pos="0 0 0">
      <inertial pos="3.12359e-09 1.21521e-08 0.0563907" mass="1.45916"
                fullinertia="0.00295708 0.00295708 0.00388174 0 0 0"/>
      <geom type="cylinder" fromto="0 0 0 0 0 0.11" size="0.07" rgba="0.3 0.3 0.3 1"/>
      <body name="lwr_arm_1_link" pos="0 0 0.11">
        <joint name="j1" class="a" axis="0 0 1"/>
        <inertial pos="-5.51768e-08 0.0386931 0.151891" mass="2.59818"
                  fullinertia="0.0140598 0.0132166295292 0.00593429047076 0 0 -0.00304055153664"/>
        <geom fromto="0 0 0 0 0 0.2005"/>
        <body name="lwr_arm_2_link" pos="0 0 0.2005">
          <joint name="j2" class="b" axis="0 -1 0"/>
          <inertial pos="-7.75033e-08 -0.0370809 0.0615321" mass="2.61292"
                    fullinertia="0.0161827 0.0149762339758 0.00626287602415 4.84297620892e-09 5.14987181904e-09 -0.00431396422243"/>
          <geom fromto="0 0 0 0 0 0.2"/>
          <body name="lwr_arm_3_link" pos="0 0 0.2">
            <joint name="j3" class="a" axis="0 0 1"/>
            <inertial pos="5.51768e-08 -0.0386931 0.151891" mass="2.59818"
                      fullinertia="0.0140598 0.0132166295292 0.00593429047076 0 0 0.00304055153664"/>
            <geom fromto="0 0 0 0 0 0.2"/>
            <body name="lwr_arm_4_link" pos="0 0 0.2">
              <joint name="j4" class="b" axis="0 1 0"/>
              <inertial pos="7.75034e-08 0.0370809 0.0615321" mass="2.61292"
                        fullinertia="0.0161827 0.0149762339758 0.00626287602415 4.84297622478e-09 -5.14987181621e-09 0.00431396422243"/>
              <geom fromto="0 0 0 0 0 0.2"/>
              <body name="lwr_arm_5_link" pos="0 0 0.2">
                <joint name="j5" class="a" axis="0 0 1"/>
                <inertial pos="0.000424356 0.0295884 0.110885" mass="1.94073"
                          fullinertia="0.00893393743874 0.00864890148067 0.0043093910806 -3.37991812642e-05 -3.81196180813e-05 -0.00270664424007"/>
                <geom fromto="0 0 0 0 0 0.19" size="0.055"/>
                <body name="lwr_arm_6_link" pos="0 0 0.19">
                  <joint name="j6" class="b" axis="0 -1 0"/>
                  <inertial pos="-1.50692e-06 -0.0139838 -0.00115913" mass="1.27744"
                            fullinertia="0.0023235503465 0.00285877556701 0.00246875408649 -1.15874565529e-07 2.07646890809e-07 3.21008683345e-05"/>
                  <geom fromto="0 0 0 0 0 0.058" size="0.05"/>
                  <body name="lwr_arm_7_link" pos="0 0 0.078">
                    <joint name="j7" class="a" axis="0 0 1"/>
                    <inertial pos="2.16814e-11 -3.56328e-11 -0.00866882" mass="0.0698888"
                              fullinertia="2.5223e-05 2.5223e-05 4.69429e-05 0 0 0"/>
                    <geom type="cylinder" fromto="0 0 -0.02 0 0 0" size="0.04" rgba="0.3 0.3 0.3 1"/>
                    <site name="flange" pos="0 0 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="tau1" joint="j1"/>
    <motor name="tau2" joint="j2"/>
    <motor name="tau3" joint="j3"/>
    <motor name="tau4" joint="j4"/>
    <motor name="tau5" joint="j5"/>
    <motor name="tau6" joint="j6"/>
    <motor name="tau7" joint="j7"/>
  </actuator>
</mujoco>
