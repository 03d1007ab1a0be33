"""``ngcryo --version`` prints the one version: pyproject.toml's, as installed."""

import importlib.metadata
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_version_flag_prints_the_installed_and_pyproject_version():
    out = subprocess.run([sys.executable, "-m", "ngcryo", "--version"], capture_output=True,
                         text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    printed = out.stdout.strip()
    installed = importlib.metadata.version("ngcryo")
    with open(ROOT / "pyproject.toml", "rb") as f:
        declared = tomllib.load(f)["project"]["version"]
    assert printed == f"ngcryo {installed}"
    assert installed == declared


def test_package_version_is_the_installed_version():
    import ngcryo

    assert ngcryo.__version__ == importlib.metadata.version("ngcryo")
