"""Start the tip_variance node with a model and a params file, and RViz with the node's view if asked.

ros2 launch mobman_ros tip_variance.launch.py model_file:=/path/to/robot.yaml \
    params_file:=/path/to/tip_variance.params.yaml rviz:=true namespace:=robot1
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


#: the topics config/tip_variance.rviz shows, relative: under namespace:=robot1 they are /robot1/...
RVIZ_TOPICS = ("robot_description", "tip_variance/markers", "tip_variance/pose")


def generate_launch_description():
    share = FindPackageShare("mobman_ros")
    default_params = PathJoinSubstitution([share, "config", "tip_variance.params.yaml"])
    return LaunchDescription([
        DeclareLaunchArgument("params_file", default_value=default_params,
                              description="parameters of the tip_variance node (YAML)"),
        DeclareLaunchArgument("model_file", default_value="quarter_car_two_link.yaml",
                              description="model file: a path, or the name of a bundled config"),
        DeclareLaunchArgument("namespace", default_value="",
                              description="the node's namespace (a robot's among several): its inputs are read and "
                                          "its outputs published under it"),
        DeclareLaunchArgument("rviz", default_value="false",
                              description="also start RViz (rviz2, where installed) with config/tip_variance.rviz"),
        DeclareLaunchArgument("rviz_fixed_frame", default_value="base_footprint",
                              description="RViz's fixed frame: the node's frame_id (base_link for a shaken base)"),
        Node(package="mobman_ros", executable="tip_variance", name="tip_variance", output="screen",
             namespace=LaunchConfiguration("namespace"), parameters=[LaunchConfiguration("params_file"), {"model_file": LaunchConfiguration("model_file")}]),
        # in the node's namespace, the view's topics (absolute in the file) remapped to the node's there
        Node(package="rviz2", executable="rviz2", name="rviz2", output="screen",
             namespace=LaunchConfiguration("namespace"),
             arguments=["-d", PathJoinSubstitution([share, "config", "tip_variance.rviz"]),
                        "-f", LaunchConfiguration("rviz_fixed_frame")],
             remappings=[(f"/{topic}", topic) for topic in RVIZ_TOPICS],
             condition=IfCondition(LaunchConfiguration("rviz"))),
    ])
