"""The quality bar as tests: ruff (lint and format) on the package and tests, mypy on the package."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str) -> str:
    path = Path(sys.executable).with_name(name)
    found = str(path) if path.exists() else shutil.which(name)
    if found is None:
        pytest.skip(f"{name} is not installed (it is in the dev extra)")
    return found


@pytest.mark.parametrize("args", [["check"], ["format", "--check"]], ids=["lint", "format"])
def test_ruff(args: list[str]) -> None:
    proc = subprocess.run([_tool("ruff"), *args, "swarm_follow", "tests"], cwd=ROOT, capture_output=True,
                          text=True)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_mypy() -> None:
    proc = subprocess.run([_tool("mypy"), "swarm_follow"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_import_contracts() -> None:
    """import-linter (pyproject's [tool.importlinter]): the pure core imports no asyncio, socket, pymavlink,
    python-control, matplotlib, pandas or textual; the nodes import neither the GCS, the bench nor the design."""
    proc = subprocess.run([_tool("lint-imports")], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_no_import_cycles() -> None:
    """No module of swarm_follow imports, directly or through others, a module that imports it back (imports
    under ``if TYPE_CHECKING:`` are annotations, not imports, and are left out)."""
    import grimp

    graph = grimp.build_graph("swarm_follow", exclude_type_checking_imports=True)
    cycles = sorted(
        {
            tuple(sorted((module, imported)))
            for module in graph.modules
            for imported in graph.find_modules_directly_imported_by(module)
            if graph.chain_exists(importer=imported, imported=module)
        }
    )
    assert cycles == [], cycles


FILE_MODULES = {"os", "pathlib", "io", "shutil", "tempfile", "glob"}
FILE_METHODS = {"read_text", "read_bytes", "write_text", "write_bytes", "open", "stat", "unlink", "mkdir"}


def test_the_core_does_no_file_io() -> None:
    """Issue 13 item 1: swarm_follow.core imports no file-system module and calls no ``open`` or path I/O
    method; the shell reads files and hands the core their text (``cli.checks.read_key_file``,
    ``cli.checks.read_params_file``)."""
    import ast

    found = []
    for path in sorted((ROOT / "swarm_follow" / "core").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name.split(".")[0] for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module.split(".")[0]]
            elif isinstance(node, ast.Call):
                func = node.func
                if isinstance(func, ast.Name) and func.id == "open":
                    names = ["open()"]
                elif isinstance(func, ast.Attribute) and func.attr in FILE_METHODS:
                    names = [f".{func.attr}()"]
            found += [
                f"{path.relative_to(ROOT)}:{node.lineno}: {name}"
                for name in names
                if name in FILE_MODULES or name.endswith("()")
            ]
    assert found == [], found
