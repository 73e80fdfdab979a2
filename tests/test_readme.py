"""The README's newcomer commands and CI agree; the CLI lists the architecture doc's commands."""

from pathlib import Path

from flowmot.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def readme_commands() -> list[str]:
    text = (ROOT / "README.md").read_text()
    block = text.split("```bash", 1)[1].split("```", 1)[0]
    return [line.split("#", 1)[0].strip() for line in block.strip().splitlines()]


def test_readme_opens_with_demo_and_test_commands():
    demo, tests = readme_commands()[:2]
    assert demo.endswith("flowmot demo")
    assert tests.endswith("python -m pytest")


def test_ci_runs_exactly_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert readme_commands()[1] in [line.strip() for line in ci]


def test_cli_lists_every_design_subcommand(capsys):
    parser = build_parser()
    help_text = parser.format_help()
    for name in ["simulate", "train-flow", "eval-flow", "track", "evaluate", "sweep", "demo"]:
        assert name in help_text
