"""The reference tables come from the schemas the code validates with, and every CLI option is
declared there: committed tables = generated ones, each option in --help with its default."""

import argparse
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

from common.schema import MISSING

ROOT = Path(__file__).resolve().parents[1]
CLIS = ["dem.cli", "homogenisation.cli", "micropolar_fem.__main__", "comparison.cli",
        "workflows.cli", "calibration.cli"]
SCHEMAS = {  # page -> the schemas whose tables it must carry
    "docs/dem.md": ["dem.cli:SCHEMA", "dem.config:SCHEMA"],
    "docs/homogenisation.md": ["homogenisation.cli:SCHEMA"],
    "docs/micropolar_fem.md": ["micropolar_fem.__main__:SCHEMA", "micropolar_fem.config:SCHEMA"],
    "docs/comparison.md": ["comparison.cli:SCHEMA"],
    "docs/workflows.md": ["workflows.cli:SCHEMA"],
    "docs/calibration.md": ["calibration.cli:SCHEMA", "calibration.api:SCHEMA"],
}


def test_committed_tables_equal_the_generated_ones():
    res = subprocess.run([sys.executable, "-m", "tools.gen_docs", "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr


@pytest.mark.parametrize("page", sorted(SCHEMAS))
def test_each_page_carries_its_tables(page):
    sys.path.insert(0, str(ROOT))
    try:
        from tools.gen_docs import blocks
    finally:
        sys.path.remove(str(ROOT))
    assert set(blocks((ROOT / page).read_text(encoding="utf-8"))) == set(SCHEMAS[page])


def _commands(parser):
    """(name, parser) of every subcommand."""
    for act in parser._actions:
        if isinstance(act, argparse._SubParsersAction):
            yield from act.choices.items()


@pytest.mark.parametrize("module", CLIS)
def test_every_option_comes_from_the_schema_and_shows_its_default(module, capsys):
    mod = importlib.import_module(module)
    schema = mod.SCHEMA
    for cmd, sub in _commands(mod._parser()):
        declared = [a for a in sub._actions if not isinstance(a, argparse._HelpAction)]
        for act in declared:
            key = f"{cmd}.{act.dest}"
            assert key in schema, f"{module} {cmd}: {act.dest} is not in the schema"
            p = schema[key]
            assert act.choices is None or tuple(act.choices) == tuple(p.choices)
        with pytest.raises(SystemExit):
            sub.parse_args(["--help"])
        text = " ".join(capsys.readouterr().out.split())
        for act in declared:
            p = schema[f"{cmd}.{act.dest}"]
            if act.option_strings:
                assert act.option_strings[-1] in text
            if act.choices is not None:
                assert "{" + ",".join(map(str, act.choices)) + "}" in text or all(
                    str(c) in text for c in act.choices)
            if p.flag and p.default not in (None, MISSING, [], {}) and not isinstance(p.default, bool):
                assert f"(default: {p.default})" in text, (module, cmd, act.dest)


@pytest.mark.parametrize("module", CLIS)
def test_clis_describe_themselves_alike(module, capsys):
    mod = importlib.import_module(module)
    with pytest.raises(SystemExit):
        mod._parser().parse_args(["--help"])
    out = capsys.readouterr().out
    assert "examples:" in out and "exit status: 0 done, 2 invalid input" in out
    page = out.split("reference: ")[1].split()[0]
    assert (ROOT / page).is_file()


def test_a_value_outside_choices_is_the_one_line_config_error(capsys):
    from comparison.cli import main

    assert main(["run", "a.h5", "b", "--couple-stress", "Q"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: invalid config: --couple-stress = 'Q'; allowed: one of 'Mbar', 'M'"


def test_dem_plot_fields_are_the_plot_modules():
    from dem import plot
    from dem.cli import PLOT_FIELDS

    assert PLOT_FIELDS == plot.FIELDS + ("curves", "sizes")
