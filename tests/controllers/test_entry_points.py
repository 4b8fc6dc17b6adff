"""The controller processes start under their new names and under the old ones scenarios use."""

import subprocess
import sys
from pathlib import Path

import pytest

import controllers

ROOT = Path(controllers.__file__).resolve().parent.parent


@pytest.mark.parametrize(("module", "prog"), [
    ("controllers.hovercraft", "controllers.hovercraft"),
    ("controllers.hovercraft_nmpc", "controllers.hovercraft"),  # the old name, a shim
    ("controllers.rov", "controllers.rov"),
    ("controllers.rov_docking", "controllers.rov"),  # the old name, a shim
    ("controllers.tricopter", "controllers.tricopter"),
    ("controllers.field_robot", "controllers.field_robot"),
])
def test_help(module: str, prog: str) -> None:
    out = subprocess.run([sys.executable, "-m", module, "--help"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith(f"usage: {prog} ") and "--link" in out.stdout


def test_shims_run_the_new_main() -> None:
    import controllers.hovercraft.__main__ as hovercraft
    import controllers.hovercraft_nmpc as hovercraft_nmpc
    import controllers.rov.__main__ as rov
    import controllers.rov_docking as rov_docking

    assert hovercraft_nmpc.main is hovercraft.main
    assert rov_docking.main is rov.main


def test_bad_argument_is_one_line_and_exit_2() -> None:
    out = subprocess.run([sys.executable, "-m", "controllers.hovercraft_nmpc", "--link",
                          "udp:127.0.0.1:1", "--binding", "fmus/hovercraft/binding.toml",
                          "--reference", "case9"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 2
    assert "unknown reference 'case9'" in out.stderr and "Traceback" not in out.stderr
