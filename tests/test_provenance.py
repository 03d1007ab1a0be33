"""summary.json records every input that decided a run (its ``provenance``).

Truth: the inputs themselves. A run made with ``--set G_c=1.0`` and a mesh size records
those options, the resolved material (G_c = 1.0, the table's l), the scene's solver
settings and the versions of ngcryo and NGSolve, so the run can be reproduced from its
summary alone.
"""

import json
import subprocess
import sys

import ngsolve

import ngcryo


def test_summary_records_options_material_settings_and_versions(tmp_path):
    out = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "ngcryo", "run", "case1", "--mesh-size", "4",
                    "--end-time", "0.05", "--set", "G_c=1.0", "--no-quarter", "--out", str(out),
                    "--no-progress"], check=True, capture_output=True, text=True)
    prov = json.loads((out / "summary.json").read_text())["provenance"]
    assert prov["schema"] == 1
    assert prov["options"]["case"] == "case1" and prov["options"]["mesh_size"] == 4
    assert prov["options"]["set"] == {"G_c": 1.0} and prov["options"]["quarter"] is False
    scene = prov["scene"]
    assert scene["material"]["damage"]["G_c"] == 1.0
    assert scene["material"]["damage"]["l"] == ngcryo.representative_cases().damage.l
    assert scene["history_energy"] == "pressure" and scene["elements"] == 16
    assert scene["end_time"] == 0.05 and "newton" in scene and "time_step" in scene
    assert prov["versions"]["ngcryo"] == ngcryo.__version__
    assert prov["versions"]["ngsolve"] == ngsolve.__version__
    assert prov["git_commit"] is None or len(prov["git_commit"]) == 40
