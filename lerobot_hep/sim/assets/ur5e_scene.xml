<!--
  UR5e + parallel-jaw gripper (0-85 mm stroke) on a table, three fixed RGB-D cameras. Written for lerobot-hep.
  Kinematics from Universal Robots' published UR5e DH table (standard DH, T_i = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)):
      d = [0.1625, 0, 0, 0.1333, 0.0997, 0.0996]   a = [0, -0.425, -0.3922, 0, 0, 0]   alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]
  Body i's frame is DH frame {i-1}; its hinge turns about local z; the child sits at pos (a_i, 0, d_i), quat Rx(alpha_i).
  The base frame is the UR controller's base frame (DH frame 0), its origin on the mounting plane = table top (z = 0).
  Link masses are the UR5e's; arm geoms are visual only (no self-collision to blow up), gravity is compensated
  (gravcomp) as the real controller does, joints are position servos. Task objects replace the TASK_OBJECTS comment,
  task-level sections (contact excludes, ...) the TASK_EXTRA one.
-->
<mujoco model="ur5e_hep">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <statistic center="0.5 0 0.1" extent="1.0"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality shadowsize="0"/>
    <map znear="0.02" zfar="10"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>

  <default>
    <default class="arm">
      <joint damping="2" armature="0.1" limited="true"/>
      <geom contype="0" conaffinity="0" group="1" rgba="0.72 0.74 0.78 1"/>
      <position kp="2500" dampratio="1" forcerange="-150 150"/>
      <default class="wrist">
        <joint damping="0.5" armature="0.05"/>
        <geom rgba="0.3 0.32 0.36 1"/>
        <position kp="600" dampratio="1" forcerange="-28 28"/>
      </default>
    </default>
    <default class="gripper">
      <geom contype="1" conaffinity="1" group="2" rgba="0.12 0.12 0.13 1" friction="1 0.02 0.001"/>
      <default class="finger">
        <joint type="slide" range="0 0.0425" damping="3" armature="0.005"/>
        <geom type="box" rgba="0.2 0.2 0.22 1"/>
        <default class="pad">
          <geom size="0.011 0.004 0.018" friction="1.5 0.02 0.001" condim="4" solref="0.01 1" rgba="0.05 0.05 0.05 1"/>
        </default>
      </default>
    </default>
    <default class="object">
      <geom contype="1" conaffinity="1" condim="4" friction="1 0.02 0.001" solref="0.01 1"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" width="64" height="64" rgb1="0.62 0.55 0.45" rgb2="0.58 0.51 0.41"/>
    <material name="table" texture="grid" texrepeat="8 8" rgba="1 1 1 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.6 0.3 1.6" dir="-0.2 -0.1 -1" directional="true" diffuse="0.55 0.55 0.55" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" rgba="0.35 0.35 0.38 1" contype="0" conaffinity="0"/>
    <geom name="table" type="box" pos="0.4 0 -0.02" size="0.7 0.7 0.02" material="table" contype="1" conaffinity="1" friction="0.8 0.02 0.001"/>

    <camera name="front" pos="1.1 0 0.55" xyaxes="0 1 0 -0.6097 0 0.7926" fovy="50"/>
    <camera name="left" pos="0.5 0.72 0.5" xyaxes="-1 0 0 0 -0.5145 0.8575" fovy="50"/>
    <camera name="right" pos="0.5 -0.72 0.5" xyaxes="1 0 0 0 0.5145 0.8575" fovy="50"/>

    <body name="base" childclass="arm">
      <geom name="base_geom" type="cylinder" pos="0 0 0.04" size="0.075 0.04" mass="4.0"/>
      <body name="shoulder_link" gravcomp="1">
        <joint name="shoulder_pan" axis="0 0 1" range="-6.2832 6.2832"/>
        <geom type="cylinder" fromto="0 0 0.08 0 0 0.2" size="0.06" mass="3.761"/>
        <body name="upper_arm_link" pos="0 0 0.1625" quat="0.70710678 0.70710678 0 0" gravcomp="1">
          <joint name="shoulder_lift" axis="0 0 1" range="-6.2832 6.2832"/>
          <geom type="cylinder" fromto="0 0 -0.06 0 0 0.19" size="0.06" mass="1.0"/>
          <geom type="capsule" fromto="0 0 0.138 -0.425 0 0.138" size="0.054" mass="7.058"/>
          <body name="forearm_link" pos="-0.425 0 0" gravcomp="1">
            <joint name="elbow" axis="0 0 1" range="-3.1416 3.1416"/>
            <geom type="cylinder" fromto="0 0 0.0 0 0 0.17" size="0.05" mass="0.8"/>
            <geom type="capsule" fromto="0 0 0.007 -0.3922 0 0.007" size="0.04" mass="2.046"/>
            <body name="wrist_1_link" pos="-0.3922 0 0" childclass="wrist" gravcomp="1">
              <joint name="wrist_1" axis="0 0 1" range="-6.2832 6.2832"/>
              <geom type="cylinder" fromto="0 0 -0.03 0 0 0.17" size="0.04" mass="1.37"/>
              <body name="wrist_2_link" pos="0 0 0.1333" quat="0.70710678 0.70710678 0 0" gravcomp="1">
                <joint name="wrist_2" axis="0 0 1" range="-6.2832 6.2832"/>
                <geom type="cylinder" fromto="0 0 -0.04 0 0 0.1" size="0.04" mass="1.3"/>
                <body name="wrist_3_link" pos="0 0 0.0997" quat="0.70710678 -0.70710678 0 0" gravcomp="1">
                  <joint name="wrist_3" axis="0 0 1" range="-6.2832 6.2832"/>
                  <geom type="cylinder" fromto="0 0 -0.04 0 0 0.0996" size="0.04" mass="0.365"/>
                  <!-- Flange (DH frame 6) -> gripper: turned -90 deg about z so the TCP is diag(1,-1,-1) at home. -->
                  <body name="gripper" pos="0 0 0.0996" quat="0.70710678 0 0 -0.70710678" childclass="gripper" gravcomp="1">
                    <geom name="coupling" type="cylinder" fromto="0 0 0 0 0 0.02" size="0.038" mass="0.1"/>
                    <geom name="palm" type="box" pos="0 0 0.05" size="0.022 0.05 0.03" mass="0.7"/>
                    <site name="tcp" pos="0 0 0.145" size="0.005" rgba="1 0 0 0" group="4"/>
                    <body name="left_finger" pos="0 0.0425 0" childclass="finger" gravcomp="1">
                      <joint name="left_finger" axis="0 -1 0"/>
                      <geom name="left_link" pos="0 0.009 0.1" size="0.011 0.003 0.03" mass="0.03"/>
                      <geom name="left_pad" class="pad" pos="0 0.004 0.145" mass="0.02"/>
                    </body>
                    <body name="right_finger" pos="0 -0.0425 0" childclass="finger" gravcomp="1">
                      <joint name="right_finger" axis="0 1 0"/>
                      <geom name="right_link" pos="0 -0.009 0.1" size="0.011 0.003 0.03" mass="0.03"/>
                      <geom name="right_pad" class="pad" pos="0 -0.004 0.145" mass="0.02"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- TASK_OBJECTS -->
  </worldbody>

  <contact>
    <exclude body1="left_finger" body2="right_finger"/>
    <exclude body1="gripper" body2="left_finger"/>
    <exclude body1="gripper" body2="right_finger"/>
  </contact>

  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" class="arm" ctrlrange="-6.2832 6.2832"/>
    <position name="shoulder_lift" joint="shoulder_lift" class="arm" ctrlrange="-6.2832 6.2832"/>
    <position name="elbow" joint="elbow" class="arm" ctrlrange="-3.1416 3.1416"/>
    <position name="wrist_1" joint="wrist_1" class="wrist" ctrlrange="-6.2832 6.2832"/>
    <position name="wrist_2" joint="wrist_2" class="wrist" ctrlrange="-6.2832 6.2832"/>
    <position name="wrist_3" joint="wrist_3" class="wrist" ctrlrange="-6.2832 6.2832"/>
    <position name="left_finger" joint="left_finger" kp="300" dampratio="1" ctrlrange="0 0.0425" forcerange="-25 25"/>
    <position name="right_finger" joint="right_finger" kp="300" dampratio="1" ctrlrange="0 0.0425" forcerange="-25 25"/>
  </actuator>

  <!-- TASK_EXTRA -->
</mujoco>
