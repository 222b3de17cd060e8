<?xml version="1.0"?>
<!-- armplan's stand-in for the paper's Mitsubishi MELFA arm: an RV-4FL-class 6-DOF arm built
     from the published kinematics in robots/README.md. Metres and radians. Where each number comes
     from: robots/README.md. Collision cylinders are capsules in armplan (see README). -->
<robot name="melfa-rv4fl">
  <link name="base">
    <collision>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.11" length="0.19"/></geometry>
    </collision>
  </link>
  <link name="shoulder">
    <collision>
      <origin xyz="0 0 0.315" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.23"/></geometry>
    </collision>
  </link>
  <link name="upper_arm">
    <collision>
      <origin xyz="0 0 0.155" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.31"/></geometry>
    </collision>
  </link>
  <link name="elbow">
    <collision>
      <origin xyz="-0.02 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.09"/></geometry>
    </collision>
  </link>
  <link name="forearm">
    <collision>
      <origin xyz="0 0 0.1975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.275"/></geometry>
    </collision>
  </link>
  <link name="wrist">
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
    </collision>
  </link>
  <link name="flange">
    <collision>
      <origin xyz="0 0 0.0035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.007"/></geometry>
    </collision>
  </link>
  <link name="tool">
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="0.1"/></geometry>
    </collision>
  </link>
  <joint name="J1" type="revolute">
    <parent link="base"/>
    <child link="shoulder"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.18879" upper="4.18879" velocity="7.33038" effort="0"/>
  </joint>
  <joint name="J2" type="revolute">
    <parent link="shoulder"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.09440" upper="2.09440" velocity="5.86431" effort="0"/>
  </joint>
  <joint name="J3" type="revolute">
    <parent link="upper_arm"/>
    <child link="elbow"/>
    <origin xyz="0 0 0.31" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.00000" upper="2.86234" velocity="4.36332" effort="0"/>
  </joint>
  <joint name="J4" type="revolute">
    <parent link="elbow"/>
    <child link="forearm"/>
    <origin xyz="-0.05 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.49066" upper="3.49066" velocity="9.42478" effort="0"/>
  </joint>
  <joint name="J5" type="revolute">
    <parent link="forearm"/>
    <child link="wrist"/>
    <origin xyz="0 0 0.335" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.09440" upper="2.09440" velocity="10.87340" effort="0"/>
  </joint>
  <joint name="J6" type="revolute">
    <parent link="wrist"/>
    <child link="flange"/>
    <origin xyz="0 0 0.085" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28319" upper="6.28319" velocity="12.56637" effort="0"/>
  </joint>
  <!-- The tool centre point: 100 mm along the flange z-axis (robots/README.md, "Tool"). -->
  <joint name="tcp" type="fixed">
    <parent link="flange"/>
    <child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
