"""Where the package's shared files (config, launch, package.xml) are.

Three layouts are supported: a colcon install or any ament prefix (found through the ament
index), the source checkout this module was imported from (editable install, tests), and a
pip install that put the data files under ``sys.prefix/share``.
"""
from __future__ import annotations

import sys
from pathlib import Path

PACKAGE = "matter_transport"


def share_dir() -> Path:
    """Return the package's share directory (the one holding ``config/``)."""
    source_tree = Path(__file__).resolve().parents[2]
    if (source_tree / "package.xml").is_file() and (source_tree / "config").is_dir():
        return source_tree
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            return Path(get_package_share_directory(PACKAGE))
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    return Path(sys.prefix) / "share" / PACKAGE


def config_file(name: str) -> Path:
    """Return the path of ``config/<name>`` in the share directory."""
    return share_dir() / "config" / name
