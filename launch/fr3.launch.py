"""The trained controller on a real FR3, beside franka_bringup (docs/ros_machine.md).

Start franka_bringup first (it runs the controller_manager, the joint_state_broadcaster remapped
to ``franka/joint_states`` at 1 kHz, and no effort controller), then, with the same
``namespace``, ``arm_prefix`` and ``robot_type`` as franka_bringup:

    ros2 launch ifir_ros fr3.launch.py controller_file:=$PWD/controllers/ifir.yaml
    ros2 launch ifir_ros fr3.launch.py namespace:=NS1 arm_prefix:=left controller_file:=...

This spawns ``effort_controller`` (effort_controllers/JointGroupEffortController, from
``config/franka/effort_controller.yaml``, keyed ``/**`` as franka_bringup's controllers.yaml so
that a namespaced controller_manager accepts it) into the running controller_manager
(``<namespace>/controller_manager``), on the joints franka_description names:
``{arm_prefix}_{robot_type}_joint1..7``, or ``{robot_type}_joint1..7`` without a prefix; the
spawner passes them to the controller as ``-p joints:=[...]``, which overrides the file's
``fr3_joint1..7``. It starts the ``controller`` node in ``namespace`` with
``config/franka/fr3_controller.yaml`` (or ``params_file:=``) and the same ``arm_prefix`` and
``robot_type`` as parameters: the node then reads those joint names from ``franka/joint_states``,
and its ``joints`` parameter names them the same way. The node publishes
``effort_controller/commands`` at 200 Hz.

The spawner stays alive (``--unload-on-kill``): when the controller node exits for any reason,
launch stops the spawner, which deactivates and unloads effort_controller, so the last torque is
not held. If the spawner exits (spawning failed), launch stops the controller node. Neither covers
a controller node that hangs without exiting, nor ``ros2 launch`` itself being killed (SIGTERM
leaves the nodes running): read "What protects the robot" in docs/ros_machine.md before running
this.

Exit code: every node's ``on_exit`` is ``ifir_ros.launch_exit.required_node_exit``, which makes
``ros2 launch`` return 1 when the node exits with a non-zero code (a ``Shutdown`` alone returns 0:
``LaunchService.run_async``; the module says why).
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from ifir_ros.launch_exit import required_node_exit


def _text(argument):
    """A launch argument as a string parameter (launch_ros would read ``1`` as an integer)."""
    return ParameterValue(LaunchConfiguration(argument), value_type=str)


def _spawner(context):
    """The effort_controller spawner on the joints of ``arm_prefix`` and ``robot_type``."""
    from ifir_ros.nodes.common import franka_joint_names   # the node's own rule, one home
    joints = franka_joint_names(LaunchConfiguration('arm_prefix').perform(context),
                                LaunchConfiguration('robot_type').perform(context))
    effort_params = PathJoinSubstitution(
        [FindPackageShare('ifir_ros'), 'config', 'franka', 'effort_controller.yaml'])
    return [Node(package='controller_manager', executable='spawner',
                 namespace=LaunchConfiguration('namespace'),
                 arguments=['effort_controller',
                            '--param-file', effort_params,
                            '--controller-ros-args', f'-p joints:=[{",".join(joints)}]',
                            '--controller-manager', LaunchConfiguration('controller_manager'),
                            '--controller-manager-timeout', '30',
                            '--unload-on-kill'],
                 condition=IfCondition(LaunchConfiguration('spawn_effort_controller')),
                 output='screen', on_exit=required_node_exit)]


def generate_launch_description():
    params_file = LaunchConfiguration('params_file')
    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file',
            default_value=PathJoinSubstitution(
                [FindPackageShare('ifir_ros'), 'config', 'franka', 'fr3_controller.yaml']),
            description='ROS parameter file with a controller section (realtime; its joints '
                        'named as arm_prefix and robot_type name them)'),
        DeclareLaunchArgument(
            'controller_file', default_value='controllers/ifir.yaml',
            description='trained controller YAML (an absolute path is safest)'),
        DeclareLaunchArgument(
            'namespace', default_value='',
            description="franka_bringup's namespace: the controller node and the spawner run in it"),
        DeclareLaunchArgument(
            'arm_prefix', default_value='',
            description="franka_bringup's arm_prefix (joints {arm_prefix}_{robot_type}_jointN)"),
        DeclareLaunchArgument(
            'robot_type', default_value='fr3',
            description="franka_bringup's robot_type (the controller's kinematics are the FR3's)"),
        DeclareLaunchArgument(
            'controller_manager', default_value='controller_manager',
            description="franka_bringup's controller_manager node (relative: in namespace)"),
        DeclareLaunchArgument(
            'spawn_effort_controller', default_value='true',
            description='load and activate effort_controller (false if it is already active)'),
        OpaqueFunction(function=_spawner),
        Node(package='ifir_ros', executable='ifir_controller', name='controller',
             namespace=LaunchConfiguration('namespace'),
             parameters=[params_file, {'controller_file': LaunchConfiguration('controller_file'),
                                       'arm_prefix': _text('arm_prefix'),
                                       'robot_type': _text('robot_type')}],
             output='screen', on_exit=required_node_exit),
    ])
