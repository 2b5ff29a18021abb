"""Simulated FR3, probe and trainer: ``bridge`` + ``probe`` + ``trainer``.

    ros2 launch ifir_ros sim_probe_train.launch.py
    ros2 launch ifir_ros sim_probe_train.launch.py params_file:=/path/to/experiment.yaml

The probe excites the robot for its ``duration`` and writes ``out_dir`` (rosbag2 MCAP and
``probe.npz``, relative to the directory ``ros2 launch`` is started from); the trainer trains on
``probe/done`` and writes its ``out_dir``. The probe commands the robot: never run this graph
beside a controller. The graph stops when any node exits, as ``ifir_launch --nodes
bridge,probe,trainer`` does on machines without ROS tooling.

Exit code: every node's ``on_exit`` is ``ifir_ros.launch_exit.required_node_exit``, which makes
``ros2 launch`` return 1 when the node exits with a non-zero code (a ``Shutdown`` alone returns 0:
``LaunchService.run_async``; the module says why).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from ifir_ros.launch_exit import required_node_exit


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare('ifir_ros'), 'config', 'ros_demo.yaml']),
            description='ROS parameter file with bridge, probe and trainer sections'),
        Node(package='ifir_ros', executable='ifir_bridge', name='bridge',
             parameters=[params_file], output='screen', on_exit=required_node_exit),
        Node(package='ifir_ros', executable='ifir_probe', name='probe',
             parameters=[params_file], output='screen', on_exit=required_node_exit),
        Node(package='ifir_ros', executable='ifir_trainer', name='trainer',
             parameters=[params_file], output='screen', on_exit=required_node_exit),
    ])
