"""Simulated FR3 and the trained velocity controller: ``bridge`` + ``controller``.

    ros2 launch ifir_ros sim_controller.launch.py
    ros2 launch ifir_ros sim_controller.launch.py params_file:=/path/to/experiment.yaml

Every node reads its section of one parameter file (default: the package's
``config/ros_demo.yaml``, whose controller loads ``controllers/ifir.yaml`` relative to the
directory ``ros2 launch`` is started from). The graph stops when either node exits, as
``ifir_launch --nodes bridge,controller`` does on machines without ROS tooling.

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
            description='ROS parameter file with a bridge and a controller section'),
        Node(package='ifir_ros', executable='ifir_bridge', name='bridge',
             parameters=[params_file], output='screen', on_exit=required_node_exit),
        Node(package='ifir_ros', executable='ifir_controller', name='controller',
             parameters=[params_file], output='screen', on_exit=required_node_exit),
    ])
