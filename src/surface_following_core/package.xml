<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>surface_following_core</name>
  <version>0.1.0</version>
  <description>The paper's mathematics of stable contact transition for a two-link arm: kinematics, dynamics, constraint projections, trajectory, control laws, phase logic, F/T processing and metrics, in pure Python and numpy (no ROS).</description>
  <maintainer email="maintainers@surface-following.dev">surface_following maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pybullet</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-mypy</test_depend>
  <test_depend>python3-scipy</test_depend>  <!-- scipy.signal: the F/T filter's reference -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
