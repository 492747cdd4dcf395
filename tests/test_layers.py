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
