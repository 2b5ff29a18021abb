"""DESIGN.md's module table is the one tools/module_table.py generates from the tree as it is."""
import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location('module_table', ROOT / 'tools' / 'module_table.py')
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    return tool


def test_the_design_table_is_generated_from_the_tree():
    tool = _tool()
    design = (ROOT / 'DESIGN.md').read_text(encoding='utf-8')
    assert design == tool.replaced(design, tool.table()), \
        'DESIGN.md is out of date: run python tools/module_table.py --write'


def test_every_module_has_a_row_and_a_summary():
    tool = _tool()
    rows = tool.table().splitlines()[2:]
    assert len(rows) == len(tool.modules())
    empty = [row.split(' | ')[0] for row in rows if row.split(' | ')[1].strip() == '']
    assert not empty, f'modules without a docstring: {empty}'


def test_the_check_sees_a_stale_table(tmp_path):
    tool = _tool()
    design = (ROOT / 'DESIGN.md').read_text(encoding='utf-8')
    stale = design.replace('| `ifir_ros/core/errors.py` |', '| `ifir_ros/core/mistakes.py` |')
    assert stale != design and stale != tool.replaced(stale, tool.table())
