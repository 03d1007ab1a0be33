"""Whole runs of the cases at the paper's resolution: one row per run, from the run's
``summary.json`` and the ``/usr/bin/time -v`` log of its process.

    /usr/bin/time -v -o TIME.log ngcryo run case1 --mesh-size 200 --checkpoint-wall 300 \\
        --no-progress --out RUN
    python -m benchmarks.whole_runs LABEL RUN/summary.json TIME.log --command "ngcryo run ..."
                                    [--code COMMIT] [--conditions TEXT]

Adds (or replaces) the row ``LABEL`` of the record ``benchmarks/results/paper-resolution.json``
(kind ``whole-runs``) and renders benchmarks/RESULTS.md, "Paper-resolution runs".
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
from pathlib import Path

from . import report

NAME = "paper-resolution"
DESCRIPTION = ("Whole runs of the cases at the paper's resolution, one run each, timed by "
               "`/usr/bin/time -v`")


def time_log(text: str) -> dict:
    """Wall, CPU (user + system) [s] and peak RSS [GB] from a ``/usr/bin/time -v`` log."""
    def field(name):
        return re.search(rf"{re.escape(name)}: (.+)", text).group(1).strip()

    wall = 0.0
    for part in field("Elapsed (wall clock) time (h:mm:ss or m:ss)").split(":"):
        wall = 60.0 * wall + float(part)
    return {"process_wall_s": wall,
            "cpu_s": float(field("User time (seconds)")) + float(field("System time (seconds)")),
            "peak_rss_gb": float(field("Maximum resident set size (kbytes)")) / 1024.0 ** 2}


def row(label: str, summary: dict, log: str, command: str, code: str, conditions: str) -> dict:
    """One row: the run's counts and block walls (summary.json), its process (time log)."""
    return {"label": label, "command": command, "code": code, "steps": summary["steps"],
            "retries": summary["retries"], "substeps": summary["substeps"],
            "substep_retries": summary.get("substep_retries"),
            "newton_iterations": summary.get("newton_iterations"),
            "step_wall": summary["step_wall"], "block_wall": summary.get("block_wall"),
            **time_log(log), "d_max": summary["d_max"],
            **({"conditions": conditions} if conditions else {})}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.whole_runs",
                                description=__doc__.splitlines()[0])
    p.add_argument("label")
    p.add_argument("summary")
    p.add_argument("time_log")
    p.add_argument("--command", required=True, help="the command the run was made with")
    p.add_argument("--code", default="", help="the commit it ran (default: HEAD)")
    p.add_argument("--conditions", default="", help="the machine's state during the run")
    args = p.parse_args(argv)
    code = args.code or subprocess.run(["git", "rev-parse", "--short", "HEAD"], text=True,
                                       capture_output=True, check=False).stdout.strip()
    new = row(args.label, json.loads(Path(args.summary).read_text()),
              Path(args.time_log).read_text(), args.command, code, args.conditions)
    report.write_rows(NAME, [new], lambda r: r["label"] == args.label, {
        "kind": "whole-runs", "command": "python -m benchmarks.whole_runs LABEL "
        "RUN/summary.json TIME.log --command CMD", "description": DESCRIPTION,
        "machine": report.machine()})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
