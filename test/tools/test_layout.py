"""The layout of README.md ("Layout") holds: every import of the three packages runs down the
folder table, so the packages layer mt_robot <- mt_gait <- mt_sim_bridge without cycles.

Every import counts, also those inside functions (a lazy import is still a dependency);
tables of module names (the CLI's commands, the stack's nodes) are strings, not imports.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ("mt_robot", "mt_gait", "mt_sim_bridge")


def layout_folders() -> tuple[str, ...]:
    """The package folders of README.md's layout table, in its order (bottom layer first):
    one may import only from itself and the folders before it."""
    readme = (REPO / "README.md").read_text()
    table = readme[readme.index("### Layout"):]
    table = table[:table.index("\n\n", table.index("| folder |"))]
    cells = (line.split("|")[1].strip().strip("`").rstrip("/") for line in table.splitlines()
             if line.startswith("| `"))
    return tuple(cell.replace("/", ".") for cell in cells if cell.split("/")[0] in PACKAGES)


FOLDERS = layout_folders()


def folder_of(module: str) -> str | None:
    """The layout folder ``module`` belongs to (the longest matching prefix); None for a
    package's own ``__init__`` (``mt_robot``), which only documents."""
    matches = [f for f in FOLDERS if module == f or module.startswith(f + ".")]
    return max(matches, key=len) if matches else None


def module_name(path: Path) -> str:
    parts = path.relative_to(REPO).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(tree: ast.AST) -> set[str]:
    """The package modules a module's source imports, wherever the import stands."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            # `from mt_robot.can import driver` imports the module mt_robot.can.driver
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in found if name.split(".")[0] in PACKAGES}


def source_modules():
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            yield module_name(path), ast.parse(path.read_text(), str(path))


def test_the_readme_table_lists_every_package_folder_once():
    assert len(set(FOLDERS)) == len(FOLDERS) and len(FOLDERS) >= 12, FOLDERS
    for folder in FOLDERS:
        assert (REPO / folder.replace(".", "/") / "__init__.py").is_file(), folder


def test_every_module_lives_in_a_folder_of_the_layout():
    homeless = [name for name, _ in source_modules()
                if folder_of(name) is None and name not in PACKAGES]
    assert homeless == []


@pytest.mark.parametrize("name,tree", list(source_modules()), ids=lambda v: v
                         if isinstance(v, str) else "")
def test_imports_run_down_the_layout(name, tree):
    here = FOLDERS.index(folder_of(name)) if folder_of(name) else len(FOLDERS)
    upward = sorted(
        target for target in imported_modules(tree)
        if folder_of(target) is not None and FOLDERS.index(folder_of(target)) > here)
    assert upward == [], (f"{name} ({folder_of(name)}) imports from a folder listed after "
                          "its own in README's layout table (a higher layer)")


def test_the_check_sees_an_upward_import():
    """The check itself: an import from a higher folder, also inside a function, is found."""
    tree = ast.parse("def f():\n    from mt_gait.gait import GaitParams\n")
    assert "mt_gait.gait" in imported_modules(tree)
    assert FOLDERS.index(folder_of("mt_gait.gait")) > FOLDERS.index(
        folder_of("mt_robot.tools.bringup"))
