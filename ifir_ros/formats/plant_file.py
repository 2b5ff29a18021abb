"""The calibrated plant file: bridge parameter values that make the simulated FR3 as hard as the paper's.

``config/plant/calibrated.yaml`` (written by ``ifir_calibrate``)::

    plant:
      values: {delay_ticks: 1, strip_width: 0.05, ...}   # bridge parameter names
      ranges: {delay_ticks: [1, 3], ...}                 # the plausible range of each value
      sources: {delay_ticks: "...", ...}
      fit: {...}                                         # what the calibration measured

The bridge applies ``values`` when its parameter ``plant`` is ``calibrated``. The file is a small
YAML document: anything but a regular file of at most `MAX_BYTES` is refused before it is read (a
device such as ``/dev/zero`` would never end), and every problem is one `InputError` line.
"""
import os

import yaml

from ifir_ros.core.errors import InputError
from ifir_ros.formats.regular_file import read_regular_file
from ifir_ros.formats.share import config_dirs

# In its own folder: it is not a ROS parameter file like the experiment files in config/.
PLANT_FILE = os.path.join('plant', 'calibrated.yaml')
# The parameters a plant file may set: the plant's effects and the strip's unknowns.
PLANT_KEYS = ('delay_ticks', 'torque_bandwidth_hz', 'dq_filter_hz', 'friction', 'joint_stiffness',
              'transmission_damping', 'strip_width', 'strip_thickness', 'strip_damping_ratio',
              'strip_mount')
# The shipped file is about 2 kB (values, ranges, sources, fit); a thousand times that is no plant file.
MAX_BYTES = 1 << 20
FIELD = 'plant_file'


def default_plant_path():
    """The shipped file, in the first configuration folder that has it (`config_dirs`)."""
    candidates = [os.path.join(d, PLANT_FILE) for d in config_dirs()]
    for path in candidates:
        if os.path.isfile(path):
            return path
    raise InputError(FIELD, f'no {PLANT_FILE} in {", ".join(config_dirs())}')


def value_field(key):
    """How an error names the plant file's value ``key``: as written in the file."""
    return f'{FIELD} values.{key}'


def _read_text(path):
    """The file's text; refuses what is not a regular text file of at most `MAX_BYTES`."""
    data = read_regular_file(path, FIELD, MAX_BYTES)
    try:
        return data.decode('utf-8')
    except UnicodeDecodeError:
        raise InputError(FIELD, f'{path} is not UTF-8 text') from None


def _parse(path, text):
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(exc, 'problem', None) or type(exc).__name__
        raise InputError(FIELD, f'{path} is not valid YAML{where}: {problem}') from None


def load_plant_values(path=''):
    """The ``plant.values`` mapping of a plant file (``''``: the shipped one).

    Returns
    -------
    dict
        Bridge parameter name -> value, only names of :data:`PLANT_KEYS`.

    Raises
    ------
    InputError
        Field ``plant_file``: not a readable regular file of at most `MAX_BYTES`, not YAML, no
        ``plant.values`` mapping, or a name that is no plant parameter.
    """
    path = path or default_plant_path()
    doc = _parse(path, _read_text(path))
    plant = doc.get('plant') if isinstance(doc, dict) else None
    values = plant.get('values') if isinstance(plant, dict) else None
    if not isinstance(values, dict):
        raise InputError(FIELD, f'{path} has no plant.values mapping')
    unknown = sorted(str(k) for k in set(values) - set(PLANT_KEYS))
    if unknown:
        raise InputError(FIELD, f'{path}: not plant parameters: {", ".join(unknown)}')
    return dict(values)
