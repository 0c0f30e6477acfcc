<?xml version="1.0"?>
<!-- Kinova MICO m1n6s200 (6-DoF, 2-finger hand), from kinova-ros kinova_description, commit 924781d3.
     Joint origins, axes, limits and efforts as in kinova-ros; inertials are its cylinder approximations
     (not CAD), link_6 includes the 2-finger hand. Collision shapes are capsules along each link segment
     (kinova-ros has only meshes): they are used for camera occlusion rays, not for contact. URDF has
     no capsule geometry, so each capsule is written here as its exact standard equivalent, a
     <cylinder> with a <sphere> at each end; vs-robot reads the capsules themselves from
     m1n6s200.capsules.toml beside this file (RobotModel::capsule_sidecar_path), and uses these
     shapes only where that file is absent. The <visual> meshes are kinova-ros's (its file names, at
     the link frames, as its kinova_common.xacro has them; the 2-finger hand's fingers are not in
     this chain): the viewer draws them when given a kinova-ros checkout (the testbed's mesh-path option, or
     ROS_PACKAGE_PATH), nothing else reads them. urdfdom's check_urdf reads this file without error.
     Angles in radians, lengths in metres, masses in kg, inertias in kg m^2 about the CoM, link axes. -->
<robot name="m1n6s200">
  <link name="link_base">
    <inertial>
      <origin xyz="0.0 0.0 0.1255" rpy="0 0 0"/>
      <mass value="0.46784"/>
      <inertia ixx="0.0009513" ixy="0" ixz="0" iyy="0.0009513" iyz="0" izz="0.0003743"/>
    </inertial>
    <!-- Capsule of radius 0.04 m around a 0.15675 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 0.0 0.078375" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.04" length="0.15675"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 0 0.15675" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/base.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
  </link>
  <link name="link_1">
    <inertial>
      <origin xyz="0.0 -0.002 -0.0605" rpy="0 0 0"/>
      <mass value="0.7477"/>
      <inertia ixx="0.00152" ixy="0" ixz="0" iyy="0.00152" iyz="0" izz="0.0005982"/>
    </inertial>
    <!-- Capsule of radius 0.04 m around a 0.11876 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 0.0008 -0.059375" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.04" length="0.11876"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0.0008 -0.118755" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 0.0008 0.000005" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/shoulder.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/ring_big.dae"/></geometry>
    </visual>
  </link>
  <link name="link_2">
    <inertial>
      <origin xyz="0.0 -0.145 -0.0076" rpy="0 0 0"/>
      <mass value="0.85968"/>
      <inertia ixx="0.004671" ixy="0" ixz="0" iyy="0.0003869" iyz="0" izz="0.004671"/>
    </inertial>
    <!-- Capsule of radius 0.035 m around a 0.29 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 -0.145 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <geometry><cylinder radius="0.035" length="0.29"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 -0.29 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/arm_mico.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/ring_big.dae"/></geometry>
    </visual>
  </link>
  <link name="link_3">
    <inertial>
      <origin xyz="0.0 0.0463 -0.0065" rpy="0 0 0"/>
      <mass value="0.606"/>
      <inertia ixx="0.0003838" ixy="0" ixz="0" iyy="0.0001212" iyz="0" izz="0.0003838"/>
    </inertial>
    <!-- Capsule of radius 0.03 m around a 0.1234 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 0.06155 -0.0043" rpy="-1.64055 0.0 0.0"/>
      <geometry><cylinder radius="0.03" length="0.1234"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0.000000042 0.000000312" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 0.123099958 -0.008600312" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/forearm_mico.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/ring_big.dae"/></geometry>
    </visual>
  </link>
  <link name="link_4">
    <inertial>
      <origin xyz="0.0 -0.037 -0.0642" rpy="0 0 0"/>
      <mass value="0.426367"/>
      <inertia ixx="7.735e-05" ixy="0" ixz="0" iyy="7.735e-05" iyz="0" izz="0.0001428"/>
    </inertial>
    <!-- Capsule of radius 0.03 m around a 0.07406 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 -0.018515 -0.03207" rpy="2.6179938779914944 0.0 0.0"/>
      <geometry><cylinder radius="0.03" length="0.07406"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0 -0.000001079" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 -0.03703 -0.064138921" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/wrist.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/ring_small.dae"/></geometry>
    </visual>
  </link>
  <link name="link_5">
    <inertial>
      <origin xyz="0.0 -0.037 -0.0642" rpy="0 0 0"/>
      <mass value="0.426367"/>
      <inertia ixx="7.735e-05" ixy="0" ixz="0" iyy="7.735e-05" iyz="0" izz="0.0001428"/>
    </inertial>
    <!-- Capsule of radius 0.03 m around a 0.07406 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 -0.018515 -0.03207" rpy="2.6179938779914944 0.0 0.0"/>
      <geometry><cylinder radius="0.03" length="0.07406"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0 -0.000001079" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 -0.03703 -0.064138921" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/wrist.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/ring_small.dae"/></geometry>
    </visual>
  </link>
  <link name="link_6">
    <inertial>
      <origin xyz="0.0 0.0 -0.06" rpy="0 0 0"/>
      <mass value="0.78"/>
      <inertia ixx="0.0003705" ixy="0" ixz="0" iyy="0.0003705" iyz="0" izz="0.000624"/>
    </inertial>
    <!-- Capsule of radius 0.03 m around a 0.1 m segment, as a cylinder along the local z of
         the origin and a sphere at each end (centres: origin xyz -/+ R(rpy) (0, 0, length/2), to 1 nm).
         The exact capsule: m1n6s200.capsules.toml. -->
    <collision name="capsule_cylinder">
      <origin xyz="0.0 0.0 -0.05" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.03" length="0.1"/></geometry>
    </collision>
    <collision name="capsule_end_a">
      <origin xyz="0 0 -0.1" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <collision name="capsule_end_b">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <!-- Visual meshes (viewer only), as kinova-ros names them; not shipped here: see the README. -->
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/hand_2finger.dae"/></geometry>
      <material name="carbon_fiber"><color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1"/></material>
    </visual>
    <visual>
      <geometry><mesh filename="package://kinova_description/meshes/ring_small.dae"/></geometry>
    </visual>
  </link>
  <link name="end_effector"/>
  <joint name="joint_1" type="continuous">
    <parent link="link_base"/>
    <child link="link_1"/>
    <origin xyz="0.0 0.0 0.15675" rpy="0.0 3.141592653589793 0.0"/>
    <axis xyz="0 0 1"/>
    <limit effort="40" velocity="0.6283"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.0 0.0016 -0.11875" rpy="-1.5707963267948966 0.0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.8727" upper="5.4105" effort="80" velocity="0.6283"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0.0 -0.29 0.0" rpy="0.0 3.141592653589793 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.6109" upper="5.6723" effort="40" velocity="0.6283"/>
  </joint>
  <joint name="joint_4" type="continuous">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.0 0.1231 -0.0086" rpy="-1.5707963267948966 0.0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="20" velocity="0.8378"/>
  </joint>
  <joint name="joint_5" type="continuous">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.0 -0.03703 -0.06414" rpy="1.0471975511965976 0.0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="20" velocity="0.8378"/>
  </joint>
  <joint name="joint_6" type="continuous">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0.0 -0.03703 -0.06414" rpy="1.0471975511965976 0.0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="20" velocity="0.8378"/>
  </joint>
  <joint name="end_effector_joint" type="fixed">
    <parent link="link_6"/>
    <child link="end_effector"/>
    <origin xyz="0 0 -0.16" rpy="3.141592653589793 0.0 1.5707963267948966"/>
  </joint>
</robot>
