<?xml version="1.0"?>
<!-- Found by tests/fuzz_loaders.rs: a fixed joint origin x = 1e308 was accepted; merging the fixed link gave a NaN inertia. Now refused as out of range. -->
<!-- Fuzz seed: a valid 3-joint chain that exercises what the MICO file does not: box, cylinder,
     sphere and mesh collisions, a fixed joint inside the chain (merged inertials), a continuous
     joint, <dynamics> damping and friction, and a tool frame on a last fixed link. -->
<robot name="shapes">
  <link name="base">
    <inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="1.0"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
  </link>
  <link name="upper">
    <inertial><origin xyz="0 0 0.1" rpy="0.1 0.2 0.3"/><mass value="0.5"/><inertia ixx="2e-3" ixy="1e-5" ixz="0" iyy="2e-3" iyz="0" izz="1e-3"/></inertial>
    <collision><origin xyz="0 0 0.1" rpy="0 0 0"/><geometry><cylinder radius="0.03" length="0.2"/></geometry></collision>
    <collision><origin xyz="0 0 0.2" rpy="0 0 0"/><geometry><mesh filename="package://shapes/meshes/upper.stl" scale="1 1 1"/></geometry></collision>
  </link>
  <link name="bracket">
    <inertial><origin xyz="0 0.02 0" rpy="0 0 0"/><mass value="0.1"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><origin xyz="0 0.02 0" rpy="0 0 0"/><geometry><sphere radius="0.02"/></geometry></collision>
  </link>
  <link name="fore">
    <inertial><origin xyz="0 0 0.08" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="5e-4"/></inertial>
    <collision><origin xyz="0 0 0.08" rpy="0 0 0"/><geometry><capsule radius="0.02" length="0.16"/></geometry></collision>
  </link>
  <link name="wrist">
    <inertial><origin xyz="0 0 0.02" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="tool"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/><origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="30" velocity="1.0"/><dynamics damping="0.1" friction="0.05"/>
  </joint>
  <joint name="bracket_mount" type="fixed">
    <parent link="upper"/><child link="bracket"/><origin xyz="1e308 0 0.2" rpy="0 0 1.5707963267948966"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="bracket"/><child link="fore"/><origin xyz="0 0.04 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="20" velocity="1.0"/>
  </joint>
  <joint name="wrist_roll" type="continuous">
    <parent link="fore"/><child link="wrist"/><origin xyz="0 0 0.16" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="5" velocity="2.0"/><dynamics damping="0.01"/>
  </joint>
  <joint name="tool_mount" type="fixed">
    <parent link="wrist"/><child link="tool"/><origin xyz="0 0 0.05" rpy="3.141592653589793 0 0"/>
  </joint>
</robot>
