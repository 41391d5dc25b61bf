<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>surface_following_tests</name>
  <version>0.1.0</version>
  <description>Cross-package integration tests of the surface_following workspace: the real node graph over Fast DDS, the middleware smoke test, package metadata and lint.</description>
  <maintainer email="maintainers@surface-following.dev">surface_following maintainers</maintainer>
  <license>Apache-2.0</license>

  <test_depend>surface_following</test_depend>
  <test_depend>surface_following_core</test_depend>
  <test_depend>surface_following_description</test_depend>
  <test_depend>python3-pytest</test_depend>
  <!-- the ros2cli tier (test_real_ros2.py), skipped where ros2 is not on PATH -->
  <test_depend>ros2bag</test_depend>
  <test_depend>ros2launch</test_depend>
  <test_depend>ros2param</test_depend>
  <test_depend>rosbag2_interfaces</test_depend>
  <test_depend>rosbag2_storage_mcap</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
