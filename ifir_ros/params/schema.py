"""Typed, validated parameter schemas (in the spirit of generate_parameter_library).

One schema per node serves three users: the ROS node declares each parameter from it (type, range,
description), the CLIs read the same node section of an experiment YAML through it, and both reject
unknown names, wrong types and out-of-range values with the parameter's name.
"""
from dataclasses import dataclass, field
import math

import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.formats.regular_file import read_regular_file

_TYPES = {
    'bool': (bool,),
    'int': (int,),
    'double': (float, int),
    'string': (str,),
    'double[]': (list, tuple),
    'string[]': (list, tuple),
    'int[]': (list, tuple),
    # One string or a list of them (a parameter that names one file or several): checked to a list,
    # '' to an empty one.
    'strings': (str, list, tuple),
}
# The type of each item of a list type.
_ITEM_TYPES = {'double[]': 'double', 'string[]': 'string', 'int[]': 'int', 'strings': 'string'}


@dataclass(frozen=True)
class Param:
    """One parameter: name (dotted, as ROS flattens nested YAML), type, default, description, range."""

    name: str
    type: str
    default: object
    description: str
    min: float = None
    max: float = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    choices: tuple = ()

    def __post_init__(self):
        if self.type not in _TYPES:
            raise ValueError(f'unknown parameter type {self.type!r} for {self.name}')

    def range_text(self):
        """Human-readable range, used in descriptions and error messages."""
        parts = []
        if self.min is not None:
            parts.append(('> ' if self.min_exclusive else '>= ') + f'{self.min:g}')
        if self.max is not None:
            parts.append(('< ' if self.max_exclusive else '<= ') + f'{self.max:g}')
        if self.choices:
            parts.append('one of ' + ', '.join(map(str, self.choices)))
        return ' and '.join(parts)

    def check(self, value):
        """Return the value coerced to the declared type, or raise InputError naming the parameter."""
        value = self._coerce(value)
        items = value if self.type.endswith('[]') else [value]
        for item in items:
            self._check_range(item)
        return value

    def _coerce(self, value):
        ok = _TYPES[self.type]
        if self.type == 'double' and isinstance(value, bool) or \
                self.type == 'int' and isinstance(value, bool) or not isinstance(value, ok):
            raise InputError(self.name, f'expected {self.type}, got {type(value).__name__} {value!r}')
        if self.type == 'double':
            value = float(value)
            if not math.isfinite(value):
                raise InputError(self.name, f'must be finite, got {value!r}')
        if self.type == 'strings' and isinstance(value, str):
            value = [value] if value else []
        item_type = _ITEM_TYPES.get(self.type)
        if item_type is not None:
            value = [Param(f'{self.name}[{i}]', item_type, None, '')._coerce(v) for i, v in enumerate(value)]
        return value

    def _check_range(self, item):
        if self.choices and item not in self.choices:
            raise InputError(self.name, f'{item!r} is not {self.range_text()}')
        if self.min is not None and (item < self.min or self.min_exclusive and item == self.min) or \
                self.max is not None and (item > self.max or self.max_exclusive and item == self.max):
            raise InputError(self.name, f'{item!r} out of range: must be {self.range_text()}')


@dataclass(frozen=True)
class Schema:
    """An ordered set of parameters for one node."""

    node: str
    params: tuple = field(default_factory=tuple)

    def names(self):
        return [p.name for p in self.params]

    def get(self, name):
        for p in self.params:
            if p.name == name:
                return p
        raise KeyError(name)

    def defaults(self):
        return {p.name: p.default for p in self.params}

    def validate(self, values, allow_unknown=()):
        """Merge ``values`` (flat dotted names) over the defaults, checking every name and value.

        Parameters
        ----------
        values : dict
            Flat ``{dotted.name: value}``; nested dicts are flattened first.
        allow_unknown : iterable of str
            Name prefixes that are accepted and ignored (e.g. ROS's own ``use_sim_time``).
        """
        flat = flatten(values)
        known = set(self.names())
        out = self.defaults()
        for name, value in flat.items():
            if name not in known:
                if any(name == a or name.startswith(a + '.') for a in allow_unknown):
                    continue
                raise InputError(name, f'unknown parameter of node {self.node!r}')
            out[name] = self.get(name).check(value)
        for p in self.params:
            if out[p.name] is None:
                raise InputError(p.name, 'required parameter is not set')
        return out


ROS_BUILTIN = ('use_sim_time', 'qos_overrides', 'start_type_description_service')


def flatten(values, prefix=''):
    """Flatten nested dicts into dotted keys, the way ROS 2 reads a parameter YAML."""
    flat = {}
    for key, value in (values or {}).items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


# A ROS 2 parameter file is a few kilobytes; these caps keep a hostile file (a huge document, an
# alias bomb whose expansion is exponential in its size) from exhausting memory or time, and are far
# above any real experiment file (config/*.yaml: < 4 KiB, < 300 nodes, no aliases).
MAX_PARAMETER_FILE_BYTES = 1 << 20
MAX_PARAMETER_NODES = 100_000
_MESSAGE_CHARS = 300


def load_parameter_file(path, field='config'):
    """A ROS 2 parameter YAML as a dict of node sections; bad files raise InputError(field).

    The file is read as UTF-8 text of at most MAX_PARAMETER_FILE_BYTES, composed with the safe
    loader, and refused when its node graph, with every alias expanded, exceeds
    MAX_PARAMETER_NODES nodes or when an alias refers to a node that contains it. Every error is
    one line.
    """
    text = _read_text(path, field)
    try:
        loader = yaml.SafeLoader(text)
        try:
            root = loader.get_single_node()
            if root is not None:
                _check_expanded_size(root, path, field)
                document = loader.construct_document(root)
            else:
                document = None
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise InputError(field, f'{path} is not valid YAML: {_one_line(exc)}') from None
    except RecursionError:
        raise InputError(field, f'{path} nests too deeply') from None
    if not isinstance(document, dict):
        raise InputError(field, f'{path} is not a ROS 2 parameter file (a mapping of node names)')
    return document


def _read_text(path, field):
    raw = read_regular_file(path, field, MAX_PARAMETER_FILE_BYTES)
    try:
        return raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise InputError(field, f'{path} is not UTF-8 text (byte {exc.start})') from None


def _one_line(exc):
    text = ' '.join(str(exc).split())
    return text if len(text) <= _MESSAGE_CHARS else text[:_MESSAGE_CHARS] + '...'


def _check_expanded_size(root, path, field):
    """Count the nodes of ``root`` with aliases expanded (memoised), refusing cycles and bombs."""
    sizes, on_path = {}, set()
    stack = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            on_path.discard(key)
            size = 1 + sum(sizes[id(c)] for c in _children(node))
            if size > MAX_PARAMETER_NODES:
                raise InputError(field, f'{path} expands to more than {MAX_PARAMETER_NODES} YAML nodes '
                                        '(an alias bomb?)')
            sizes[key] = size
            continue
        if key in sizes:
            continue
        if key in on_path:
            raise InputError(field, f'{path} has a recursive alias (line {node.start_mark.line + 1})')
        on_path.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in on_path:
                raise InputError(field, f'{path} has a recursive alias (line {child.start_mark.line + 1})')
            if id(child) not in sizes:
                stack.append((child, False))


def _children(node):
    if isinstance(node, yaml.SequenceNode):
        return node.value
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return ()


WILDCARD_SECTIONS = ('/**', '**')   # ROS's section for every node, read as a base layer


def node_section(document, node, required=False):
    """The ``ros__parameters`` of ``node`` in a ROS 2 parameter YAML, with ``/**`` as a base layer.

    Accepts ``node:``, ``/node:`` and namespaced forms ``/ns/node:``. With ``required``, a file
    with neither a ``node`` nor a ``/**`` section is an InputError('config') naming the sections it
    has (a ``trainr:`` typo must not train silently on the defaults).
    """
    if not isinstance(document, dict):
        raise InputError('config', 'a ROS 2 parameter file must be a mapping of node names')
    for key in document:
        if not isinstance(key, str):
            raise InputError('config', f'node name {key!r} is not a string')
    merged, found = {}, False
    for key in WILDCARD_SECTIONS:
        if key in document:
            merged.update(flatten(_ros_parameters(document[key], key)))
            found = True
    for key, body in document.items():
        if key.strip('/').split('/')[-1] == node:
            merged.update(flatten(_ros_parameters(body, key)))
            found = True
    if required and not found:
        names = ', '.join(repr(k) for k in list(document)[:10])
        raise InputError('config', f"no '{node}' section (nor '/**') found; the file has {names}")
    return merged


def check_sections(document, known, field='config'):
    """Refuse a top-level section of a parameter file that names none of the ``known`` nodes.

    A section is known when it is ``/**`` (or ``**``) or its last ``/``-separated part (``trainer``,
    ``/trainer``, ``/ns/trainer``) is one of ``known``, the way `node_section` finds it; any other
    section would be read by no node, so a ``ghost:`` or ``trainr:`` would be ignored silently.

    Raises
    ------
    InputError
        ``<field>.<section>`` naming the first unknown section and the known ones.
    """
    if not isinstance(document, dict):
        raise InputError(field, 'a ROS 2 parameter file must be a mapping of node names')
    for key in document:
        if not isinstance(key, str):
            raise InputError(field, f'node name {key!r} is not a string')
        if key not in WILDCARD_SECTIONS and key.strip('/').split('/')[-1] not in known:
            name = key if len(key) <= 80 else key[:80] + '...'
            raise InputError(f'{field}.{name}', f'unknown section {name!r}: the sections of this file '
                                                f'are {", ".join(known)} and /**')


def _ros_parameters(body, key):
    if not isinstance(body, dict) or 'ros__parameters' not in body:
        raise InputError(f'config.{key}', "missing 'ros__parameters'")
    params = body['ros__parameters'] or {}
    if not isinstance(params, dict):
        raise InputError(f'config.{key}.ros__parameters', 'expected a mapping of parameter names')
    _check_keys(params, f'{key}.ros__parameters')
    return params


def _check_keys(mapping, where):
    """Parameter names are strings (ROS 2 rejects the integer or null keys YAML allows)."""
    for name, value in mapping.items():
        if not isinstance(name, str) or not name:
            raise InputError(f'config.{where}', f'parameter name {name!r} is not a non-empty string')
        if isinstance(value, dict):
            _check_keys(value, f'{where}.{name}')


def write_parameter_file(path, sections):
    """Write a ROS 2 parameter YAML: ``{node: {param: value}}`` -> ``node: ros__parameters: ...``.

    Tuples are written as YAML lists (ROS reads them as arrays); returns ``path``.
    """
    doc = {node: {'ros__parameters': {k: (list(v) if isinstance(v, tuple) else v)
                                      for k, v in values.items()}}
           for node, values in sections.items()}
    with open(path, 'w') as f:
        yaml.safe_dump(doc, f, sort_keys=False)
    return path
