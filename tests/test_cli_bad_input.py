"""Bad input through the command line and the run API.

Each bad input yields exit status 2 and one line ``ngcryo: error: ...`` naming the
parameter, its value and what is allowed -- before any finite-element space or form is
built, and without touching an existing output folder, even with ``--overwrite``
(``run_case(..., overwrite=True)``): the earlier run's files stay byte for byte.

The four inputs the issue names for the CLI run in a real ``python -m ngcryo`` process; the
other CLI inputs call ``ngcryo.cli.main`` in-process with FE assembly forbidden. Inputs
that only exist in the Python API (a Scene's output times and boundary names, meshes,
Gmsh files) raise the ``ValueError`` that the CLI maps to exit status 2.
"""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys

import pytest
from netgen.meshing import Mesh as NetgenMesh

import ngcryo as nc
from ngcryo import cli
from ngcryo.case_runner import make_case, run_case
from ngcryo.geometry import read_gmsh

EARLIER_RUN = {"summary.json": '{"status": "complete"}\n', "profiles.csv": "t,x,T\n0,0,273\n",
               "vtk/fields.pvd": "<VTKFile/>\n", "notes.txt": "mine\n"}


@pytest.fixture
def earlier_run(tmp_path):
    """An output folder holding an earlier run; returns (folder, snapshot function)."""
    out = tmp_path / "run"
    for name, text in EARLIER_RUN.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_text(text)

    def snapshot():
        return {str(p.relative_to(out)): (p.read_bytes(), p.stat().st_mtime_ns)
                for p in sorted(out.rglob("*")) if p.is_file()}

    return out, snapshot


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, f"expected one line on stderr, got: {stderr!r}"
    assert lines[0].startswith("ngcryo: error: ") and "Traceback" not in stderr
    return lines[0]


# -- bad --set values, in a real process -----------------------------------------------------
SUBPROCESS_CASES = [
    ("wrong type", ["--set", "G_c=abc"], [r"DamageParameters\.G_c = 'abc'", r"real number"]),
    ("unknown parameter", ["--set", "foo=1"],
     [r"unknown material parameter 'foo'", r"valid: \[.*'G_c'.*\]"]),
    ("misspelt parameter", ["--set", "G_C=1"],
     [r"unknown material parameter 'G_C' \(did you mean 'G_c'\?\)"]),
    ("negative constant", ["--set", "G_c=-1"], [r"DamageParameters\.G_c = -1\.0", r"> 0"]),
    ("zero constant", ["--set", "K_R=0"], [r"ThermalParameters\.K_R = 0\.0", r"> 0"]),
]


@pytest.mark.parametrize("args, patterns", [c[1:] for c in SUBPROCESS_CASES],
                         ids=[c[0] for c in SUBPROCESS_CASES])
def test_cli_refuses_bad_parameter(earlier_run, args, patterns):
    """``ngcryo run case1 --set ...`` with a bad value: exit 2, one line naming parameter,
    value and what is allowed; the earlier run in --out is left as it was (--overwrite
    given, so only the early refusal protects it)."""
    out, snapshot = earlier_run
    before = snapshot()
    proc = subprocess.run([sys.executable, "-m", "ngcryo", "run", "case1", "--out", str(out),
                           "--overwrite", "--no-progress", "--mesh-size", "4",
                           "--end-time", "0.01", *args],
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    line = _one_error_line(proc.stderr)
    for pattern in patterns:
        assert re.search(pattern, line), f"{pattern!r} not in {line!r}"
    assert proc.stdout == ""
    assert snapshot() == before


# -- more CLI input, in-process ------------------------------------------------------------
INPROCESS_CASES = [
    ("mesh size not whole", ["--mesh-size", "2.5"], [r"--mesh-size 2\.5", r"whole number"]),
    ("mesh size inf", ["--mesh-size", "inf"], [r"--mesh-size inf"]),
    ("mesh size nan", ["--mesh-size", "nan"], [r"--mesh-size nan"]),
    ("mesh size 0", ["--mesh-size", "0"], [r"--mesh-size 0\.0", r">= 1"]),
    ("maxh negative", ["--mesh-size", "-0.001"], [r"--mesh-size -0\.001", r"maxh"], "case3"),
    ("dt negative", ["--dt", "-1"], [r"Scene\.dt = -1\.0", r"> 0"]),
    ("dt nan", ["--dt", "nan"], [r"Scene\.dt = nan"]),
    ("dt tiny", ["--dt", "1e-300"], [r"Scene\.dt = 1e-300", r"steps"]),
    ("end time 0", ["--end-time", "0"], [r"Scene\.end_time = 0\.0"]),
    ("end time inf", ["--end-time", "inf"], [r"Scene\.end_time = inf", r"finite"]),
    ("set without value", ["--set", "G_c"], [r"--set 'G_c'", r"PARAM=VALUE"]),
    ("set twice", ["--set", "G_c=1", "--set", "G_c=2"], [r"--set G_c", r"more than once"]),
    ("set nan", ["--set", "M=nan"], [r"FreezingParameters\.M = nan", r"finite"]),
    ("set huge", ["--set", "G_c=1e400"], [r"DamageParameters\.G_c = inf", r"finite"]),
    ("set out of range", ["--set", "eps0=0.7"], [r"ElasticParameters\.eps0 = 0\.7",
                                                   r"\[-0\.5, 0\.5\]"]),
    ("set model name", ["--set", "model=mooney"], [r"ElasticParameters\.model = 'mooney'",
                                                    r"'neo-hookean', 'linear'"]),
    ("substep negative", ["--substep", "-1"], [r"substep = -1\.0", r"\(0, dt = 0\.01\]"]),
    ("substep beyond dt", ["--substep", "0.02"], [r"substep = 0\.02", r"dt = 0\.01"]),
    ("substep nan", ["--substep", "nan"], [r"substep = nan"]),
    ("damage increment 0", ["--damage-increment", "0"], [r"damage_increment = 0\.0",
                                                          r"\(0, 1\]"]),
    ("damage increment inf", ["--damage-increment", "inf"], [r"damage_increment = inf"]),
    ("front increment 0", ["--front-increment", "0"], [r"front_increment = 0\.0",
                                                        r"\(0, 1\]"]),
    ("front increment 1.5", ["--front-increment", "1.5"], [r"front_increment = 1\.5"]),
    ("checkpoint every 0", ["--checkpoint-every", "0"], [r"--checkpoint-every 0", r">= 1"]),
    ("checkpoint wall < 0", ["--checkpoint-wall", "-1"], [r"--checkpoint-wall -1\.0"]),
]


@pytest.mark.parametrize("case", INPROCESS_CASES, ids=[c[0] for c in INPROCESS_CASES])
def test_cli_refuses_bad_option(case, earlier_run, no_assembly, capsys):
    """Exit 2 and one line naming the option or parameter, with FE assembly forbidden and
    the earlier run untouched."""
    _, args, patterns, *name = case
    out, snapshot = earlier_run
    before = snapshot()
    argv = ["run", name[0] if name else "case1", "--out", str(out), "--overwrite",
            "--no-progress", "--end-time", "0.01", *args]
    if "--mesh-size" not in args:
        argv += ["--mesh-size", "4"]
    status = cli.main(argv)
    captured = capsys.readouterr()
    assert status == 2, captured.err
    line = _one_error_line(captured.err)
    for pattern in patterns:
        assert re.search(pattern, line), f"{pattern!r} not in {line!r}"
    assert snapshot() == before


# -- Python API: scenes and meshes ---------------------------------------------------------
def _case1_with(**changes):
    case = make_case("case1", mesh_size=4, end_time=0.2)
    case.scene = dataclasses.replace(case.scene, **changes)
    return case


def _empty_mesh():
    from ngsolve import Mesh

    return Mesh(NetgenMesh(dim=2))


MSH_HEAD = "$MeshFormat\n2.2 0 8\n$EndMeshFormat\n"
MSH_NAMES = '$PhysicalNames\n2\n1 1 "boundary"\n2 2 "tissue"\n$EndPhysicalNames\n'
MSH_NODES = "$Nodes\n4\n1 0 0 0\n2 0.01 0 0\n3 0.01 0.01 0\n4 0 0.01 0\n$EndNodes\n"


def _msh_elements(second_triangle="1 3 4"):
    """Four boundary lines (physical 1) and two triangles (physical 2) of the square."""
    return ("$Elements\n6\n1 1 2 1 1 1 2\n2 1 2 1 2 2 3\n3 1 2 1 3 3 4\n4 1 2 1 4 4 1\n"
            f"5 2 2 2 1 1 2 3\n6 2 2 2 1 {second_triangle}\n$EndElements\n")


def _scene_on(mesh):
    return nc.Scene(mesh=mesh, material=nc.representative_cases(), physics=["thermal"],
                    end_time=0.2, dt=0.1, temperature={"boundary": 250.0})


API_CASES = [
    ("output time beyond end", lambda: _case1_with(output_times=(0.0, 0.1, 5.0)),
     [r"Scene\.output_times contains 5\.0", r"end_time = 0\.2"]),
    ("boundary name the mesh lacks", lambda: _case1_with(temperature={"outer": 193.0}),
     [r"Scene\.temperature\['outer'\]", r"matches no boundary",
      r"\['bottom', 'left', 'right', 'top'\]"]),
    ("boundary regex invalid", lambda: _case1_with(temperature={"left|(": 193.0}),
     [r"Scene\.temperature\['left\|\('\]", r"not a valid regex"]),
    ("boundary temperature below 0 K", lambda: _case1_with(
        temperature={"left|right|top|bottom": lambda t: 193.0 - 1000.0 * t - 200.0}),
     [r"Scene\.temperature\['left\|right\|top\|bottom'\]", r"-7\.0", r"> 0"]),
    ("empty mesh", lambda: _case1_with(mesh=_empty_mesh()), [r"Scene\.mesh has no elements"]),
]


@pytest.mark.parametrize("build, patterns", [c[1:] for c in API_CASES],
                         ids=[c[0] for c in API_CASES])
def test_run_case_refuses_bad_scene_before_touching_the_folder(build, patterns, earlier_run,
                                                               no_assembly):
    """``run_case(case, out, overwrite=True)`` with a bad scene: ValueError naming the entry,
    raised before any assembly and before the earlier run in ``out`` is cleared."""
    out, snapshot = earlier_run
    before = snapshot()
    case = build()
    with pytest.raises(ValueError) as info:
        run_case(case, out, overwrite=True, progress=False)
    message = str(info.value)
    assert "\n" not in message
    for pattern in patterns:
        assert re.search(pattern, message), f"{pattern!r} not in {message!r}"
    assert snapshot() == before


def test_gmsh_file_without_physical_names(tmp_path):
    """A .msh 2.2 file whose physical groups have no $PhysicalNames: ValueError naming the
    file and what is missing (boundary conditions need names)."""
    path = tmp_path / "unnamed.msh"
    path.write_text(MSH_HEAD + MSH_NODES + _msh_elements())
    with pytest.raises(ValueError, match=r"unnamed\.msh.*no name \(\$PhysicalNames\)"):
        read_gmsh(path)
    named = tmp_path / "named.msh"  # the same file with the names reads and validates
    named.write_text(MSH_HEAD + MSH_NAMES + MSH_NODES + _msh_elements())
    _scene_on(read_gmsh(named)).validate()


def test_inverted_and_empty_gmsh_mesh(tmp_path, no_assembly):
    """A mesh with one triangle oriented against the other (node order 1 4 3) is refused
    by Scene.validate naming the element; a .msh file without nodes by read_gmsh."""
    path = tmp_path / "inverted.msh"
    path.write_text(MSH_HEAD + MSH_NAMES + MSH_NODES + _msh_elements("1 4 3"))
    mesh = read_gmsh(path)
    with pytest.raises(ValueError, match=r"Scene\.mesh has 1 inverted element\(s\) of 2.*"
                                         r"element 1"):
        nc.Simulation(_scene_on(mesh))
    empty = tmp_path / "empty.msh"
    empty.write_text(MSH_HEAD + "$Nodes\n0\n$EndNodes\n$Elements\n0\n$EndElements\n")
    with pytest.raises(ValueError, match=r"empty\.msh.*empty"):
        read_gmsh(empty)


def test_all_reversed_mesh_is_accepted(tmp_path):
    """Both triangles clockwise (consistently reversed): accepted -- NGSolve integrates with
    |det J| (measured: a coupled 4 x 4 run on a fully reversed mesh equals the
    counter-clockwise one to round-off)."""
    path = tmp_path / "reversed.msh"
    text = _msh_elements().replace("5 2 2 2 1 1 2 3", "5 2 2 2 1 1 3 2").replace(
        "6 2 2 2 1 1 3 4", "6 2 2 2 1 1 4 3")
    path.write_text(MSH_HEAD + MSH_NAMES + MSH_NODES + text)
    _scene_on(read_gmsh(path)).validate()
