"""docs/architecture.md states checkable facts; these tests check them against the code.

- the dependency table names exactly the dependencies ``pyproject.toml`` declares;
- every module, file or folder the document names in backticks exists, and every dotted
  name (``flowmot.pipeline.track_root``) resolves to a module or an attribute of one;
- the package rules list exactly the import-linter contracts of ``pyproject.toml``.
"""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
DOC = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
PACKAGES = ("flowmot", "lidar_sim", "envs")


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _table_after(marker: str) -> list[list[str]]:
    """The rows (cells stripped, header and rule dropped) of the table after ``marker``."""
    lines = DOC.split(marker, 1)[1].strip().splitlines()
    rows = []
    for line in lines:
        if not line.startswith("|"):
            break
        rows.append([cell.strip() for cell in line.strip("|").split("|")])
    return rows[2:]


def test_the_dependency_table_names_exactly_the_declared_dependencies():
    declared = {_normalise(re.split(r"[<>=!~\[; ]", spec, maxsplit=1)[0])
                for spec in PYPROJECT["project"]["dependencies"]}
    documented = {_normalise(row[0]) for row in _table_after("<!-- dependencies -->")}
    assert documented == declared


def _backticked() -> set[str]:
    return set(re.findall(r"`([^`\s]+)`", DOC))


def test_every_named_path_exists():
    paths = sorted(name.rstrip("/") for name in _backticked()
                   if name.split("/", 1)[0] in (*PACKAGES, "tests", "benchmarks", "examples",
                                                "notebooks", "docs")
                   and "/" in name and not any(c in name for c in "<>*{}"))
    missing = [name for name in paths if not (ROOT / name).exists()]
    assert paths, "the document names no paths: the pattern is wrong"
    assert missing == []


def _resolves(dotted: str) -> bool:
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_dotted_name_resolves():
    names = sorted(name.rstrip("()").split("(")[0] for name in _backticked()
                   if re.fullmatch(r"(flowmot|lidar_sim|envs)(\.\w+)+(\(.*\))?", name))
    assert names, "the document names no dotted names: the pattern is wrong"
    unresolved = [name for name in names if not _resolves(name)]
    assert unresolved == []


@pytest.mark.parametrize("contract", PYPROJECT["tool"]["importlinter"]["contracts"],
                         ids=lambda contract: contract["name"][:40])
def test_each_import_contract_is_listed_in_the_package_rules(contract):
    rules = DOC.split("## Package rules", 1)[1].split("\n## ", 1)[0]
    assert contract["name"] in " ".join(rules.split())
