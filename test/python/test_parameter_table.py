"""The README's configuration table and bounds table, and the Python side's defaults, are
the core's table of scalar parameters (list_parameters), with no difference."""
import re
import subprocess

from conftest import REPO


def core_table():
    from uwb_novelty_ekf.evaluation import core_parameters, find_tool

    markdown = subprocess.check_output([find_tool("list_parameters"), "--format", "markdown"], text=True)
    return core_parameters(), markdown


def readme():
    with open(REPO + "/README.md") as f:
        return f.read()


def test_readme_defaults_equal_the_cores():
    table, _ = core_table()
    rows = {}
    for line in readme().splitlines():
        m = re.match(r"\| `([a-z_]+)` \| `([^`]*)`", line)
        if m and m.group(1) in table:
            rows.setdefault(m.group(1), m.group(2))
    missing = sorted(set(table) - set(rows))
    assert not missing, "keys of the core missing from the README's configuration table: %s" % missing
    for key, text in rows.items():
        assert float(text) == table[key]["default"], "%s: README %s, core %s" % (key, text, table[key]["default"])


def test_readme_bounds_table_is_the_tools_output():
    _, markdown = core_table()
    assert markdown in readme(), "README's bounds table differs from list_parameters --format markdown:\n" + markdown


def test_python_defaults_come_from_the_core():
    import inspect

    from uwb_novelty_ekf import calibration

    table, _ = core_table()
    assert table["score_smoothing"]["default"] == 1.0
    # No default of a scalar parameter is written into the Python package.
    src = inspect.getsource(calibration)
    assert "DEFAULT_SCORE_SMOOTHING" not in src
