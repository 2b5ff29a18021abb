"""The ROS-machine install route of docs/ros_machine.md, run as far as this machine allows, and the
files that route installs: launch descriptions and the franka_ros2 effort controller configuration.

The route: a venv made with ``--system-site-packages``, ``pip install -r requirements.txt``,
``python -m colcon build`` from that venv, then the executables of ``install/ifir_ros/lib/ifir_ros``.
This machine has no /opt/ros and no apt ROS: the suite's own ``ros-jazzy-*`` wheels stand in for
/opt/ros/jazzy, found as ``setup.bash`` would make them (PYTHONPATH and LD_LIBRARY_PATH, outside the
route's venv), and PyPI's numpy / scipy / pyyaml / matplotlib for the apt packages package.xml names
(what rosdep installs). ``launch``
cannot be installed here, so the launch files are read with ``ast``, never imported.
"""
import ast
import json
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import time
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from node_report import controller_node_report

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILES = sorted((REPO / 'launch').glob('*.launch.py'))
EFFORT_YAML = REPO / 'config' / 'franka' / 'effort_controller.yaml'
FR3_YAML = REPO / 'config' / 'franka' / 'fr3_controller.yaml'
# What a Jazzy machine provides through /opt/ros/jazzy: where the system Python cannot import rclpy,
# the suite's wheels of these packages stand in for it (`_ros_underlay`).
ROS_STAND_IN = ('ros-jazzy-rclpy', 'ros-jazzy-common-interfaces', 'ros-jazzy-rmw-fastrtps-cpp')
APT_TO_PYPI = {'python3-yaml': 'pyyaml'}   # apt name -> PyPI name where they differ
# '*.so': the route compiles the simulator's kernels itself (an in-place build of this checkout
# would otherwise ride along).
NOT_COPIED = ('.git', '.venv', 'results', 'bench', 'build', 'install', 'log', '__pycache__',
              '*.egg-info', '.pytest_cache', '.hypothesis', '*.so')
NODE_OF_EXECUTABLE = {'ifir_bridge': 'bridge', 'ifir_controller': 'controller', 'ifir_probe': 'probe',
                      'ifir_trainer': 'trainer'}

# ------------------------------------------------------------------ what the sources declare
def console_scripts():
    """Executable names of setup.py's console_scripts entry points (read with ast)."""
    tree = ast.parse((REPO / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    return [elt.value.split('=')[0].strip() for elt in value.elts]
    raise AssertionError('setup.py has no console_scripts')


def exec_depends():
    return [e.text for e in ET.parse(REPO / 'package.xml').getroot().iter('exec_depend')]


def apt_python_packages():
    """{import name: PyPI name} of package.xml's python3-* exec_depends (rosdep installs them)."""
    names = [d[len('python3-'):] for d in exec_depends() if d.startswith('python3-')]
    return {name: APT_TO_PYPI.get('python3-' + name, name) for name in names}


def _call_name(call):
    return getattr(call.func, 'id', getattr(call.func, 'attr', None))


def _share_path(call):
    """'config/x.yaml' for PathJoinSubstitution([FindPackageShare('ifir_ros'), 'config', 'x.yaml'])."""
    parts = call.args[0].elts if call.args and isinstance(call.args[0], ast.List) else []
    if not parts or not isinstance(parts[0], ast.Call) or _call_name(parts[0]) != 'FindPackageShare':
        return None
    package = parts[0].args[0].value
    assert all(isinstance(p, ast.Constant) for p in parts[1:]), ast.dump(call)
    return package, '/'.join(p.value for p in parts[1:])


def read_launch(path):
    """Nodes, share paths and launch-argument defaults a launch file names, without importing it."""
    tree = ast.parse(path.read_text(), filename=str(path))
    nodes, shares, defaults = [], [], {}
    for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
        name = _call_name(call)
        kw = {k.arg: k.value for k in call.keywords}
        if name == 'Node':
            args = [a for a in getattr(kw.get('arguments'), 'elts', [])]
            nodes.append({'package': kw['package'].value, 'executable': kw['executable'].value,
                          'name': getattr(kw.get('name'), 'value', None),
                          'parameters': kw.get('parameters'), 'arguments': args,
                          'namespace': kw.get('namespace'),
                          'on_exit': getattr(kw.get('on_exit'), 'id', None)})
        elif name == 'PathJoinSubstitution' and _share_path(call):
            shares.append(_share_path(call))
        elif name == 'DeclareLaunchArgument':
            defaults[call.args[0].value] = kw.get('default_value')
    functions = {f.name: f for f in tree.body if isinstance(f, ast.FunctionDef)}
    return {'nodes': nodes, 'shares': shares, 'defaults': defaults, 'functions': functions}


class _Shutdown:
    """Stands in for launch.actions.Shutdown (launch is not installable here)."""

    def __init__(self, reason='reason not given'):
        self.reason = reason


class _Exited:
    """Stands in for launch.events.process.ProcessExited."""

    def __init__(self, returncode, process_name='controller-2'):
        self.returncode, self.process_name = returncode, process_name


def imports_from(path, module):
    """The names a launch file imports from ``module``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return {a.name for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module == module
            for a in n.names}


def default_params_file(launch):
    """Share-relative path of the ``params_file`` argument's default."""
    default = launch['defaults']['params_file']
    package, rel = _share_path(default)
    assert package == 'ifir_ros'
    return rel


# ------------------------------------------------------------------ launch files (source tree)
def test_there_is_a_launch_file_for_each_graph():
    assert {p.name for p in LAUNCH_FILES} == {'sim_controller.launch.py', 'sim_probe_train.launch.py',
                                              'fr3.launch.py'}
    graphs = {p.name: {n['executable'] for n in read_launch(p)['nodes']} for p in LAUNCH_FILES}
    assert graphs['sim_controller.launch.py'] == {'ifir_bridge', 'ifir_controller'}
    assert graphs['sim_probe_train.launch.py'] == {'ifir_bridge', 'ifir_probe', 'ifir_trainer'}
    assert graphs['fr3.launch.py'] == {'ifir_controller', 'spawner'}


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_file_names_only_what_the_package_ships(path):
    launch = read_launch(path)
    assert 'generate_launch_description' in launch['functions']
    scripts = console_scripts()
    for node in launch['nodes']:
        if node['package'] == 'ifir_ros':
            assert node['executable'] in scripts
            assert node['name'] == NODE_OF_EXECUTABLE[node['executable']]
        else:
            assert node['package'] in exec_depends(), f'{node["package"]} missing from package.xml'
    for package, rel in launch['shares']:
        assert package == 'ifir_ros' and (REPO / rel).is_file(), rel


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_every_node_has_a_section_in_the_default_parameter_file(path):
    from ifir_ros.params.schema import load_parameter_file
    launch = read_launch(path)
    doc = load_parameter_file(REPO / default_params_file(launch))
    sections = {str(k).strip('/').split('/')[-1] for k in doc}
    for node in launch['nodes']:
        if node['package'] == 'ifir_ros':
            assert node['name'] in sections, (node['name'], default_params_file(launch))


def test_fr3_launch_spawns_the_shipped_effort_controller():
    launch = read_launch(REPO / 'launch' / 'fr3.launch.py')
    spawner, = [n for n in launch['nodes'] if n['executable'] == 'spawner']
    assert spawner['package'] == 'controller_manager'
    assert spawner['arguments'][0].value == 'effort_controller'
    flag = [i for i, a in enumerate(spawner['arguments'])
            if isinstance(a, ast.Constant) and a.value == '--param-file']
    assert len(flag) == 1
    assert ('ifir_ros', 'config/franka/effort_controller.yaml') in launch['shares']
    # The spawner waits and unloads effort_controller when launch stops it; launch stops it when
    # the controller node exits, and stops the node when the spawner exits.
    assert any(isinstance(a, ast.Constant) and a.value == '--unload-on-kill'
               for a in spawner['arguments'])
    assert all(n['on_exit'] == 'required_node_exit' for n in launch['nodes'])
    assert 'effort_controller' in yaml.safe_load(EFFORT_YAML.read_text())['/**']


@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_every_required_node_fails_the_launch_when_it_fails(path, monkeypatch):
    """Each node's ``on_exit`` is the package's ``required_node_exit``: a clean exit asks for the
    shutdown (as ``Shutdown()`` did); a non-zero exit raises, which Jazzy's LaunchService.run_async
    turns into return code 1 of ``ros2 launch`` (a Shutdown event alone leaves it 0)."""
    launch = read_launch(path)
    assert launch['nodes'] and all(n['on_exit'] == 'required_node_exit' for n in launch['nodes'])
    assert 'required_node_exit' in imports_from(path, 'ifir_ros.launch_exit')
    actions_module = types.ModuleType('launch.actions')
    actions_module.Shutdown = _Shutdown
    monkeypatch.setitem(sys.modules, 'launch', types.ModuleType('launch'))
    monkeypatch.setitem(sys.modules, 'launch.actions', actions_module)
    from ifir_ros.launch_exit import required_node_exit
    actions = required_node_exit(_Exited(0), None)
    assert [type(a) for a in actions] == [_Shutdown] and 'controller-2' in actions[0].reason
    for code in (2, 1, -9):
        with pytest.raises(RuntimeError, match=f'controller-2 exited with code {code}'):
            required_node_exit(_Exited(code), None)
    # The file says which launch behaviour it relies on.
    assert 'LaunchService.run_async' in ast.get_docstring(ast.parse(path.read_text()))


def _controller_manager_accepts(doc, controller, namespace):
    """Whether Jazzy's spawner takes ``controller``'s section from a parameter file ``doc``
    when it runs in ``namespace``: a bare ``controller:`` key only in the root namespace, else
    ``/ns/controller``, ``/**/controller`` or ``/**: {controller: ...}`` (controller_manager's
    ``get_params_files_with_controller_parameters``)."""
    ns_key = f'/{controller}' if namespace == '/' else f'{namespace}/{controller}'
    if controller in doc:
        return namespace == '/'
    return (ns_key in doc or f'/**/{controller}' in doc or f'/**{ns_key}' in doc
            or controller in doc.get('/**', {}))


@pytest.mark.parametrize('namespace', ['/', '/NS1', '/left/arm'])
def test_effort_controller_file_is_accepted_in_any_namespace(namespace):
    doc = yaml.safe_load(EFFORT_YAML.read_text())
    assert _controller_manager_accepts(doc, 'effort_controller', namespace)
    # The rule the test applies refuses the old file's form under a namespace.
    bare = {'effort_controller': doc['/**']['effort_controller']}
    assert _controller_manager_accepts(bare, 'effort_controller', namespace) == (namespace == '/')


def test_fr3_launch_runs_both_nodes_in_the_bringup_namespace():
    launch = read_launch(REPO / 'launch' / 'fr3.launch.py')
    assert launch['defaults']['namespace'].value == ''
    for node in launch['nodes']:
        ns = node['namespace']
        assert _call_name(ns) == 'LaunchConfiguration' and ns.args[0].value == 'namespace', node
    # Relative, so the spawner resolves it in its namespace (<namespace>/controller_manager).
    assert launch['defaults']['controller_manager'].value == 'controller_manager'


def test_fr3_launch_names_the_joints_as_franka_bringup():
    """arm_prefix and robot_type reach the controller node as parameters, and the spawner gives
    effort_controller the same joints through franka_joint_names."""
    from ifir_ros.nodes.common import franka_joint_names
    path = REPO / 'launch' / 'fr3.launch.py'
    launch = read_launch(path)
    assert launch['defaults']['arm_prefix'].value == ''
    assert launch['defaults']['robot_type'].value == 'fr3'
    controller, = [n for n in launch['nodes'] if n['executable'] == 'ifir_controller']
    overrides = [d for d in controller['parameters'].elts if isinstance(d, ast.Dict)]
    keys = {k.value: v for d in overrides for k, v in zip(d.keys, d.values)}
    for name in ('arm_prefix', 'robot_type'):
        assert _call_name(keys[name]) == '_text' and keys[name].args[0].value == name
    spawner, = [n for n in launch['nodes'] if n['executable'] == 'spawner']
    flags = [a.value for a in spawner['arguments'] if isinstance(a, ast.Constant)]
    assert '--controller-ros-args' in flags
    assert 'franka_joint_names' in ast.unparse(launch['functions']['_spawner'])
    # What the spawner's joints argument is for a prefixed arm (the f-string of _spawner, evaluated).
    joints = franka_joint_names('left', 'fr3')
    assert f'-p joints:=[{",".join(joints)}]' == '-p joints:=[' + ','.join(
        f'left_fr3_joint{i}' for i in range(1, 8)) + ']'


# ------------------------------------------------------------------ franka_ros2 configuration
@pytest.fixture(scope='module')
def controller_node_interface():
    """Publishers, ``joints`` default and command joint order of a controller node in mode hold."""
    return controller_node_report(
        ['-p', 'mode:=hold'],
        "{'publishers': dict(node.get_publisher_names_and_types_by_node(node.get_name(), "
        "node.get_namespace())), 'joints': node.get_parameter('joints').value, "
        "'command_joints': list(JOINT_NAMES)}",
        imports='from ifir_ros.nodes.common import JOINT_NAMES\n')


def test_effort_controller_config_matches_the_controller_node(controller_node_interface):
    doc = yaml.safe_load(EFFORT_YAML.read_text())
    assert list(doc) == ['/**'] and list(doc['/**']) == ['effort_controller']
    params = doc['/**']['effort_controller']['ros__parameters']
    assert params['type'] == 'effort_controllers/JointGroupEffortController'
    assert params['update_rate'] == 1000
    iface = controller_node_interface
    # Each command carries one torque per joint of the effort controller, in the same order.
    assert params['joints'] == iface['command_joints'] == [f'fr3_joint{i}' for i in range(1, 8)]
    assert set(iface['joints']) <= set(params['joints'])
    # A JointGroupEffortController named N subscribes N/commands.
    assert iface['publishers']['/effort_controller/commands'] == ['std_msgs/msg/Float64MultiArray']


def test_fr3_parameter_file_is_valid_for_rcl_and_the_controller_schema():
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python
    from ifir_ros.params.schema import ROS_BUILTIN, load_parameter_file, node_section
    from ifir_ros.params.nodes import CONTROLLER_SCHEMA
    values = CONTROLLER_SCHEMA.validate(node_section(load_parameter_file(FR3_YAML), 'controller'),
                                        allow_unknown=ROS_BUILTIN)
    assert values['time_mode'] == 'realtime' and not values['allow_non_passive']
    assert set(values['joints']) <= set(yaml.safe_load(EFFORT_YAML.read_text())
                                        ['/**']['effort_controller']['ros__parameters']['joints'])
    rcl_fr3 = parameter_dict_from_yaml_file(str(FR3_YAML))
    assert parameter_value_to_python(rcl_fr3['use_sim_time'].value) is False
    # rcl's own YAML reader (what a controller node started with this file gets), in a namespace.
    import rclpy
    context = rclpy.Context()
    rclpy.init(args=['--ros-args', '--params-file', str(EFFORT_YAML)], context=context)
    try:
        node = rclpy.create_node('effort_controller', namespace='/NS1', context=context,
                                 automatically_declare_parameters_from_overrides=True)
        assert node.get_parameter('joints').value == [f'fr3_joint{i}' for i in range(1, 8)]
        assert node.get_parameter('type').value == 'effort_controllers/JointGroupEffortController'
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_joint_names_follow_franka_description():
    from ifir_ros.core.errors import InputError
    from ifir_ros.nodes.common import JointNameMap, franka_joint_names
    from ifir_ros.nodes.joint_state import joint_state_by_name
    assert franka_joint_names() == tuple(f'fr3_joint{i}' for i in range(1, 8))
    assert franka_joint_names('left', 'fr3') == tuple(f'left_fr3_joint{i}' for i in range(1, 8))
    for prefix in ('1arm', 'a b', '/ns'):
        with pytest.raises(InputError, match='arm_prefix'):
            franka_joint_names(prefix)
    with pytest.raises(InputError, match='robot_type'):
        franka_joint_names('', 'fer')
    names = JointNameMap('left')
    assert names.inward(['left_fr3_joint7', 'left_fr3_joint2']) == ['fr3_joint7', 'fr3_joint2']
    assert names.outward(['fr3_joint7']) == ['left_fr3_joint7']
    # Another arm's joint (or the unprefixed name) is never taken for this arm's.
    for other in ('fr3_joint7', 'right_fr3_joint7'):
        with pytest.raises(InputError, match='unknown joint'):
            names.inward([other])
    # A JointState of the prefixed arm, in any order and with the fingers: joint N is index N-1.
    order = [6, 0, 3, 1, 5, 2, 4]
    msg_names = [names.names[i] for i in order] + ['left_fr3_finger_joint1']
    q, dq = joint_state_by_name(msg_names, [0.1 * (i + 1) for i in order] + [0.04],
                                [-(i + 1.0) for i in order] + [0.0], names.names)
    assert q == pytest.approx([0.1 * (i + 1) for i in range(7)])
    assert dq == pytest.approx([-(i + 1.0) for i in range(7)])
    with pytest.raises(InputError):
        joint_state_by_name([f'fr3_joint{i}' for i in range(1, 8)], [0.0] * 7, [0.0] * 7,
                            names.names)


def test_controller_node_takes_prefixed_joint_names():
    got = controller_node_report(
        ['-p', 'mode:=hold', '-p', 'arm_prefix:=left', '-p', 'joints:=[left_fr3_joint6, left_fr3_joint7]'],
        "{'param': node.get_parameter('joints').value, 'runtime': list(node.runtime.config.joints)}")
    assert got == {'param': ['left_fr3_joint6', 'left_fr3_joint7'],
                   'runtime': ['fr3_joint6', 'fr3_joint7']}
    # The unprefixed name is refused for a prefixed arm: exit 2, naming joints.
    env = dict(os.environ, PYTHONPATH=str(REPO), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    out = subprocess.run([sys.executable, '-m', 'ifir_ros.nodes.controller', '--ros-args',
                          '-p', 'mode:=hold', '-p', 'arm_prefix:=left', '-p', 'joints:=[fr3_joint7]'],
                         env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "refusing parameter joints: unknown joint 'fr3_joint7'" in out.stdout + out.stderr


# ------------------------------------------------------------------ the install route itself
# The environment `_ros_underlay` gives the route where the system Python has no ROS (set once by
# the ``route`` fixture, for every command of the route).
_UNDERLAY = {}


def _route_env():
    """The caller's environment without what points into this checkout or another venv.

    PYTHONPATH keeps its other entries: on a ROS machine, /opt/ros/jazzy's site-packages.
    """
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'VIRTUAL_ENV')}
    path = [p for p in os.environ.get('PYTHONPATH', '').split(os.pathsep)
            if p and not Path(p).resolve().is_relative_to(REPO)]
    if path:
        env['PYTHONPATH'] = os.pathsep.join(path)
    for name, value in _UNDERLAY.items():
        env[name] = os.pathsep.join([value] + ([env[name]] if env.get(name) else []))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    return env


def _distributions_of(roots):
    """The installed distributions ``roots`` need, with everything they require, by name."""
    from importlib import metadata
    from packaging.requirements import Requirement
    found, todo = {}, list(roots)
    while todo:
        name = todo.pop()
        key = name.lower().replace('_', '-')
        if key in found:
            continue
        try:
            found[key] = dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            continue   # an optional extra's package, not installed here
        for text in dist.requires or ():
            requirement = Requirement(text)
            if requirement.marker is None or requirement.marker.evaluate({'extra': ''}):
                todo.append(requirement.name)
    return found


def _ros_underlay(root):
    """What ``source /opt/ros/jazzy/setup.bash`` gives a ROS machine, from the ROS wheels this
    suite runs on: a directory of their Python packages (and of what they require that the system
    Python lacks: apt's python3-lark, -empy, -catkin-pkg on a ROS machine) for PYTHONPATH, and their
    shared libraries for LD_LIBRARY_PATH. The route's venv then finds ROS where a ROS machine has
    it, outside the venv, and pip installs only what requirements.txt names."""
    site = Path(next(p for p in sys.path if p.endswith('site-packages') and Path(p, 'rclpy').is_dir()))
    base = getattr(sys, '_base_executable', sys.executable)
    listing = 'import importlib.metadata as m; print("\\n".join(d.metadata["Name"] for d in m.distributions()))'
    system = {name.lower().replace('_', '-') for name in subprocess.run(
        [base, '-c', listing], capture_output=True, text=True, cwd='/', check=True).stdout.split()}
    underlay = root / 'opt_ros_jazzy'
    underlay.mkdir()
    for key, dist in _distributions_of(ROS_STAND_IN).items():
        # The bootstrapper's .pth re-executes python with LD_LIBRARY_PATH, set below instead.
        if key in system or key == 'ros-wheels-bootstrapper':
            continue
        for top in {Path(f).parts[0] for f in dist.files or () if not str(f).startswith('..')}:
            if (site / top).exists() and not (underlay / top).exists():
                (underlay / top).symlink_to(site / top)
    libs = [str(site.parents[2] / 'lib')] + sorted(str(d) for d in site.glob('ros_*.libs'))
    return {'PYTHONPATH': str(underlay), 'LD_LIBRARY_PATH': os.pathsep.join(libs),
            '_ROS_WHEELS_BOOTSTRAP_COMPLETE': '1'}


def _importable(python, module):
    code = f'import importlib.util, sys; sys.exit(importlib.util.find_spec({module!r}) is None)'
    return subprocess.run([python, '-c', code], env=_route_env(), cwd='/').returncode == 0


def _run(argv, log, cwd=None, timeout=300):
    start = time.monotonic()
    out = subprocess.run(argv, cwd=cwd, env=_route_env(), capture_output=True, text=True,
                         timeout=timeout)
    log.append(f'{time.monotonic() - start:6.1f} s  {" ".join(map(str, argv))}')
    assert out.returncode == 0, f'{argv} failed:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}'
    return out


# The route takes about a minute (pip and colcon); its tests are marked slow and share one run.
@pytest.fixture(scope='module')
def route(tmp_path_factory):
    """Follow docs/ros_machine.md: venv, pip install -r requirements.txt, python -m colcon build."""
    root = tmp_path_factory.mktemp('ros_machine')
    venv, ws = root / 'ifir_venv', root / 'ws'
    python = venv / 'bin' / 'python'
    log = []
    base = getattr(sys, '_base_executable', sys.executable)
    _run([base, '-m', 'venv', '--system-site-packages', venv], log)
    if not _importable(python, 'rclpy'):
        _UNDERLAY.update(_ros_underlay(root))
        log.append(f'         ROS from {_UNDERLAY["PYTHONPATH"]} (the wheels of this suite)')
    stand_ins = [pypi for module, pypi in apt_python_packages().items() if not _importable(python, module)]
    log.append(f'         stand-ins for the system: {" ".join(stand_ins) or "none"}')
    # One pip run for the stand-ins and requirements.txt; --no-compile: byte-compiling the
    # installed packages is most of pip's time here and tells nothing about the route.
    _run([python, '-m', 'pip', 'install', '-q', '--no-compile', *stand_ins,
          '-r', REPO / 'requirements.txt'], log)
    shutil.copytree(REPO, ws / 'src' / 'ifir_ros', ignore=shutil.ignore_patterns(*NOT_COPIED))
    _run([python, '-m', 'colcon', 'build', '--packages-select', 'ifir_ros'], log, cwd=ws)
    print('\n'.join(['install route:'] + log))
    return {'venv': venv, 'ws': ws, 'prefix': ws / 'install' / 'ifir_ros',
            'share': ws / 'install' / 'ifir_ros' / 'share' / 'ifir_ros'}


@pytest.mark.slow
def test_colcon_writes_every_executable_with_the_venv_python(route):
    lib = route['prefix'] / 'lib' / 'ifir_ros'
    for script in console_scripts():
        path = lib / script
        assert path.is_file() and os.access(path, os.X_OK), path
        shebang = path.read_text().splitlines()[0]
        interpreter = Path(shebang[2:].split()[0])
        assert shebang.startswith('#!') and interpreter.parent == route['venv'] / 'bin', shebang


@pytest.mark.slow
def test_install_tree_has_the_ament_index_configs_and_launch_files(route):
    index = route['prefix'] / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'ifir_ros'
    assert index.is_file()
    assert (route['share'] / 'package.xml').is_file()
    shipped = [p.relative_to(REPO) for p in (*(REPO / 'config').rglob('*.yaml'), *LAUNCH_FILES)]
    assert len(shipped) > len(LAUNCH_FILES)
    for rel in shipped:
        assert (route['share'] / rel).is_file(), rel


@pytest.mark.slow
@pytest.mark.parametrize('path', LAUNCH_FILES, ids=lambda p: p.name)
def test_what_a_launch_file_names_is_in_the_install_tree(route, path):
    assert (route['share'] / 'launch' / path.name).is_file()
    launch = read_launch(path)
    for node in launch['nodes']:
        if node['package'] == 'ifir_ros':
            assert (route['prefix'] / 'lib' / 'ifir_ros' / node['executable']).is_file()
    for _, rel in launch['shares']:
        assert (route['share'] / rel).is_file(), rel


def _sourced(route, command):
    """bash -c 'source install/setup.bash && COMMAND', as a user runs it."""
    return ['bash', '-c', f'source {route["ws"]}/install/setup.bash && {command}']


def _installed_file(route, statement, module):
    """Where ``module`` loads from in the sourced install tree, after ``statement``."""
    out = _run(_sourced(route, f'{route["venv"]}/bin/python -c "{statement}; print({module}.__file__)"'), [],
               cwd=route['ws'])
    return Path(out.stdout.strip())


@pytest.mark.slow
def test_package_imports_from_the_install_tree(route):
    path = _installed_file(route, 'import ifir_ros, sim_bridge', 'ifir_ros')
    assert path.is_relative_to(route['prefix'])


@pytest.mark.slow
def test_colcon_builds_the_simulator_kernels(route):
    # setup.py's optional extension: colcon compiles it into the install tree (this machine has gcc
    # and the Python headers, as a ROS machine with python3-dev does).
    path = _installed_file(route, 'from sim_bridge import readout', 'readout._tick')
    assert path.is_relative_to(route['prefix']) and path.suffix == '.so'


@pytest.mark.slow
def test_installed_bridge_starts_and_stops_on_sigint(route):
    exe = route['prefix'] / 'lib' / 'ifir_ros' / 'ifir_bridge'
    proc = subprocess.Popen(_sourced(route, f'exec {exe} --ros-args -p time_mode:=lockstep'),
                            cwd=route['ws'], env=_route_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines = []
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end and proc.poll() is None:
            if select.select([proc.stdout], [], [], 0.5)[0]:
                lines.append(proc.stdout.readline())
                if re.search(r'\[bridge\]: bridge ready: lockstep', lines[-1]):
                    break
        assert any('bridge ready' in line for line in lines), ''.join(lines)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0, ''.join(lines) + proc.stdout.read()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
