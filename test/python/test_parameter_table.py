"""The README's configuration table and bounds table are the core's table of scalar
parameters (list_parameters), with no difference."""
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
