"""MJCF data shipped with herdsim: the quadrotor robot file and the arena scene.

    asset_path("quad/quad.xml")      # one quadrotor (Menagerie-like: README, LICENSE, CHANGELOG beside it)
    asset_path("scene.xml")          # floor, lights, cameras; no drones (they are attached in code)
"""

from __future__ import annotations

from pathlib import Path

ASSETS_DIR = Path(__file__).resolve().parent
"""The folder holding the MJCF files."""


def asset_path(name: str) -> Path:
    """Absolute path of the asset ``name`` (relative to this folder), checked to exist.

    Raises:
        FileNotFoundError: naming the missing path and how to restore it.
    """
    path = ASSETS_DIR / name
    if not path.is_file():
        raise FileNotFoundError(
            f"herdsim asset {name!r} not found at {path}. The package data is incomplete: reinstall herdsim "
            f"(`pip install -e .` from the repository root) or restore the file from the repository's assets/ "
            f"folder (package data is declared in pyproject.toml [tool.setuptools.package-data])."
        )
    return path
