"""Start the bridge / controller / probe / trainer nodes an experiment YAML configures.

The nodes run as processes of a `supervisor.Supervisor`. The launcher waits until every node's
interface is visible (readiness), then supervises: Ctrl-C (SIGINT) or SIGTERM is forwarded to all
nodes and the launcher exits 0 once they stopped; if a node dies, the others are stopped and the
launcher exits 1 naming the node and its exit code.

``-p NODE.NAME:=VALUE`` (repeatable) overrides one parameter of one node over the file, as
``ros2 run ... --ros-args -p NAME:=VALUE`` does: VALUE is YAML, checked against the node's schema
with the file's section before any node starts (a bad name or value exits 2 naming it), then
handed to the node as ``-p NAME:=VALUE`` after ``--params-file``, which rcl lets win.
"""
import argparse
import json
import signal
import sys
import time

from ifir_ros.core.errors import InputError
import yaml

from ifir_ros.params.schema import ROS_BUILTIN, load_parameter_file, node_section
from ifir_ros.supervisor import NODES, Supervisor, graph_env, node_command

__all__ = ['NODES', 'graph_env', 'node_command', 'nodes_in_file', 'parse_overrides',
           'override_args', 'wait_ready', 'main']

# What each node offers once it is up: (kind, name) checked in the ROS graph.
_READY = {
    'bridge': ('service', '/bridge/reset'),
    'controller': ('publisher', '/effort_controller/commands'),
    'probe': ('publisher', '/probe/done'),
    'trainer': ('service', '/trainer/train'),
}


def nodes_in_file(path):
    """The nodes of NODES that have a section in the parameter file, in start order."""
    doc = load_parameter_file(path, field='experiment')
    keys = {str(k).strip('/').split('/')[-1] for k in doc}
    return [n for n in NODES if n in keys]


def parse_overrides(items):
    """``NODE.NAME:=VALUE`` strings -> ``{node: {name: value}}`` with YAML-typed values.

    Raises
    ------
    InputError
        ``-p``: not of that form, or a value that is not YAML.
    """
    out = {}
    for item in items:
        key, sep, text = item.partition(':=')
        node, dot, name = key.partition('.')
        if not sep or not dot or not node or not name:
            raise InputError('-p', f'expected NODE.NAME:=VALUE, got {item!r}')
        try:
            out.setdefault(node, {})[name] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise InputError('-p', f'{item!r}: the value is not valid YAML') from None
    return out


def override_args(path, nodes, overrides):
    """``{node: ['-p', 'NAME:=VALUE', ...]}`` for the nodes of the graph, each checked.

    Every override is validated with the node's file section through the node's schema (what
    the node itself does at start), so a refused one stops the launch before anything runs.

    Raises
    ------
    InputError
        Naming ``NODE.NAME``: a node that is not in the graph, a name the schema does not know, or
        a value it refuses.
    """
    from ifir_ros.params.nodes import NODE_SCHEMAS as schemas
    doc = load_parameter_file(path, field='experiment') if overrides else {}
    args = {}
    for node, values in overrides.items():
        if node not in nodes:
            raise InputError(f'{node}.{next(iter(values))}', f'no node {node!r} in this graph '
                             f'({", ".join(nodes)})')
        merged = dict(node_section(doc, node))
        for name, value in values.items():
            if name not in schemas[node].names():
                raise InputError(f'{node}.{name}', f'unknown parameter of node {node!r}')
            merged[name] = value
        try:
            schemas[node].validate(merged, allow_unknown=ROS_BUILTIN)
        except InputError as exc:
            raise InputError(f'{node}.{exc.field}', exc.message) from None
        # JSON is YAML: rcl reads a quoted string, a number, a boolean or a list back unchanged.
        args[node] = [a for name, value in values.items()
                      for a in ('-p', f'{name}:={json.dumps(value)}')]
    return args


def wait_ready(sup, timeout=60.0):
    """Wait until every node of ``sup`` offers its interface; False on timeout or a node's death."""
    import rclpy
    context = rclpy.Context()
    domain = int(sup.env.get('ROS_DOMAIN_ID', '0'))
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node('ifir_launch_probe', context=context)
    pending = set(sup.nodes)
    try:
        end = time.monotonic() + timeout
        while pending and time.monotonic() < end and sup.dead() is None:
            for name in list(pending):
                if _offered(node, *_READY[name]):
                    pending.discard(name)
                    sup.log(f'[ifir_launch] {name} ready')
            time.sleep(0.1)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    return not pending


def _offered(node, kind, name):
    if kind == 'service':
        return any(n == name for n, _ in node.get_service_names_and_types())
    return node.count_publishers(name) > 0


def _parse(argv):
    parser = argparse.ArgumentParser(prog='ifir_launch', description=__doc__.splitlines()[0])
    parser.add_argument('experiment', help='ROS 2 parameter YAML with a section per node')
    parser.add_argument('--nodes', default=None,
                        help='comma-separated subset of bridge,controller,probe,trainer '
                             '(default: every node with a section in the file)')
    parser.add_argument('--ready-timeout', type=float, default=60.0, help='[s] readiness wait')
    parser.add_argument('-p', dest='overrides', action='append', default=[],
                        metavar='NODE.NAME:=VALUE',
                        help='override one parameter of one node, e.g. '
                             'controller.controller_file:=results/joint_nominal/controllers/ifir.yaml '
                             '(YAML value, checked by the node\'s schema; repeatable)')
    return parser.parse_args(argv)


def main(argv=None):
    args = _parse(argv)
    try:
        nodes = args.nodes.split(',') if args.nodes else nodes_in_file(args.experiment)
        for name in nodes:
            node_command(name, args.experiment)
        if not nodes:
            raise InputError('nodes', f'{args.experiment} has no section for any of {NODES}')
        ros_args = override_args(args.experiment, nodes, parse_overrides(args.overrides))
    except InputError as exc:
        print(f'ifir_launch: {exc}', file=sys.stderr)
        return 2
    sup = Supervisor(args.experiment, nodes, ros_args=ros_args)
    stop = {'signal': None}

    def on_signal(signum, frame):
        stop['signal'] = signum
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    sup.start()
    if not wait_ready(sup, args.ready_timeout) and stop['signal'] is None:
        died = sup.dead()
        sup.stop()
        why = f'{died[0]} died with exit code {died[1]}' if died else 'timeout'
        print(f'ifir_launch: graph not ready ({why})', file=sys.stderr)
        return 1
    return _supervise(sup, stop)


def _supervise(sup, stop):
    while stop['signal'] is None:
        died = sup.dead()
        if died is not None:
            print(f'ifir_launch: {died[0]} died with exit code {died[1]}; stopping the others',
                  file=sys.stderr)
            sup.stop()
            return 1
        time.sleep(0.1)
    sup.log('[ifir_launch] shutting down')
    sup.stop(signal.SIGINT)
    return 0


if __name__ == '__main__':
    sys.exit(main())
