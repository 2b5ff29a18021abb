"""A controller node started in a process of its own, asked one question, and stopped.

For the tests that read what a node declares (its parameters, publishers, subscriptions) without a
graph: the test's own process never imports rclpy (pytest puts test/ on sys.path).
"""
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def controller_node_report(ros_args, report, imports=''):
    """The JSON value of the expression ``report`` (it may use ``node``), evaluated on a
    ``ControllerNode`` started with ``--ros-args *ros_args`` in a fresh process.

    ``imports``: lines run before the node is built (names ``report`` uses).
    """
    code = ('import json, rclpy\n' + imports +
            'from ifir_ros.nodes.controller import ControllerNode\n'
            f'rclpy.init(args={["--ros-args", *ros_args]!r})\n'
            'node = ControllerNode()\n'
            f'print(json.dumps({report}))\n'
            'node.destroy_node()\n'
            'rclpy.try_shutdown()\n')
    env = dict(os.environ, PYTHONPATH=str(REPO), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])
