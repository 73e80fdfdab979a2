"""The README's newcomer commands and CI agree; the CLI's sub-commands are exactly the
README's and docs/architecture.md's, and the registries' names are exactly the docs'."""

import argparse
import re
from pathlib import Path

from flowmot.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("```bash", 1)[1].split("```", 1)[0]
    return [line.split("#", 1)[0].strip() for line in block.strip().splitlines()]


def parser_subcommands() -> set[str]:
    parser = build_parser()
    actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(actions) == 1
    return set(actions[0].choices)


def table_commands(path: Path) -> set[str]:
    """Sub-commands in the first cell of a markdown table row: ``| `flowmot NAME ...` |``."""
    return set(re.findall(r"^\| `flowmot ([a-z][a-z-]*)", path.read_text(), flags=re.M))


def test_readme_opens_with_demo_and_test_commands():
    demo, tests = readme_commands()[:2]
    assert demo.endswith("flowmot demo")
    assert tests.endswith("python -m pytest")


def test_ci_runs_exactly_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert readme_commands()[1] in [line.strip() for line in ci]


def test_cli_subcommands_are_exactly_the_documented_ones():
    commands = parser_subcommands()
    assert commands == set(COMMANDS)
    assert commands == table_commands(ROOT / "README.md")
    assert commands == table_commands(ROOT / "docs" / "architecture.md")


def _registry_table(name: str) -> set[str]:
    """Names in docs/architecture.md's table after the ``<!-- registry: NAME -->`` marker."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    table = text.split(f"<!-- registry: {name} -->", 1)[1].strip().split("\n\n", 1)[0]
    return set(re.findall(r"^\| `([^`]+)` \|", table, flags=re.M))


def test_registries_are_exactly_the_documented_ones():
    from flowmot.flow.estimators import ESTIMATORS
    from flowmot.track import TRACKERS

    assert _registry_table("trackers") == set(TRACKERS.names())
    assert _registry_table("flow estimators") == set(ESTIMATORS.names())
