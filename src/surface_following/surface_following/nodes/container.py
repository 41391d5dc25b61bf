"""container: the four nodes in one process with one executor (composed deployment).

What a ROS 2 component container holds, for rclpy: the same node classes, topics,
parameters and exit codes as four separate processes, without the cost of waking four
processes per message. Start it as the nodes are started::

    ./sf container --ros-args --params-file config/paper.yaml

(``bringup --composed`` does this for a whole run). Each node finds its own section of the
parameter files by its name; the run ends when ``arm_sim`` has finished the scenario.
"""

from __future__ import annotations

from surface_following.nodes import arm_sim
from surface_following.nodes.ft_sensor import FtSensorNode
from surface_following.nodes.node_main import run_nodes
from surface_following.nodes.phase_supervisor import PhaseSupervisorNode
from surface_following.nodes.surface_controller import SurfaceControllerNode

# In the order of the separate-process bringup: arm_sim's exit code decides first.
MAKERS = (
    arm_sim.node_that_brakes_on_signals,
    FtSensorNode,
    PhaseSupervisorNode,
    SurfaceControllerNode,
)


def main(args: list[str] | None = None) -> int:
    return run_nodes(MAKERS, args)


if __name__ == "__main__":
    raise SystemExit(main())
