<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>surface_following_description</name>
  <version>0.1.0</version>
  <description>URDF of the two-link direct-drive arm with its F/T sensor and tool, and the rigid wall fixture.</description>
  <maintainer email="maintainers@surface-following.dev">surface_following maintainers</maintainer>
  <license>Apache-2.0</license>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
