"""Case I's reference max d and crack energy Gamma, converged in space and time, in one command.

    python -m benchmarks.case1_reference [--jobs 2] [--out DIR]

Runs Case I's graded quarters (``benchmarks.accuracy.probe``, variant "pressure, graded,
quarter", to t = 34.2 s) at the cases' front increment 0.2 on 96², 128² and 192², and on
64² at the front increments 0.2 and 0.1, in ``--jobs`` processes of one thread each (the
longest runs first, so that two processes finish together). Each run is stored as
``OUT/case1-reference/<run>.json``; a run already stored is reused, so a killed command
resumes (and its wall time is then that of the missing runs only).

The reference is the limit in space times the time correction:

* space: the Richardson limit of 96², 128², 192² at 0.2 (``ngcryo.convergence.richardson``
  with the cell sizes 1/n); its band is the spread of the limits for the observed order
  +- 0.5. Where the three levels show no order in (0.5, 4) the finest level is taken, with
  its last change as the band;
* time: the relative change from 0.2 to 0.1 on 64², extrapolated for an order between 0.5
  and 1 (the front increment's observed orders on Case I, docs/accuracy.md, "Time
  convergence"): the midpoint and half the spread;
* the time correction is measured on 64² while the space limit is that of finer meshes:
  where ``OUT/case1-diagnosis`` holds the 128² runs at 0.2, 0.1 and 0.05
  (``python -m benchmarks.accuracy diagnose --grid front-128``), the difference of that
  mesh's correction from 64²'s is added to the band.

The estimated error of the reference is the sum of the three. Writes
``OUT/case1-reference.json`` and prints the table.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

HERE = Path(__file__).resolve().parent
VARIANT = "pressure, graded, quarter"
END = 34.2
#: (cells per side, front increment), the longest first
RUNS = [(192, 0.2), (128, 0.2), (96, 0.2), (64, 0.1), (64, 0.2)]
SPACE = (96, 128, 192)
QUANTITIES = {"d_max": "max d", "gamma": "Gamma [J/m]"}
#: the range of orders of the time error over which the correction is taken
TIME_ORDERS = (0.5, 1.0)


def _path(folder: Path, n: int, f: float) -> Path:
    from .accuracy import _key

    return folder / f"front_{_key(VARIANT, n, END)}_phi{f}.json"


def _one(args) -> tuple:
    n, f, path = args
    os.environ.update(MKL_NUM_THREADS="1", OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    import ngsolve

    ngsolve.SetNumThreads(1)
    from .accuracy import _store, probe

    result = dict(probe(VARIANT, n, END, front_increment=f), grid="front")
    _store(Path(path), result)
    return n, f, result["wall"]


def _values(run: dict) -> dict:
    return {"d_max": float(run["d_max"]), "gamma": float(run["crack_energy"][-1])}


def _time_correction(coarse: dict, fine: dict) -> tuple[float, float]:
    """Relative correction of the increment 0.2 (midpoint, half-width) from its runs at 0.2
    and 0.1, for an order in TIME_ORDERS: (q_0.1 - q_0.2) / q_0.2 / (2^p - 1)."""
    rel = (fine - coarse) / coarse
    ends = [rel / (2.0 ** p - 1.0) for p in TIME_ORDERS]
    return 0.5 * (ends[0] + ends[1]), 0.5 * abs(ends[0] - ends[1])


def evaluate(runs: dict, diagnosis: Path | None = None) -> dict:
    """The reference of each quantity from ``runs`` ({(n, f): stored run})."""
    from ngcryo.convergence import extrapolate, richardson

    out = {}
    for key, label in QUANTITIES.items():
        q = [_values(runs[(n, 0.2)])[key] for n in SPACE]
        h = [1.0 / n for n in SPACE]
        r = richardson(q, sizes=h)
        p = r["order"]
        if r["reliable"]:
            space_err = max(abs(extrapolate(q, h, p + dp) - r["limit"]) for dp in (-0.5, 0.5))
        else:  # no asymptotic order: the finest level, its last change as the band
            space_err = r["errors"][-1]
        c, c_err = _time_correction(_values(runs[(64, 0.2)])[key],
                                    _values(runs[(64, 0.1)])[key])
        drift = None
        if diagnosis is not None:
            fine = [_path(diagnosis, 128, f) for f in (0.2, 0.1, 0.05)]
            if all(p_.is_file() for p_ in fine):
                v = [_values(json.loads(p_.read_text()))[key] for p_ in fine]
                t = richardson(v, sizes=[0.2, 0.1, 0.05])
                c128 = t["limit"] / v[0] - 1.0 if t["reliable"] else None
                if c128 is not None:
                    drift = abs(c128 - c)
        ref = r["limit"] * (1.0 + c)
        err = space_err + abs(ref) * (c_err + (drift or 0.0))
        out[key] = {"levels": dict(zip(map(str, SPACE), q)), "space_order": p,
                    "space_limit": r["limit"], "space_band": space_err,
                    "time_correction": c, "time_band": c_err, "time_drift_128": drift,
                    "reference": ref, "error": err, "relative_error": err / abs(ref)}
    return out


def render(rec: dict) -> str:
    lines = [f"Command: `{rec['command']}`; {rec['jobs']} processes of one thread; wall "
             f"{rec['wall'] / 60:.1f} min for {rec['ran']} runs (load average {rec['load']} "
             "when started)"
             + (f" ({rec['reused']} stored runs reused)" if rec["reused"] else "") + ".", "",
             "| quantity | 96² | 128² | 192² | order | limit in space | time correction "
             "| reference | estimated error |", "|---|---|---|---|---|---|---|---|---|"]
    for key, label in QUANTITIES.items():
        r = rec["quantities"][key]
        lv = r["levels"]
        drift = ("" if r["time_drift_128"] is None
                 else f" (+{100 * r['time_drift_128']:.2f} % mesh drift)")
        lines.append(f"| {label} | {lv['96']:.5g} | {lv['128']:.5g} | {lv['192']:.5g} | "
                     + ("–" if r["space_order"] is None else f"{r['space_order']:.2f}")
                     + f" | {r['space_limit']:.5g} ± "
                     f"{r['space_band']:.2g} | {100 * r['time_correction']:+.2f} ± "
                     f"{100 * r['time_band']:.2f} %{drift} | {r['reference']:.5g} | "
                     f"± {r['error']:.2g} ({100 * r['relative_error']:.1f} %) |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.case1_reference",
                                description=__doc__.splitlines()[0])
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--out", default=str(HERE / "results"))
    args = p.parse_args(argv)
    out = Path(args.out)
    folder = out / "case1-reference"
    folder.mkdir(parents=True, exist_ok=True)
    todo = [(n, f, str(_path(folder, n, f))) for n, f in RUNS
            if not _path(folder, n, f).is_file()]
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    if todo:
        with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
            for n, f, wall in pool.map(_one, todo):
                print(f"{n}² at front increment {f}: {wall:.0f} s", flush=True)
    wall = time.perf_counter() - t0
    runs = {(n, f): json.loads(_path(folder, n, f).read_text()) for n, f in RUNS}
    diagnosis = out / "case1-diagnosis"
    rec = {"kind": "case1-reference", "command": "python -m benchmarks.case1_reference"
           + (f" --jobs {args.jobs}" if args.jobs != 2 else ""), "jobs": args.jobs,
           "wall": wall, "ran": len(todo), "reused": len(RUNS) - len(todo),
           "load": round(load, 1),
           "quantities": evaluate(runs, diagnosis if diagnosis.is_dir() else None)}
    (out / "case1-reference.json").write_text(json.dumps(rec, indent=2) + "\n")
    print(render(rec))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
