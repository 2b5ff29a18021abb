"""Simulated FR3 and the trained velocity controller: ``bridge`` + ``controller``.

    ros2 launch ifir_ros sim_controller.launch.py
    ros2 launch ifir_ros sim_controller.launch.py params_file:=/path/to/experiment.yaml

Every node reads its section of one parameter file (default: the package's
``config/ros_demo.yaml``, whose controller loads ``controllers/ifir.yaml`` relative to the
directory ``ros2 launch`` is started from). The graph stops when either node exits, as
``ifir_launch --nodes bridge,controller`` does on machines without ROS tooling.

Exit code: ``Shutdown`` alone makes ``ros2 launch`` return 0 whatever the node's exit code (Jazzy's
``LaunchService.run_async`` returns 0 after any shutdown event, with or without a reason). It
returns 1 when an event handler raises: ``run_async`` catches the exception, logs it, shuts the
launch down and sets its return code to 1. So ``_required`` raises for a node that exits with a
non-zero code, and only asks for the shutdown for a clean exit.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, Shutdown
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare


def _required(event, context):
    """``on_exit`` of a required node: stop the graph; fail the launch when the node failed."""
    if event.returncode != 0:
        raise RuntimeError(f'required node {event.process_name} exited with code {event.returncode}')
    return [Shutdown(reason=f'required node {event.process_name} exited')]


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution([FindPackageShare('ifir_ros'), 'config', 'ros_demo.yaml']),
            description='ROS parameter file with a bridge and a controller section'),
        Node(package='ifir_ros', executable='ifir_bridge', name='bridge',
             parameters=[params_file], output='screen', on_exit=_required),
        Node(package='ifir_ros', executable='ifir_controller', name='controller',
             parameters=[params_file], output='screen', on_exit=_required),
    ])
