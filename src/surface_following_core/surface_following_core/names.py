"""Names of the arm's joints, links and frames, shared by the URDF reader, messages and bags.

They are the names in ``surface_following_description/urdf/two_link_arm.urdf``; a message's
``frame_id`` is one of the frames, a JointState names the joints in the order of ``q``.
"""

from __future__ import annotations

JOINT_NAMES = ("joint1", "joint2")  # the revolute joints of q1 and q2, in that order
BASE_FRAME = "base_link"  # the fixed base: every planar quantity of the core is in it
SENSOR_FRAME = "ft_sensor_link"  # the F/T sensor's frame, where raw wrenches are measured
SENSOR_JOINT = "ft_sensor_joint"  # the fixed joint whose reaction the simulated sensor reads
TIP_LINK = "tool_link"  # the tool; its sphere collision is the tip
