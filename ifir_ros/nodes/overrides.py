"""What ``automatically_declare_parameters_from_overrides=True`` does, for an empty list too.

rclpy gives an override ``[]`` (``-p 'joints:=[]'``, ``baselines: []`` in a parameter file) the type
PARAMETER_NOT_SET and then refuses to declare it, with a traceback out of the Node constructor. Here
each override is declared as given, and an empty list takes the array type the node's `Schema`
names for it; an empty list for a scalar parameter is refused naming the parameter.
"""
from rclpy.parameter import Parameter

from ifir_ros.nodes.common import ConfigRefused

__all__ = ['declare_overrides']

_ARRAY_TYPES = {'double[]': Parameter.Type.DOUBLE_ARRAY, 'string[]': Parameter.Type.STRING_ARRAY,
                'int[]': Parameter.Type.INTEGER_ARRAY}


def declare_overrides(node, schema):
    """Declare every parameter override of ``node`` (create it with
    ``automatically_declare_parameters_from_overrides=False``), then `declare_schema` as usual.

    Raises
    ------
    ConfigRefused
        Naming a parameter given as an empty list that is no list parameter of ``schema``.
    """
    for name, param in node._parameter_overrides.items():
        if node.has_parameter(name):  # rclpy's own (use_sim_time), already declared with it
            continue
        if param.type_ != Parameter.Type.NOT_SET:
            node.declare_parameter(name, param.value)
            continue
        known = schema.get(name) if name in schema.names() else None
        if known is None or known.type not in _ARRAY_TYPES:
            expected = f'a {known.type}' if known is not None else 'a known parameter'
            raise ConfigRefused(name, f'expected {expected}, got an empty list')
        array = _ARRAY_TYPES[known.type]
        node.declare_parameter(name, array)
        node.set_parameters([Parameter(name, array, [])])
