# The torque-from-a-topic controller that franka_bringup's controllers.yaml does not define.
# Loaded into franka_bringup's running controller_manager by the spawner (docs/ros_machine.md):
#   ros2 run controller_manager spawner effort_controller \
#     --param-file $(ros2 pkg prefix --share ifir_ros)/config/franka/effort_controller.yaml
# Keyed `/**` (any namespace), as franka_bringup's controllers.yaml: under a namespaced bringup
# the Jazzy spawner refuses a file keyed by the bare controller name ("Missing namespace ... or
# wildcard in parameter file"), and accepts `/**: effort_controller:` in any namespace.
# The spawner reads the controller's type from `type` here. It then subscribes
# effort_controller/commands in its namespace (std_msgs/Float64MultiArray, 7 values in the joint
# order below, desired joint torques without gravity [Nm]), which is what ifir_controller publishes.
# It holds the last command until the next one arrives (no timeout of its own).
# The joints are franka_description's names without arm_prefix; fr3.launch.py overrides them
# (-p joints:=[...]) with {arm_prefix}_{robot_type}_joint1..7 from its launch arguments.
/**:
  effort_controller:
    ros__parameters:
      type: effort_controllers/JointGroupEffortController
      update_rate: 1000            # Hz, franka_bringup's controller_manager rate
      joints:
        - fr3_joint1
        - fr3_joint2
        - fr3_joint3
        - fr3_joint4
        - fr3_joint5
        - fr3_joint6
        - fr3_joint7
