"""Every notebook in notebooks/ runs top to bottom on a fresh install (quick size) and is
committed without outputs.

One mechanism for all of them: each notebook is executed headless with nbclient and
``NGCRYO_NOTEBOOK_QUICK=1`` (tiny mesh, short end time); any cell error fails the test. The
case notebooks (``caseN.ipynb``, one per representative case of §5) are checked further on
what they produced: every webgui ``Draw`` cell rendered a widget (``anywidget`` installed,
not just the hint), and the summary printed by the last cell is that case's, with
0 <= d_max <= 1 and 0 <= phi <= 1 within the scenes' bounds tolerance.
"""

import json
import math
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
CASE_NOTEBOOKS = ("case1.ipynb", "case2.ipynb", "case3.ipynb", "case4.ipynb")
#: notebooks that fail for a reason outside the notebook; strict: a fix turns the test red
#: until the mark is removed
KNOWN_FAILURES: dict = {}
WIDGET = "application/vnd.jupyter.widget-view+json"
BOUNDS_TOL = 0.05  # Scene.bounds_tol of the cases: phi, d may leave [0, 1] by this much


def _params(paths, marks=None):
    return [pytest.param(p, id=p.name, marks=(marks or {}).get(p.name, ())) for p in paths]


def test_there_are_notebooks():
    """The validation, parameter-study, own-sample and case notebooks exist (a glob that
    finds nothing must not pass silently)."""
    names = {p.name for p in NOTEBOOKS}
    assert {"validation.ipynb", "parameter_study.ipynb", "own_sample.ipynb",
            *CASE_NOTEBOOKS} <= names


@pytest.mark.parametrize("path", _params(NOTEBOOKS))
def test_notebook_committed_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    assert all(not c.get("outputs") and c.get("execution_count") is None
               for c in nb.cells if c.cell_type == "code")


def _stdout(cell) -> str:
    return "".join(o.get("text", "") for o in cell.get("outputs", [])
                   if o.get("output_type") == "stream" and o.get("name") == "stdout")


def _check_case_notebook(nb, name: str) -> None:
    code = [c for c in nb.cells if c.cell_type == "code"]
    draws = [c for c in code if "Draw(" in c.source]
    assert len(draws) >= 4, "webgui cells for T, phi, d and a stress component"
    for cell in draws:
        assert any(WIDGET in o.get("data", {}) for o in cell.get("outputs", [])), (
            f"no webgui widget from {cell.source!r} (is anywidget installed?)")
    summary = json.loads(_stdout(code[-1]))  # the last cell prints the summary as JSON
    assert summary["case"] == name
    assert summary["time"] > 0 and summary["steps"] >= 1
    for key in ("d_max", "phi_min", "phi_max", "T_min", "T_max"):
        assert summary[key] is not None and math.isfinite(summary[key]), key  # None: NaN
    assert 0.0 <= summary["d_max"] <= 1.0 + BOUNDS_TOL
    assert -BOUNDS_TOL <= summary["phi_min"] <= summary["phi_max"] <= 1.0 + BOUNDS_TOL


@pytest.mark.parametrize("path", _params(NOTEBOOKS, KNOWN_FAILURES))
def test_notebook_runs(path, monkeypatch):
    """Executed headless at the quick size; any cell error fails the test (nbclient raises
    CellExecutionError); the case notebooks' outputs are checked as described above."""
    monkeypatch.setenv("NGCRYO_NOTEBOOK_QUICK", "1")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
              if o.get("output_type") == "error"]
    assert not errors, errors
    if path.name in CASE_NOTEBOOKS:
        _check_case_notebook(nb, path.stem)
