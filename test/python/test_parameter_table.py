"""doc/configuration.md's tables of the numeric keys are the core's tables (list_parameters: the
pipeline's scalar parameters, and with --node the nodelet's numeric options), with no
difference, and no other table of the README or doc/ lists a numeric key."""
import re
import subprocess

from conftest import REPO


def core_table():
    from uwb_novelty_ekf.evaluation import core_parameters, find_tool

    markdown = subprocess.check_output([find_tool("list_parameters"), "--format", "markdown"], text=True)
    return core_parameters(), markdown


def readme():
    """The user documentation: the README and every page of doc/ (the tables live in
    doc/configuration.md; a copy anywhere else is what the tests below refuse)."""
    import glob

    text = ""
    for path in [REPO + "/README.md"] + sorted(glob.glob(REPO + "/doc/*.md")):
        with open(path) as f:
            text += f.read() + "\n"
    return text


def test_readme_parameter_table_is_the_tools_output():
    table, markdown = core_table()
    assert markdown in readme(), "doc/configuration.md's parameter table differs from list_parameters --format markdown:\n" + markdown
    # The tool's table is complete: one row per key of the core, with its default.
    rows = dict(re.findall(r"^\| `([a-z_]+)` \| ([^ |]+) \|", markdown, re.M))
    assert sorted(rows) == sorted(table)
    for key, text in rows.items():
        assert float(text) == table[key]["default"], key


def test_no_second_table_of_the_numeric_keys():
    table, markdown = core_table()
    rest = readme().replace(markdown, "")
    copies = sorted({m for m in re.findall(r"^\| `([a-z_]+)` \|", rest, re.M) if m in table})
    assert not copies, "the documentation lists numeric keys outside the generated table: %s" % copies


def test_yaml_output_carries_the_whole_table():
    table, _ = core_table()
    for key, row in table.items():
        assert set(row) == {"default", "min", "max", "unit", "level", "paper", "calibrated", "doc"}, key
        assert row["min"] <= row["default"] <= row["max"], key
        assert row["doc"], key
    assert table["variance_min"]["unit"] == "m^2" and table["variance_min"]["calibrated"] is True
    assert table["gate_threshold"]["paper"] == 0 and table["tag_height"]["paper"] is None


def node_table():
    import yaml
    from uwb_novelty_ekf.evaluation import find_tool

    tool = find_tool("list_parameters")
    table = yaml.safe_load(subprocess.check_output([tool, "--node"], text=True))
    markdown = subprocess.check_output([tool, "--node", "--format", "markdown"], text=True)
    return table, markdown


def test_readme_node_option_table_is_the_tools_output():
    table, markdown = node_table()
    text = readme()
    assert markdown in text, "doc/configuration.md's node option table differs from list_parameters --node:\n" + markdown
    rows = dict(re.findall(r"^\| `([a-z_]+)` \| ([^ |]+) \|", markdown, re.M))
    assert sorted(rows) == sorted(table) and "opencv_threads" in rows
    copies = sorted({m for m in re.findall(r"^\| `([a-z_]+)` \|", text.replace(markdown, ""), re.M) if m in table})
    assert not copies, "the documentation lists numeric node options outside the generated table: %s" % copies
    for key, row in table.items():
        assert row["min"] <= row["default"] <= row["max"], key
    assert table["trail_length"]["integer"] is True and table["odom_max_age"]["unit"] == "s"

