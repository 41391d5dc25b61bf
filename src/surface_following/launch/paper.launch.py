"""The paper's run on a ROS 2 Jazzy install: ``ros2 launch surface_following paper.launch.py``.

Starts the four nodes of the graph (``arm_sim``, ``ft_sensor``, ``phase_supervisor``,
``surface_controller``) with the installed ``config/paper.yaml`` and ends when ``arm_sim``
has run the scenario. ``arm_sim`` and ``ft_sensor`` are managed (lifecycle) nodes that
configure and activate themselves (their ``autostart`` parameter); ``ros2 lifecycle`` sees
and drives them as any managed node. Arguments (``name:=value``):

- ``zeta_mm`` (default 0.0): the constraint uncertainty, to ``arm_sim`` [mm];
- ``mode`` (transition | direct): the contact transition strategy, to every node;
- ``pacing`` (lockstep | wall): lockstep or free-running on wall time, to every node;
- ``params_file`` (default: ``config/paper.yaml`` again): one more parameter file, applied
  over ``config/paper.yaml`` and under the three arguments above (e.g. a short scenario).

Without arguments this is the run of ``./sf bringup`` (``ros2 run surface_following
bringup``), which also records nothing; ``experiment`` runs the paper's sweep with bags.
"""

from __future__ import annotations

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import LifecycleNode, Node
from launch_ros.parameter_descriptions import ParameterValue


def generate_launch_description() -> LaunchDescription:
    """The four nodes and the arguments ``zeta_mm``, ``mode``, ``pacing`` and ``params_file``."""
    paper_yaml = os.path.join(
        get_package_share_directory("surface_following"), "config", "paper.yaml"
    )
    extra_params = LaunchConfiguration("params_file")
    # The task every node declares (settings.SHARED): mode and pacing go to all four. Typed
    # here, so that a wrong value fails at launch rather than in a node.
    task = {
        "mode": ParameterValue(LaunchConfiguration("mode"), value_type=str),
        "pacing": ParameterValue(LaunchConfiguration("pacing"), value_type=str),
    }
    arm_sim_overrides = {
        **task,
        # only arm_sim declares zeta_mm; float, so that zeta_mm:=5 reaches it as 5.0
        "zeta_mm": ParameterValue(LaunchConfiguration("zeta_mm"), value_type=float),
        # No bringup calls /arm_sim/start under launch: arm_sim starts by itself once the
        # other three nodes (and any recorder already running) have matched every lockstep
        # topic. This is the parameter's default; bringup sets it false and calls the service.
        "start_when_matched": True,
    }
    # namespace="" on every node: launch_ros then files a node's dictionary of parameters
    # under its full name (/arm_sim). Without a namespace it files them under /**, and rcl
    # ranks config/paper.yaml's own arm_sim section above a later /** section: zeta_mm:=5
    # would be ignored. "" still takes a namespace pushed by an including launch file.
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "zeta_mm",
                default_value="0.0",
                description="Constraint uncertainty: the true wall is this much closer [mm].",
            ),
            DeclareLaunchArgument(
                "mode",
                default_value="transition",
                choices=["transition", "direct"],
                description="Contact transition strategy (direct: the paper's baseline).",
            ),
            DeclareLaunchArgument(
                "pacing",
                default_value="lockstep",
                choices=["lockstep", "wall"],
                description="lockstep (deterministic) or wall (free-running on wall time).",
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value=paper_yaml,
                description="A parameter file applied over config/paper.yaml.",
            ),
            # The drivers are managed nodes; their own autostart parameter (default true)
            # configures and activates them, so that no lifecycle event is needed here.
            LifecycleNode(
                package="surface_following",
                executable="arm_sim",
                name="arm_sim",
                namespace="",
                output="screen",
                parameters=[paper_yaml, extra_params, arm_sim_overrides],
                # arm_sim exits when the scenario is over; the launch then stops the others
                on_exit=[Shutdown(reason="arm_sim finished the scenario")],
            ),
            LifecycleNode(
                package="surface_following",
                executable="ft_sensor",
                name="ft_sensor",
                namespace="",
                output="screen",
                parameters=[paper_yaml, extra_params, task],
            ),
            *(
                Node(
                    package="surface_following",
                    executable=name,
                    name=name,
                    namespace="",
                    output="screen",
                    parameters=[paper_yaml, extra_params, task],
                )
                for name in ("phase_supervisor", "surface_controller")
            ),
        ]
    )
