<!--
  humanoid15: the 15-body humanoid of grove_rl (written for this project, Apache-2.0).

  Bodies, in this exact order (the order of the state tensors and of the pose encoding):
    pelvis, torso, head,
    right_upper_arm, right_lower_arm, right_hand,
    left_upper_arm, left_lower_arm, left_hand,
    right_thigh, right_shin, right_foot,
    left_thigh, left_shin, left_foot
  Conventions: z up, metres, the body faces +x, its left is +y. Every body frame is
  declared without rotation, so at the rest pose (all joint angles 0: standing upright,
  arms hanging at the sides, feet flat) every body frame is aligned with the world frame.
  A body's frame origin is its proximal joint (pelvis: hip-joint centre line; torso: lower
  back; head: base of the neck; arm segments: shoulder, elbow, wrist; leg segments: hip,
  knee, ankle). Joint angle signs: positive = flexion (forward bend of the spine, head
  nodding forward, arm raised forward, elbow bend, hip flexion, knee bend), positive
  abduction moves a limb away from the midline (hip_x, shoulder_x: mirrored axes), positive
  ankle_y = plantar flexion; abdomen_x/z, neck_x/z, hip_z, shoulder_z and ankle_x are plain
  rotations about +x or +z, not mirrored. Several hinges in one body compose in the order
  listed (x, then y, then z): the body's rotation relative to its parent is Rx Ry Rz.
  Height 1.74 m; segment lengths follow adult proportions.
-->
<mujoco model="humanoid15">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.004" iterations="20" integrator="implicitfast"/>
  <size memory="4M"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <map znear="0.02"/>
  </visual>
  <default>
    <joint type="hinge" limited="true" damping="2" armature="0.02" stiffness="0"/>
    <geom type="capsule" condim="3" friction="1.0 0.05 0.05" density="1000" rgba="0.8 0.6 0.45 1"
          solref="0.01 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1"/>
    <default class="big_joint">
      <joint damping="5" armature="0.03"/>
    </default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light name="key" pos="0 0 4" dir="0 0 -1" directional="true" castshadow="false"/>
    <geom name="floor" type="plane" size="50 50 0.1" material="grid" rgba="1 1 1 1"/>
    <body name="pelvis" pos="0 0 0.975">
      <freejoint name="root"/>
      <geom name="pelvis" fromto="0 -0.06 0 0 0.06 0" size="0.09"/>
      <body name="torso" pos="0 0 0.10">
        <joint name="abdomen_x" axis="1 0 0" range="-35 35" class="big_joint"/>
        <joint name="abdomen_y" axis="0 1 0" range="-30 90" class="big_joint"/>
        <joint name="abdomen_z" axis="0 0 1" range="-45 45" class="big_joint"/>
        <geom name="waist" fromto="0 0 0.02 0 0 0.22" size="0.10"/>
        <geom name="chest" fromto="0 -0.10 0.33 0 0.10 0.33" size="0.10"/>
        <body name="head" pos="0 0 0.45">
          <joint name="neck_x" axis="1 0 0" range="-40 40"/>
          <joint name="neck_y" axis="0 1 0" range="-50 60"/>
          <joint name="neck_z" axis="0 0 1" range="-70 70"/>
          <geom name="neck" fromto="0 0 0 0 0 0.06" size="0.045"/>
          <geom name="head" type="sphere" pos="0.01 0 0.12" size="0.10"/>
        </body>
        <body name="right_upper_arm" pos="0 -0.21 0.40">
          <joint name="right_shoulder_x" axis="-1 0 0" range="-20 160"/>
          <joint name="right_shoulder_y" axis="0 -1 0" range="-60 170"/>
          <joint name="right_shoulder_z" axis="0 0 1" range="-90 90"/>
          <geom name="right_upper_arm" fromto="0 0 -0.02 0 0 -0.27" size="0.045"/>
          <body name="right_lower_arm" pos="0 0 -0.29">
            <joint name="right_elbow" axis="0 -1 0" range="0 150"/>
            <geom name="right_lower_arm" fromto="0 0 -0.02 0 0 -0.24" size="0.038"/>
            <body name="right_hand" pos="0 0 -0.26">
              <geom name="right_hand" type="sphere" pos="0 0 -0.05" size="0.045"/>
            </body>
          </body>
        </body>
        <body name="left_upper_arm" pos="0 0.21 0.40">
          <joint name="left_shoulder_x" axis="1 0 0" range="-20 160"/>
          <joint name="left_shoulder_y" axis="0 -1 0" range="-60 170"/>
          <joint name="left_shoulder_z" axis="0 0 1" range="-90 90"/>
          <geom name="left_upper_arm" fromto="0 0 -0.02 0 0 -0.27" size="0.045"/>
          <body name="left_lower_arm" pos="0 0 -0.29">
            <joint name="left_elbow" axis="0 -1 0" range="0 150"/>
            <geom name="left_lower_arm" fromto="0 0 -0.02 0 0 -0.24" size="0.038"/>
            <body name="left_hand" pos="0 0 -0.26">
              <geom name="left_hand" type="sphere" pos="0 0 -0.05" size="0.045"/>
            </body>
          </body>
        </body>
      </body>
      <body name="right_thigh" pos="0 -0.09 -0.05">
        <joint name="right_hip_x" axis="-1 0 0" range="-30 45" class="big_joint"/>
        <joint name="right_hip_y" axis="0 -1 0" range="-30 120" class="big_joint"/>
        <joint name="right_hip_z" axis="0 0 1" range="-45 45" class="big_joint"/>
        <geom name="right_thigh" fromto="0 0 -0.03 0 0 -0.40" size="0.065"/>
        <body name="right_shin" pos="0 0 -0.43">
          <joint name="right_knee" axis="0 1 0" range="0 150" class="big_joint"/>
          <geom name="right_shin" fromto="0 0 -0.02 0 0 -0.37" size="0.05"/>
          <body name="right_foot" pos="0 0 -0.41">
            <joint name="right_ankle_x" axis="1 0 0" range="-25 25"/>
            <joint name="right_ankle_y" axis="0 1 0" range="-30 50"/>
            <geom name="right_foot" type="box" pos="0.05 0 -0.05" size="0.12 0.045 0.03"/>
          </body>
        </body>
      </body>
      <body name="left_thigh" pos="0 0.09 -0.05">
        <joint name="left_hip_x" axis="1 0 0" range="-30 45" class="big_joint"/>
        <joint name="left_hip_y" axis="0 -1 0" range="-30 120" class="big_joint"/>
        <joint name="left_hip_z" axis="0 0 1" range="-45 45" class="big_joint"/>
        <geom name="left_thigh" fromto="0 0 -0.03 0 0 -0.40" size="0.065"/>
        <body name="left_shin" pos="0 0 -0.43">
          <joint name="left_knee" axis="0 1 0" range="0 150" class="big_joint"/>
          <geom name="left_shin" fromto="0 0 -0.02 0 0 -0.37" size="0.05"/>
          <body name="left_foot" pos="0 0 -0.41">
            <joint name="left_ankle_x" axis="1 0 0" range="-25 25"/>
            <joint name="left_ankle_y" axis="0 1 0" range="-30 50"/>
            <geom name="left_foot" type="box" pos="0.05 0 -0.05" size="0.12 0.045 0.03"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- Torque motors: ctrl in [-1, 1] times gear = joint torque in N m. -->
    <motor name="abdomen_x" joint="abdomen_x" gear="120"/>
    <motor name="abdomen_y" joint="abdomen_y" gear="150"/>
    <motor name="abdomen_z" joint="abdomen_z" gear="80"/>
    <motor name="neck_x" joint="neck_x" gear="20"/>
    <motor name="neck_y" joint="neck_y" gear="20"/>
    <motor name="neck_z" joint="neck_z" gear="20"/>
    <motor name="right_shoulder_x" joint="right_shoulder_x" gear="50"/>
    <motor name="right_shoulder_y" joint="right_shoulder_y" gear="50"/>
    <motor name="right_shoulder_z" joint="right_shoulder_z" gear="30"/>
    <motor name="right_elbow" joint="right_elbow" gear="40"/>
    <motor name="left_shoulder_x" joint="left_shoulder_x" gear="50"/>
    <motor name="left_shoulder_y" joint="left_shoulder_y" gear="50"/>
    <motor name="left_shoulder_z" joint="left_shoulder_z" gear="30"/>
    <motor name="left_elbow" joint="left_elbow" gear="40"/>
    <motor name="right_hip_x" joint="right_hip_x" gear="150"/>
    <motor name="right_hip_y" joint="right_hip_y" gear="200"/>
    <motor name="right_hip_z" joint="right_hip_z" gear="100"/>
    <motor name="right_knee" joint="right_knee" gear="200"/>
    <motor name="right_ankle_x" joint="right_ankle_x" gear="50"/>
    <motor name="right_ankle_y" joint="right_ankle_y" gear="100"/>
    <motor name="left_hip_x" joint="left_hip_x" gear="150"/>
    <motor name="left_hip_y" joint="left_hip_y" gear="200"/>
    <motor name="left_hip_z" joint="left_hip_z" gear="100"/>
    <motor name="left_knee" joint="left_knee" gear="200"/>
    <motor name="left_ankle_x" joint="left_ankle_x" gear="50"/>
    <motor name="left_ankle_y" joint="left_ankle_y" gear="100"/>
  </actuator>
</mujoco>
