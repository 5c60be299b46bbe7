"""A 12-point sweep of the planar walk (speed x step), on local processes and on a local Ray
instance with the same number of workers, in one run: wall time, and the overhead per point
(what the wall time costs beyond the points' own work spread over the workers: the executor's own
cost, and the workers left idle at the end when fewer points than workers remain).

    python tools/bench_sweep.py [--jobs 2] [--out docs/sweeps.md] [--keep DIR]

Each point is the shipped tasks/planar_walk.toml with its speed and step varied, run as mjtraj run
runs it (optimized, certified, validated in MuJoCo). The same sweep runs twice, into two folders;
the second one's numbers must equal the first's (the points are deterministic). The last table
is in docs/sweeps.md, with the gait library the sweep makes (its summary and plots).
"""

from __future__ import annotations

import argparse
import csv
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VARY = ("walk.speed=0.3:0.5:3", "walk.step=0.25:0.35:2", "walk.clearance=0.04,0.06")  # 3 x 2 x 2 = 12 points


def _sweep(folder: Path, jobs: int, ray: bool) -> float:
    args = [sys.executable, "-m", "mjtraj", "sweep", str(ROOT / "tasks" / "planar_walk.toml"), "-o", str(folder)]
    args += [a for v in VARY for a in ("--vary", v)] + ["-j", str(jobs)] + (["--ray", "local"] if ray else [])
    start = time.perf_counter()
    proc = subprocess.run(args, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - start
    if proc.returncode not in (0, 1):
        raise SystemExit(f"sweep failed ({'ray' if ray else 'local'}): {proc.stderr[-2000:]}")
    return wall


def _rows(folder: Path) -> list[dict]:
    with open(folder / "summary.csv") as f:
        return list(csv.DictReader(f))


def _point_seconds(folder: Path) -> float:
    """The points' own work: optimization plus validation, from each run's report."""
    import json

    total = 0.0
    for r in _rows(folder):
        if not r["run_dir"]:  # a point that could not run: no work
            continue
        report = json.loads((Path(r["run_dir"]) / "report.json").read_text())
        v = report["validation"]
        total += report["optimization"]["seconds"] + v["duration"] / v["realtime_factor"]
    return total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", type=Path, help="write the tables to this Markdown file")
    parser.add_argument("--keep", type=Path, help="keep the local sweep's folder here (a new folder)")
    args = parser.parse_args()
    if args.keep and args.keep.exists():
        raise SystemExit(f"--keep {args.keep}: exists; give a new folder")
    work = Path(tempfile.mkdtemp(prefix="bench_sweep-"))
    print(f"sweeps in {work} (removed at the end unless something fails)", file=sys.stderr, flush=True)
    try:
        results = {}
        for name, ray in (("local processes", False), ("Ray (local instance)", True)):
            folder = work / name.split()[0].lower()
            wall = _sweep(folder, args.jobs, ray)
            results[name] = (folder, wall)
            print(f"{name}: {wall:.1f} s", file=sys.stderr, flush=True)
        (local, _), (on_ray, _) = results.values()
        same = [
            (a["energy_per_step"], a["status"], a["validation"]) == (b["energy_per_step"], b["status"], b["validation"])
            for a, b in zip(_rows(local), _rows(on_ray), strict=True)
        ]
        lines = [
            f"12-point sweep of tasks/planar_walk.toml ({', '.join(VARY)}), {args.jobs} workers, "
            f"{platform.processor() or platform.machine()}, {platform.python_version()}:",
            "",
            "| executor | wall (s) | points' own work (s) | idle and overhead per point (s) | same numbers as local |",
            "|---|---|---|---|---|",
        ]
        for name, (folder, wall) in results.items():
            own = _point_seconds(folder)
            overhead = (wall * args.jobs - own) / 12
            agree = "–" if folder == local else f"{sum(same)}/12"
            lines.append(f"| {name} | {wall:.1f} | {own:.1f} | {overhead:.2f} | {agree} |")
        lines += ["", "The gait library (the local sweep's summary.md):", ""]
        lines += (local / "summary.md").read_text().splitlines()[3:]
        text = "\n".join(lines) + "\n"
        print(text)
        if args.out:
            args.out.write_text(text)
        if args.keep:
            shutil.copytree(local, args.keep)  # refuses an existing folder: nothing of the user's replaced
    except BaseException:
        print(f"kept {work}", file=sys.stderr)
        raise
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
