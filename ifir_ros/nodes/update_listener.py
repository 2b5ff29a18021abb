"""The ``controller/update`` subscription, hosted in the controller loader's worker process.

A realtime controller node does not subscribe to ``controller/update`` itself: taking a message
of megabytes (rclpy copies it whole, holding the GIL, and the middleware reassembles it in the
receiving process) would stall its loop beyond a robot's 20 ms communication timeout. Its
`ControllerLoader` worker runs `UpdateListener` instead: its own rclpy context, a node
``<controller>_update`` in the controller's namespace (``ros2 node list`` shows it), and a raw
subscription to the topic name the controller node resolved (its namespace and remaps applied),
with the same QoS (`LATCHED_QOS`: transient local, depth 1).

Only the worker process imports this module: `ControllerLoader` (runtime layer, no rclpy) is
handed an `UpdateListener` by the node and calls it in the worker, where it is unpickled.
"""
from dataclasses import dataclass

__all__ = ['UpdateListener']

_SPIN_PERIOD = 0.1   # [s] how often the listener looks at its stop event


@dataclass(frozen=True)
class UpdateListener:
    """Where the worker listens for ``controller/update`` (picklable: sent to the worker).

    Attributes
    ----------
    topic : str
        The fully resolved topic name (``node.resolve_topic_name('controller/update')``).
    node_name, namespace : str
        The worker's node: the controller node's name with ``_update``, in its namespace.
    """

    topic: str
    node_name: str
    namespace: str

    @classmethod
    def of(cls, node):
        """The listener for the ``controller/update`` of rclpy node ``node``."""
        return cls(node.resolve_topic_name('controller/update'), f'{node.get_name()}_update',
                   node.get_namespace())

    def __call__(self, deliver, stop):
        """Subscribe and spin until ``stop`` (an event) is set, then shut the context down.

        ``deliver(data, key)`` gets each serialized message as bytes and a key naming that
        publication (the writer's source timestamp and sequence number): a message latched
        again to a later subscriber has the same key, a message published again a new one.
        """
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_msgs.msg import String
        from ifir_ros.nodes.common import LATCHED_QOS

        context = Context()
        context.init([])   # a context of its own: no signal handlers, no global arguments
        try:
            node = Node(self.node_name, namespace=self.namespace, context=context,
                        use_global_arguments=False, start_parameter_services=False)
            node.create_subscription(
                String, self.topic,
                lambda data, info: deliver(data, (info.get('source_timestamp'),
                                                  info.get('publication_sequence_number'))),
                LATCHED_QOS, raw=True)
            executor = SingleThreadedExecutor(context=context)
            executor.add_node(node)
            while not stop.is_set() and context.ok():
                executor.spin_once(timeout_sec=_SPIN_PERIOD)
            executor.shutdown()
            node.destroy_node()
        finally:
            context.try_shutdown()
