"""The documentation site (mkdocs.yml, docs/, the API reference) builds without a warning."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_mkdocs_build_strict(tmp_path):
    pytest.importorskip("mkdocs")
    out = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d",
                          str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "site" / "api" / "index.html").exists()


def test_results_page_is_rendered_from_the_records():
    """benchmarks/RESULTS.md's tables are what `python -m benchmarks report` renders from
    the JSON records in benchmarks/results/ (no table typed or edited by hand)."""
    out = subprocess.run([sys.executable, "-m", "benchmarks", "report", "--check"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_results_section_is_rendered_from_a_record():
    """Every `## ` section of benchmarks/RESULTS.md holds a `<!-- results:NAME -->` marker:
    no section is written by hand."""
    text = (ROOT / "benchmarks" / "RESULTS.md").read_text()
    sections = re.split(r"(?m)^(?=## )", text)[1:]
    assert sections
    bare = [part.splitlines()[0] for part in sections if "<!-- results:" not in part]
    assert not bare, f"sections of RESULTS.md without a results marker: {bare}"
