"""The onboard packages import, and compute the trajectory, with numpy, torch and mujoco unimportable."""

from __future__ import annotations

import subprocess
import sys

BLOCKER = r'''
import importlib.abc, sys
HEAVY = {"numpy", "torch", "mujoco", "botorch", "gpytorch", "scipy", "matplotlib", "trimesh"}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in HEAVY:
            raise ImportError(f"{name} is blocked: onboard code must not import it")
        return None
sys.meta_path.insert(0, Block())
import pkgutil, importlib
for pkg_name in ("shared", "firmware_py"):
    pkg = importlib.import_module(pkg_name)
    for info in pkgutil.walk_packages(pkg.__path__, pkg_name + "."):
        importlib.import_module(info.name)
from shared.buehler import clock_for
from shared.schema import nominal_gait
targets = clock_for(nominal_gait()).targets(0.5)
assert len(targets) == 6
from shared.cli import build_parser
from firmware_py.cli import COMMANDS
build_parser("rhex-robot", "", COMMANDS)
print("OK", sorted(m for m in sys.modules if m.split(".")[0] in HEAVY))
'''


def test_onboard_packages_import_without_heavy_libraries():
    result = subprocess.run([sys.executable, "-c", BLOCKER], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "OK []"
