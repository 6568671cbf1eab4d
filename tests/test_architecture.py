"""Who may import whom.

- The shared layer (``octo_common``) imports none of the three programs' packages.
- The plant simulator (``sim_bridge``) imports nothing of the flight controller; the
  in-process runners (``sim_bridge/offline.py``, ``sim_bridge/batch/runner.py``) and
  ``octo-sim offline`` fly the pure core (``autopilot.control``,
  ``autopilot.estimation``), and nothing else of ``autopilot``.
- The ground tools (``gcs_tools``) import only the shared layer.
- The simulator process does not even load the autopilot.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROGRAMS = ("autopilot", "sim_bridge", "gcs_tools", "octo_common")
#: sim_bridge modules (paths in sim_bridge/) that fly the flight controller's pure core
#: in process
CORE_USERS = {"offline.py", "offline_estimation.py", "cli.py", "sitl.py",
              "campaign/engine.py",     # a campaign's flights
              "batch/runner.py",        # many flights at once on the batched core
              "coverage.py"}            # octo-sim coverage: the hover LP and its flights
#: the flight controller's pure core: the control law and the estimator
PURE_CORE = ("autopilot.control", "autopilot.estimation")


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-level imports included)."""
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def package_files(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def program_of(module: str) -> str | None:
    top = module.split(".")[0]
    return top if top in PROGRAMS else None


@pytest.mark.parametrize("path", package_files("octo_common"), ids=lambda p: p.name)
def test_the_shared_layer_imports_no_program(path):
    wrong = {m for m in imported_modules(path) if program_of(m) not in (None, "octo_common")}
    assert not wrong, f"{path.name} imports {sorted(wrong)}"


@pytest.mark.parametrize("path", package_files("sim_bridge"), ids=lambda p: p.name)
def test_the_simulator_imports_nothing_of_the_flight_controller(path):
    for module in imported_modules(path):
        if program_of(module) == "autopilot":
            where = path.relative_to(ROOT / "sim_bridge").as_posix()
            assert where in CORE_USERS and module.startswith(PURE_CORE), \
                f"{where} imports {module}"
        assert program_of(module) != "gcs_tools", f"{path.name} imports {module}"


@pytest.mark.parametrize("path", package_files("gcs_tools"), ids=lambda p: p.name)
def test_the_ground_tools_import_only_the_shared_layer(path):
    wrong = {m for m in imported_modules(path)
             if program_of(m) not in (None, "octo_common", "gcs_tools")}
    assert not wrong, f"{path.name} imports {sorted(wrong)}"


def test_the_simulator_process_does_not_load_the_autopilot():
    code = ("import sys, sim_bridge.simulator, sim_bridge.cli, sim_bridge.relay; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'autopilot'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout
