"""Pure runtime objects (controller, probe, bridge loop) driven by the ROS nodes and the embedded runner."""
