"""Parameters: typed, ranged schemas of the nodes' ROS parameters, above the runtime.

- ``schema``: ``Param``, ``Schema``, bounded safe reading and writing of ROS parameter YAML.
- ``nodes``: the node schemas (bridge, controller, probe, trainer) and their runtime objects.
"""
