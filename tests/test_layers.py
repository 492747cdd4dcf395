"""Each layer imports only the layers below it: the control maths never reaches up into the envs or
the applications (checked in a fresh interpreter, so other tests' imports cannot hide a violation)."""

from __future__ import annotations

import subprocess
import sys

PROBE = """
import importlib, pkgutil, sys
import herdsim.controllers as pkg
for info in pkgutil.iter_modules(pkg.__path__):
    importlib.import_module(f"herdsim.controllers.{info.name}")
print(sorted(m for m in sys.modules if m.startswith(("herdsim.envs", "herdsim.scripts"))))
"""


def test_controllers_import_nothing_from_envs_or_scripts():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", f"herdsim.controllers imported {out.strip()}"


# What each sub-package of herdsim.envs may import from herdsim (read from the source, so lazy imports count).
ALLOWED = {
    "physics": ("herdsim.controllers", "herdsim.assets", "herdsim.envs.io", "herdsim.envs.physics"),
    "benchmark": ("herdsim.controllers", "herdsim.envs.io", "herdsim.envs.benchmark"),
    "render": ("herdsim.controllers", "herdsim.envs.io", "herdsim.envs.render"),
}


def _herdsim_imports(path) -> set[str]:
    import ast

    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module == "herdsim":  # from herdsim import assets
            names.update(f"herdsim.{a.name}" for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("herdsim"):
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.startswith("herdsim"))
    return names


def test_env_sub_packages_import_only_their_layer_and_below():
    from pathlib import Path

    import herdsim.envs

    root = Path(herdsim.envs.__file__).parent
    bad = {}
    for package, allowed in ALLOWED.items():
        for path in sorted((root / package).glob("*.py")):
            reach = sorted(m for m in _herdsim_imports(path) if not m.startswith(allowed))
            if reach:
                bad[f"{package}/{path.name}"] = reach
    assert not bad, f"a lower layer imports a higher one: {bad}"
