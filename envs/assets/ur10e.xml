<!--
  UR10e sharing its workspace with a simulated human and a moving obstacle (our own model).

  Kinematics: Universal Robots' published UR10e DH table (standard DH, theta_i = q_i):
    d = (0.1807, 0, 0, 0.17415, 0.11985, 0.11655), a = (0, -0.6127, -0.57155, 0, 0, 0),
    alpha = (pi/2, 0, 0, pi/2, -pi/2, 0).
  Body k is DH frame k-1 turned by q_k about its z axis (the joint axis); the next body sits at
  Tz(d_k) Tx(a_k) Rx(alpha_k). Site `base` = DH frame 0 (the world origin), site `flange` =
  DH frame 6. With q = 0 the arm is stretched horizontally along -x, as on the real robot.
  Masses (kg): 7.369, 13.051, 3.989, 2.1, 1.98, 0.615; a 0.25 kg tool behind the F/T sensor.
  Geometry: capsules and cylinders sized like the real links, in UR's colours. The capsules named
  *_capsule are the ones the obstacle distance is computed on (envs/collab_ur10e.py).
  Low-level control: a stiff PI velocity servo per joint, as a real arm's joint controller:
  a velocity actuator (kv (u - q_dot)) plus an integral actuator (kp (x - q), x_dot = u, MuJoCo's
  intvelocity), both driven by the same command u. The integral term is what makes the commanded
  velocity the one that happens: a zero command holds the pose against an operator's pull (the
  joint yields F / kp, a few mrad, instead of drifting at F / kv), and a moving command leaves no
  steady lag. The env clamps x to q +- tau_max / kp after each step (anti-wind-up: a blocked joint
  cannot store more than one torque limit's worth of setpoint). The torque limits are on the
  joints (actuatorfrcrange, the sum of both actuators) and on each actuator (forcerange). Gravity
  compensation on every moving body, implicitfast integration, rotor inertia (armature).
  MuJoCo's implicit integration ignores the force clamp, so a saturated servo is integrated
  explicitly: kv dt / M_ii stays below 0.75 for the smallest joint inertia M_ii (tracking time
  constant M_ii / kv = 3-17 ms), which keeps saturated servos stable too; kp dt^2 / M_ii < 0.05.
  Collisions: robot links (from the upper arm on) against the table only; obstacle, hand and
  goal are markers without collision (the obstacle distance is computed geometrically).
-->
<mujoco model="ur10e_collab">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>
  <size memory="2M"/>

  <visual>
    <global offwidth="640" offheight="480" azimuth="150" elevation="-25"/>
    <quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
  </visual>

  <default>
    <default class="ur10e">
      <joint axis="0 0 1" range="-6.283185307179586 6.283185307179586" armature="0.5"/>
      <geom contype="1" conaffinity="0" condim="3" friction="0.6 0.005 0.0001" density="0"/>
      <default class="blue">
        <geom rgba="0.49 0.678 0.8 1"/>
      </default>
      <default class="grey">
        <geom rgba="0.82 0.82 0.82 1"/>
      </default>
      <default class="black">
        <geom rgba="0.1 0.1 0.1 1"/>
      </default>
      <default class="nocoll">
        <geom contype="0" conaffinity="0"/>
      </default>
    </default>
    <default class="marker">
      <geom contype="0" conaffinity="0" density="0"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.5 0.45" rgb2="0.5 0.45 0.4"
             width="512" height="512"/>
    <material name="table" texture="grid" texrepeat="8 8" reflectance="0.05"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.85 0.9 0.95" rgb2="0.6 0.65 0.7"
             width="256" height="256"/>
  </asset>

  <worldbody>
    <light name="top" pos="0.5 0 2.5" dir="0 0 -1" directional="true"/>
    <camera name="overview" pos="2.3 -1.5 1.5" xyaxes="0.545 0.839 0 -0.35 0.227 0.909"/>
    <!-- table top at z = 0, the robot stands on it; the tool can press on it -->
    <geom name="table" type="box" size="1.5 1.5 0.025" pos="0.3 0 -0.025" material="table"
          contype="0" conaffinity="1" condim="3" friction="0.6 0.005 0.0001"/>
    <site name="base" pos="0 0 0" size="0.01" rgba="1 0 0 0.5"/>
    <geom name="base_link" class="marker" type="cylinder" size="0.095 0.045" pos="0 0 0.045"
          rgba="0.1 0.1 0.1 1"/>

    <body name="shoulder_link" childclass="ur10e" gravcomp="1">
      <inertial pos="0 0 0.13" mass="7.369" diaginertia="0.0356 0.0356 0.0207"/>
      <joint name="shoulder_pan_joint" armature="2.0" actuatorfrcrange="-330 330"/>
      <geom name="shoulder_geom" class="nocoll" type="cylinder" size="0.075 0.06" pos="0 0 0.12"
            rgba="0.49 0.678 0.8 1"/>
      <geom name="shoulder_cap" class="nocoll" type="cylinder" size="0.077 0.01" pos="0 0 0.095"
            rgba="0.1 0.1 0.1 1"/>

      <body name="upper_arm_link" pos="0 0 0.1807" quat="0.7071067811865476 0.7071067811865476 0 0"
            gravcomp="1">
        <inertial pos="-0.3064 0 0.176" mass="13.051" diaginertia="0.045 0.42 0.42"/>
        <joint name="shoulder_lift_joint" armature="2.0" actuatorfrcrange="-330 330"/>
        <geom name="shoulder_lift_housing" class="blue" type="cylinder" fromto="0 0 -0.07 0 0 0.235"
              size="0.077"/>
        <geom name="upper_arm_capsule" class="grey" type="capsule"
              fromto="-0.06 0 0.176 -0.555 0 0.176" size="0.06"/>
        <geom name="elbow_housing" class="blue" type="cylinder" fromto="-0.6127 0 0.235 -0.6127 0 -0.005"
              size="0.065"/>

        <body name="forearm_link" pos="-0.6127 0 0" gravcomp="1">
          <inertial pos="-0.2858 0 0.04" mass="3.989" diaginertia="0.01 0.11 0.11"/>
          <joint name="elbow_joint" range="-3.141592653589793 3.141592653589793" armature="1.0"
                 actuatorfrcrange="-150 150"/>
          <geom name="forearm_capsule" class="grey" type="capsule"
                fromto="-0.05 0 0.04 -0.53 0 0.04" size="0.05"/>

          <body name="wrist_1_link" pos="-0.57155 0 0" gravcomp="1">
            <inertial pos="0 0 0.12" mass="2.1" diaginertia="0.0046 0.0046 0.0022"/>
            <joint name="wrist_1_joint" actuatorfrcrange="-56 56"/>
            <geom name="wrist_1_capsule" class="blue" type="capsule" fromto="0 0 -0.0 0 0 0.17415"
                  size="0.047"/>

            <body name="wrist_2_link" pos="0 0 0.17415"
                  quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
              <inertial pos="0 0 0.06" mass="1.98" diaginertia="0.0044 0.0044 0.0021"/>
              <joint name="wrist_2_joint" actuatorfrcrange="-56 56"/>
              <geom name="wrist_2_capsule" class="blue" type="capsule" fromto="0 0 -0.045 0 0 0.11985"
                    size="0.047"/>

              <body name="wrist_3_link" pos="0 0 0.11985"
                    quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                <inertial pos="0 0 0.09" mass="0.615" diaginertia="0.0006 0.0006 0.0005"/>
                <joint name="wrist_3_joint" actuatorfrcrange="-56 56"/>
                <geom name="wrist_3_capsule" class="blue" type="capsule" fromto="0 0 -0.045 0 0 0.095"
                      size="0.047"/>
                <geom name="flange_disc" class="black" type="cylinder" fromto="0 0 0.095 0 0 0.11655"
                      size="0.04"/>
                <site name="flange" pos="0 0 0.11655" size="0.01" rgba="0 1 0 0.5"/>

                <!-- the F/T sensor sits between the flange and the tool, like the UR10e's own -->
                <body name="tool" pos="0 0 0.11655" gravcomp="1">
                  <inertial pos="0 0 0.05" mass="0.25" diaginertia="0.0003 0.0003 0.00005"/>
                  <site name="ft_sensor" pos="0 0 0" size="0.012" rgba="1 0.6 0 1"/>
                  <geom name="tool_capsule" class="black" type="capsule" fromto="0 0 0.02 0 0 0.08"
                        size="0.02"/>
                  <site name="tcp" pos="0 0 0.1" size="0.008" rgba="1 0 0 1"/>
                  <!-- a point-like marker at the TCP (row 0 of the robot points), never collides -->
                  <geom name="tcp_point" class="nocoll" type="sphere" pos="0 0 0.1" size="0.004"
                        group="4"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- markers driven by the environment (mocap): goal, obstacle, the operator's hand -->
    <body name="goal" mocap="true" pos="0.6 0.2 0.3">
      <geom name="goal_geom" class="marker" type="sphere" size="0.03" rgba="0.1 0.8 0.2 0.6"/>
    </body>
    <body name="obstacle" mocap="true" pos="2 2 1">
      <geom name="obstacle_geom" class="marker" type="sphere" size="0.08" rgba="0.9 0.2 0.15 0.8"/>
    </body>
    <body name="hand" mocap="true" pos="2 -2 1">
      <geom name="hand_geom" class="marker" type="sphere" size="0.04" rgba="0.95 0.75 0.6 0.9"/>
    </body>
  </worldbody>

  <actuator>
    <velocity name="shoulder_pan" joint="shoulder_pan_joint" kv="900" forcerange="-330 330"
              ctrlrange="-2.0943951023931953 2.0943951023931953"/>
    <velocity name="shoulder_lift" joint="shoulder_lift_joint" kv="1400" forcerange="-330 330"
              ctrlrange="-2.0943951023931953 2.0943951023931953"/>
    <velocity name="elbow" joint="elbow_joint" kv="1000" forcerange="-150 150"
              ctrlrange="-3.141592653589793 3.141592653589793"/>
    <velocity name="wrist_1" joint="wrist_1_joint" kv="150" forcerange="-56 56"
              ctrlrange="-3.141592653589793 3.141592653589793"/>
    <velocity name="wrist_2" joint="wrist_2_joint" kv="150" forcerange="-56 56"
              ctrlrange="-3.141592653589793 3.141592653589793"/>
    <velocity name="wrist_3" joint="wrist_3_joint" kv="150" forcerange="-56 56"
              ctrlrange="-3.141592653589793 3.141592653589793"/>
    <intvelocity name="shoulder_pan_integral" joint="shoulder_pan_joint" kp="30000" forcerange="-330 330"
                 ctrlrange="-2.0943951023931953 2.0943951023931953" actrange="-6.283185307179586 6.283185307179586"/>
    <intvelocity name="shoulder_lift_integral" joint="shoulder_lift_joint" kp="60000" forcerange="-330 330"
                 ctrlrange="-2.0943951023931953 2.0943951023931953" actrange="-6.283185307179586 6.283185307179586"/>
    <intvelocity name="elbow_integral" joint="elbow_joint" kp="80000" forcerange="-150 150"
                 ctrlrange="-3.141592653589793 3.141592653589793" actrange="-3.141592653589793 3.141592653589793"/>
    <intvelocity name="wrist_1_integral" joint="wrist_1_joint" kp="10000" forcerange="-56 56"
                 ctrlrange="-3.141592653589793 3.141592653589793" actrange="-6.283185307179586 6.283185307179586"/>
    <intvelocity name="wrist_2_integral" joint="wrist_2_joint" kp="10000" forcerange="-56 56"
                 ctrlrange="-3.141592653589793 3.141592653589793" actrange="-6.283185307179586 6.283185307179586"/>
    <intvelocity name="wrist_3_integral" joint="wrist_3_joint" kp="10000" forcerange="-56 56"
                 ctrlrange="-3.141592653589793 3.141592653589793" actrange="-6.283185307179586 6.283185307179586"/>
  </actuator>

  <sensor>
    <force name="ft_force" site="ft_sensor"/>
    <torque name="ft_torque" site="ft_sensor"/>
  </sensor>
</mujoco>
