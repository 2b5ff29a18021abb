"""Experiment files are found through the ament index when the package is installed, else in the
source tree."""
import os

import pytest

pytest.importorskip('ament_index_python')

from ifir_ros.experiment.config import find_experiment  # noqa: E402
from ifir_ros.formats.share import config_dirs  # noqa: E402

SOURCE = os.path.normpath(os.path.join(os.path.dirname(__file__), '..', 'config'))


def test_installed_share_directory_comes_first(tmp_path, monkeypatch):
    marker = tmp_path / 'share' / 'ament_index' / 'resource_index' / 'packages'
    marker.mkdir(parents=True)
    (marker / 'ifir_ros').write_text('')
    share = tmp_path / 'share' / 'ifir_ros' / 'config'
    share.mkdir(parents=True)
    (share / 'only_installed.yaml').write_text('experiment:\n  ros__parameters: {}\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    assert config_dirs()[:2] == [str(share), SOURCE]
    assert find_experiment('only_installed') == str(share / 'only_installed.yaml')


def test_source_tree_without_an_ament_install(monkeypatch):
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    assert config_dirs()[0] == SOURCE
    assert find_experiment('joint_nominal') == os.path.join(SOURCE, 'joint_nominal.yaml')
