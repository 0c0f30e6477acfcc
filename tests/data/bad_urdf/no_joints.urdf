<?xml version="1.0"?>
<robot name="bad">
  <link name="base"><inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="0.5"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial></link>
</robot>
