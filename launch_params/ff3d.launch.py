"""Starts ff3d beside the UR5 driver.

    ros2 launch launch_params/ff3d.launch.py ur_type:=ur5 robot_ip:=192.168.1.102
    ros2 launch launch_params/ff3d.launch.py with_arm_driver:=false     # perception only
    ros2 launch launch_params/ff3d.launch.py with_arm_driver:=false use_sim_time:=true   # beside ros2 bag play --clock

ff3d is a plain executable (cargo build --release); it takes the standard ROS 2 arguments
a launch file passes (--ros-args --params-file, -p, -r __node:=, -r __ns:=, -r from:=to).
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.conditions import IfCondition
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)


def generate_launch_description():
    args = [
        DeclareLaunchArgument("ff3d_executable", default_value=os.path.join(REPO, "target", "release", "ff3d"),
                              description="the ff3d binary (cargo build --release)"),
        DeclareLaunchArgument("params_file", default_value=os.path.join(HERE, "ff3d.yaml"),
                              description="ff3d parameters (ROS 2 params YAML)"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the ff3d node"),
        DeclareLaunchArgument("lidar_topic", default_value="/livox/lidar", description="remap of the Lidar cloud topic"),
        DeclareLaunchArgument("with_arm_driver", default_value="true", description="also start ur_robot_driver"),
        DeclareLaunchArgument("ur_type", default_value="ur5"),
        DeclareLaunchArgument("robot_ip", default_value="192.168.1.102"),
        DeclareLaunchArgument("rviz", default_value="false", description="start RViz2 with launch_params/ff3d.rviz"),
        DeclareLaunchArgument("use_sim_time", default_value="false", description="follow /clock (a bag played with ros2 bag play --clock)"),
    ]
    ff3d = Node(
        executable=LaunchConfiguration("ff3d_executable"),
        name="ff3d",
        namespace=LaunchConfiguration("namespace"),
        # launch_ros appends --ros-args --params-file ... -r __node:=ff3d -r __ns:=... itself;
        # the leading "node" is ff3d's subcommand.
        arguments=["node"],
        parameters=[LaunchConfiguration("params_file"), {"use_sim_time": LaunchConfiguration("use_sim_time")}],
        remappings=[("/livox/lidar", LaunchConfiguration("lidar_topic"))],
        output="screen",
    )
    arm = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(PathJoinSubstitution([FindPackageShare("ur_robot_driver"), "launch", "ur_control.launch.py"])),
        launch_arguments={"ur_type": LaunchConfiguration("ur_type"), "robot_ip": LaunchConfiguration("robot_ip"), "launch_rviz": "false"}.items(),
        condition=IfCondition(LaunchConfiguration("with_arm_driver")),
    )
    rviz = Node(
        package="rviz2",
        executable="rviz2",
        arguments=["-d", os.path.join(HERE, "ff3d.rviz")],
        condition=IfCondition(LaunchConfiguration("rviz")),
    )
    return LaunchDescription(args + [ff3d, arm, rviz])
