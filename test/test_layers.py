"""The package's layers, as DESIGN.md states them, held by parsing every module's imports.

Each room has a rank; a module may import its own room and rooms of a lower rank, nothing else.
Every import counts: at the top of a module and inside a function (a lazy import runs up a layer
all the same). The checker is tested on a planted upward import, so it cannot pass vacuously.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# The rank of each room: core's rooms first (foundation, then concepts), then the package's layers.
RANKS = {
    'ifir_ros.core.errors': 0,
    'ifir_ros.core.validation': 1,
    'ifir_ros.core.probe_data': 2, 'ifir_ros.core.robot': 2, 'ifir_ros.core.vrft': 2,
    'ifir_ros.core.controllers': 3, 'ifir_ros.core.signals': 3, 'ifir_ros.core.passivity': 3,
    'ifir_ros.core.synthesis': 4, 'ifir_ros.core.prediction': 4,
    'ifir_ros.core.training': 5,
    'ifir_ros.core': 6,                   # the package docstring itself
    'ifir_ros.formats': 10, 'sim_bridge': 10,
    'ifir_ros.runtime': 20,
    'ifir_ros.params': 30, 'ifir_ros.supervisor': 30, 'ifir_ros.plots': 30,
    'ifir_ros.launch_exit': 30,
    'ifir_ros.nodes': 40,
    'ifir_ros.experiment': 50, 'ifir_ros.launcher': 50, 'ifir_ros.train_cli': 50,
    'ifir_ros.experiment_cli': 60,
    'ifir_ros': 70,
}

# Outside packages a layer must never import, whatever its rank.
FORBIDDEN = {
    'ifir_ros.core': ('rclpy', 'mujoco', 'rosbags', 'matplotlib', 'yaml'),
    'ifir_ros.formats': ('rclpy', 'mujoco'),
    'ifir_ros.runtime': ('rclpy', 'mujoco'),
    'ifir_ros.params': ('rclpy', 'mujoco'),
    'sim_bridge': ('rclpy',),
}

PACKAGES = ('ifir_ros', 'sim_bridge')


def room(module):
    """The longest room name that is ``module`` or one of its parents."""
    parts = module.split('.')
    for n in range(len(parts), 0, -1):
        name = '.'.join(parts[:n])
        if name in RANKS:
            return name
    raise KeyError(module)


def module_name(path, root):
    parts = path.relative_to(root).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def imports(source, path, module, root):
    """(line, imported module) for every import in ``path``; relative ones resolved, and
    ``from package import module`` read as the module."""
    is_package = path.name == '__init__.py'
    for node in ast.walk(ast.parse(source, str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                parent = module.split('.')[:len(module.split('.')) - node.level + is_package]
                base = '.'.join(parent + ([node.module] if node.module else []))
            for alias in node.names:
                name = f'{base}.{alias.name}'
                stem = root / name.replace('.', '/')
                is_module = stem.with_suffix('.py').exists() or (stem / '__init__.py').exists()
                yield node.lineno, name if is_module else base
        elif isinstance(node, ast.Call) and getattr(node.func, 'attr', None) == 'import_module':
            if node.args and isinstance(node.args[0], ast.Constant):
                yield node.lineno, node.args[0].value


def violations(root, planted=None):
    """Every import in the packages under ``root`` that runs up a layer or into a forbidden package.

    ``planted`` maps a file (relative to root) to text read as appended to it.
    """
    planted = planted or {}
    found = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob('*.py')):
            module = module_name(path, root)
            here = room(module)
            source = path.read_text() + planted.get(str(path.relative_to(root)), '')
            for line, target in imports(source, path, module, root):
                top = target.split('.')[0]
                where = f'{path.relative_to(root)}:{line}'
                if top in PACKAGES:
                    there = room(target)
                    if there != here and RANKS[there] >= RANKS[here]:
                        found.append(f'{where}: {here} (rank {RANKS[here]}) imports {target} '
                                     f'(rank {RANKS[there]})')
                for layer, banned in FORBIDDEN.items():
                    if (module == layer or module.startswith(layer + '.')) and top in banned:
                        found.append(f'{where}: {layer} imports {top}')
    return found


def test_no_module_imports_up_a_layer():
    assert violations(ROOT) == []


def test_every_module_has_a_room():
    for package in PACKAGES:
        for path in (ROOT / package).rglob('*.py'):
            room(module_name(path, ROOT))    # a KeyError names the module without a rank


@pytest.mark.parametrize('victim, planted, expected', [
    ('ifir_ros/core/errors.py', 'import ifir_ros.runtime.clocks\n', 'ifir_ros.core.errors (rank 0)'),
    ('ifir_ros/formats/atomic.py', 'from ifir_ros.params import schema\n', 'ifir_ros.formats (rank 10)'),
    ('ifir_ros/runtime/clocks.py', '    from ..nodes import common\n', 'ifir_ros.runtime (rank 20)'),
    ('ifir_ros/core/vrft/gram.py', 'from ifir_ros.core.synthesis import qp\n', 'ifir_ros.core.vrft (rank 2)'),
    ('ifir_ros/core/signals/metrics.py', 'import rclpy\n', 'ifir_ros.core imports rclpy'),
])
def test_a_planted_upward_import_is_found(victim, planted, expected):
    if planted.startswith(' '):          # a lazy import inside a function
        planted = 'def _planted():\n' + planted
    found = violations(ROOT, {victim: '\n' + planted})
    assert len(found) == 1 and expected in found[0], found
