"""Start the tip_variance node with a model and a params file.

ros2 launch mobman_ros tip_variance.launch.py model_file:=/path/to/robot.yaml \
    params_file:=/path/to/tip_variance.params.yaml
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    default_params = PathJoinSubstitution([FindPackageShare("mobman_ros"), "config", "tip_variance.params.yaml"])
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="parameters of the tip_variance node (YAML)"),
        DeclareLaunchArgument("model_file", default_value="quarter_car_two_link.yaml",
                              description="model file: a path, or the name of a bundled config"),
        Node(package="mobman_ros", executable="tip_variance", name="tip_variance", output="screen",
             parameters=[LaunchConfiguration("params_file"), {"model_file": LaunchConfiguration("model_file")}]),
    ])
