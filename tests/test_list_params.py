"""``ngcryo list --params``: the parameter table agrees with the validation it describes.

Truth: the validators of ``ngcryo.parameters`` themselves. Every listed range refuses a
value just outside it and accepts the listed value; every field of the four groups is
listed once, with the unit its docstring gives.
"""

import dataclasses
import subprocess
import sys

import pytest

import ngcryo as nc
from ngcryo.parameters import parameter_table

ROWS = parameter_table()


def test_every_parameter_is_listed_once_with_a_unit():
    m = nc.representative_cases()
    names = [f.name for g in (m.thermal, m.freezing, m.elastic, m.damage)
             for f in dataclasses.fields(g)]
    assert sorted(r["name"] for r in ROWS) == sorted(names)
    units = {r["name"]: r["unit"] for r in ROWS}
    assert units["G_c"].startswith("N/m") and units["l"] == "m" and units["mu"] == "Pa"
    assert units["alpha_ice"] == "1/K" and units["C_v"] == "J/(m^3 K)"


@pytest.mark.parametrize("row", ROWS, ids=[r["name"] for r in ROWS])
def test_listed_range_is_the_validated_range(row):
    name, allowed, value = row["name"], row["allowed"], row["value"]
    nc.representative_cases(**{name: value})  # the listed value is accepted
    if allowed == "> 0":
        bad = [0.0, -1.0]
    elif allowed == ">= 0":
        bad = [-1e-12]
    elif allowed.startswith("["):
        lo, hi = (float(v) for v in allowed[1:-1].split(","))
        bad = [lo - 1e-9 * max(1.0, abs(lo)), hi + 1e-9 * max(1.0, abs(hi))]
    else:  # choices
        bad = ["not-" + value]
        for choice in allowed.split(" | "):
            nc.representative_cases(**{name: choice})
    for v in bad:
        with pytest.raises(ValueError, match=name):
            nc.representative_cases(**{name: v})


def test_cli_prints_the_table():
    out = subprocess.run([sys.executable, "-m", "ngcryo", "list", "--params"],
                         capture_output=True, text=True, check=True).stdout
    lines = out.splitlines()
    assert len(lines) == len(ROWS) + 1
    assert any(line.split()[:2] == ["G_c", "N/m"] for line in lines)
