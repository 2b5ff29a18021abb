"""Simulated FR3, probe and trainer: ``bridge`` + ``probe`` + ``trainer``.

    ros2 launch ifir_ros sim_probe_train.launch.py
    ros2 launch ifir_ros sim_probe_train.launch.py params_file:=/path/to/experiment.yaml

The probe excites the robot for its ``duration`` and writes ``out_dir`` (rosbag2 MCAP and
``probe.npz``, relative to the directory ``ros2 launch`` is started from); the trainer trains on
``probe/done`` and writes its ``out_dir``. The probe commands the robot: never run this graph
beside a controller. The graph stops when any node exits, as ``ifir_launch --nodes
bridge,probe,trainer`` does on machines without ROS tooling.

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
            description='ROS parameter file with bridge, probe and trainer sections'),
        Node(package='ifir_ros', executable='ifir_bridge', name='bridge',
             parameters=[params_file], output='screen', on_exit=_required),
        Node(package='ifir_ros', executable='ifir_probe', name='probe',
             parameters=[params_file], output='screen', on_exit=_required),
        Node(package='ifir_ros', executable='ifir_trainer', name='trainer',
             parameters=[params_file], output='screen', on_exit=_required),
    ])
