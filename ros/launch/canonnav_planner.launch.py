"""ros2 launch canonnav_planner.launch.py [params_file:=my_robot.yaml] [use_sim_time:=true]

Starts the CanonNav planner node (``python3 -m canonnav.ros.node_ros2``, a pip-installed package rather than a
colcon one) with a parameter file in ROS 2 conventions (default: ``config/canonnav_planner.yaml`` beside this
launch file). Remap the topics in the parameter file, not here: the node subscribes to the names it is given.
"""

from pathlib import Path

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration

DEFAULT_PARAMS = str(Path(__file__).resolve().parents[1] / "config" / "canonnav_planner.yaml")


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=DEFAULT_PARAMS,
                              description="the node's parameters (ROS 2 YAML: canonnav_planner: ros__parameters:)"),
        DeclareLaunchArgument("use_sim_time", default_value="false",
                              description="true when playing a bag with ros2 bag play --clock"),
        ExecuteProcess(
            cmd=["python3", "-m", "canonnav.ros.node_ros2", "--ros-args", "-r", "__node:=canonnav_planner",
                 "--params-file", LaunchConfiguration("params_file"),
                 "-p", ["use_sim_time:=", LaunchConfiguration("use_sim_time")]],
            output="screen", emulate_tty=True),
    ])
