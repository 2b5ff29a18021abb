"""Where the package's shipped configuration files are, installed or in the source tree."""
import os
import sys

__all__ = ['config_dirs']


def config_dirs():
    """Where experiment YAMLs live: the installed package's share directory as the ament index
    finds it (``get_package_share_directory``), the source tree, then ``share/ifir_ros/config``
    under this Python's prefix (a pip install without the ament index)."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(os.path.join(get_package_share_directory('ifir_ros'), 'config'))
    except (ImportError, LookupError, OSError):
        # Not installed through colcon / ament (OSError: AMENT_PREFIX_PATH is unset): the source
        # tree and the prefix remain.
        pass
    here = os.path.dirname(os.path.abspath(__file__))
    dirs.append(os.path.normpath(os.path.join(here, '..', '..', 'config')))
    dirs.append(os.path.join(sys.prefix, 'share', 'ifir_ros', 'config'))
    return list(dict.fromkeys(d for d in dirs if os.path.isdir(d)))
