"""How fast mjtraj plans and simulates, per task, in one run, with the speed targets beside.

    python tools/bench_speed.py [--cases NAME,...] [--croco PYTHON] [--baseline DIR] [--out FILE]

Per case (a shipped task, some at another N, number of steps or Hessian), as `mjtraj run` does it:
status, iterations and evaluations (certification included), the solver's time without the
certification's re-solves, the certification's, all of it (with the 10x-grid verification), the
solver's time per evaluation, a values-only and a with-Jacobians evaluation at the initial guess
(best of 5), and the energy; then the same solve again in the same process ("again": without
what a process pays once, the solver's lazy imports and its compiled kernels loaded from numba's
cache), the work alone, as a sweep's or design loop's later solves and as Crocoddyl's solve is
timed: the best of up to 5 such solves, as many as fit in 2 s. Every case is solved as a task
asks by default (``workers = "auto"``: a walk's segments evaluated side by side, a phase's
Hessian gradients shared, in as many processes as CPUs: mjtraj.formulation.workers) and again
in one process, its solve time given both ways (the same numbers); the targets are judged on
both the first solve and the solves again. Then the QP controller's real-time factor on the
plans of the planar and humanoid walks, and the scaling ratios (the arm at N = 40 against
N = 10, the planar walk with two steps against one), of the first solves and of the solves
again. Where
``--croco`` names a Python with Crocoddyl (recipe: tools/peers/README.md), its own Talos-legs
walk is timed in the same run and the ratio to mjtraj's Talos walk printed. ``--tolerance TOL``
solves every case to that stationarity tolerance instead of its task's (and up to 5000
iterations): with ``--baseline``, whether two codes that stop at different points of a flat
valley at the tasks' 1e-4 reach the same optimum. With ``--baseline DIR`` (another mjtraj
source tree, e.g. ``git worktree add /tmp/base REV``), every case also runs on that code and its
task files, at the same time as on this one (one process per core, one BLAS thread each, this
code in one process too; then this code alone, as the task asks and in one process), and a
second table compares them: iterations, solve time, certification and all-in time, time per evaluation,
energy, and the ratios. Before any timing, every case is solved once, untimed, on each tree, in a
process of its own (``--no-warm`` skips it): the first run after an install or a change of a kernel compiles
numba's kernels into its cache (tens of seconds), which would otherwise land in whichever timed
solve first meets each kernel. Times are this machine's; read the ratios where it is noisy.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
# the mjtraj code to time: this tree's, or another's (--code, set by --baseline's subprocesses)
CODE = Path(sys.argv[sys.argv.index("--code") + 1]).resolve() if "--code" in sys.argv[:-1] else ROOT
sys.path.insert(0, str(CODE))

from mjtraj.optimize import build_formulation, optimize  # noqa: E402
from mjtraj.run import sim_options, trajectory_arrays  # noqa: E402
from mjtraj.sim.plan import Plan  # noqa: E402
from mjtraj.sim.simulation import simulate  # noqa: E402
from mjtraj.task import load_task  # noqa: E402

# name: (task, N or None, walk steps or None, target seconds or None, Hessian or None: the task's)
CASES = {
    "arm N=10": ("arm2_vertical_line", 10, None, 0.13, None),
    "arm N=40": ("arm2_vertical_line", 40, None, None, None),
    "planar single support N=10": ("planar_single_support", 10, None, 2.0, None),
    "planar walk 1 step": ("planar_walk", None, 1, None, None),
    "planar walk 1 step (hessian colored)": ("planar_walk", None, 1, None, "colored"),
    "planar walk 2 steps": ("planar_walk", None, 2, None, None),
    "planar walk 2 steps (hessian colored)": ("planar_walk", None, 2, None, "colored"),
    # one BFGS matrix over all the parameters, beside the shipped partitioned one (solver.quasi_newton)
    "planar walk 1 step (hessian bfgs)": ("planar_walk", None, 1, None, "bfgs"),
    "planar walk 2 steps (hessian bfgs)": ("planar_walk", None, 2, None, "bfgs"),
    "humanoid double support N=10": ("humanoid_double_support", 10, None, 5.0, None),
    "humanoid single support N=10": ("humanoid_single_support", 10, None, 5.0, None),
    "humanoid walk": ("humanoid_walk", None, None, 10.0, None),
    "humanoid walk (hessian colored)": ("humanoid_walk", None, None, None, "colored"),
    "talos walk": ("talos_walk", None, None, 15.0, None),
    "g1 walk": ("g1_walk", None, None, 15.0, None),
}
SIMULATED = {"planar walk 1 step": 50.0, "humanoid walk": 20.0}  # real-time factor targets (QP controller)
RATIOS = (
    ("arm N=40", "arm N=10", 4.4),
    ("planar walk 2 steps", "planar walk 1 step", 2.2),
    ("planar walk 2 steps (hessian colored)", "planar walk 1 step (hessian colored)", 2.2),
    ("planar walk 2 steps (hessian bfgs)", "planar walk 1 step (hessian bfgs)", 2.2),
)


TOLERANCE: float | None = None  # --tolerance: every case's stationarity tolerance (None: the task's)


def _task(name: str, steps: int | None, hessian: str | None):
    task = load_task(CODE / "tasks" / f"{name}.toml")  # each tree with its own task files (Hessian, smoothing)
    if TOLERANCE is not None:
        tight = dataclasses.replace(task.optimization, tolerance=TOLERANCE, max_iterations=5000)
        task = dataclasses.replace(task, optimization=tight)
    if steps is not None:
        task = dataclasses.replace(task, walk=dataclasses.replace(task.walk, steps=steps))
    if hessian is not None:
        task = dataclasses.replace(task, optimization=dataclasses.replace(task.optimization, hessian=hessian))
    return task


def _best(fn, x0, repeat: int = 5) -> float:
    """Best time of fn(x) at points 1e-7 (relative) around x0: each a new state, as a solver's
    trial points are (at x0 itself the contact QPs would come from the last call's cache)."""
    rng = np.random.default_rng(0)
    best = float("inf")
    for _ in range(repeat):
        x = x0 * (1.0 + 1e-7 * rng.uniform(-1.0, 1.0, x0.size))
        start = time.perf_counter()
        fn(x)
        best = min(best, time.perf_counter() - start)
    return best


AGAIN_SOLVES, AGAIN_SECONDS = 5, 2.0  # "solve again": the best of up to this many, while they fit in this time


def _case(label: str, workers: int | str | None = None) -> dict:
    """One case as its task asks, or with its segments evaluated by ``workers`` processes."""
    name, n, steps, target, hessian = CASES[label]
    task = _task(name, steps, hessian)
    if workers is not None:
        task = dataclasses.replace(task, optimization=dataclasses.replace(task.optimization, workers=workers))
    fm = build_formulation(task, n_phases=n)
    x0 = fm.initial_guess()
    values = _best(lambda x: fm.evaluate(x, False), x0)
    jacobians = _best(lambda x: fm.evaluate(x, True), x0)
    start = time.perf_counter()
    run = optimize(task, n_phases=n)
    wall = time.perf_counter() - start  # with the certification and the 10x-grid verification
    s = run.summary()
    certification = s.get("certification", {}).get("seconds", 0.0)
    out = {
        "case": label,
        "params": int(run.result.x.size),
        "status": s["status"],
        "iterations": s["iterations"],
        "evaluations": s["evaluations"],
        "seconds": s["seconds"] - certification,  # the solver alone, the certification's re-solves apart
        "certification_seconds": certification,
        "wall": wall,
        "certified": s.get("certification", {}).get("certified"),
        "per_evaluation_ms": 1e3 * s["seconds"] / max(s["evaluations"], 1),
        "values_ms": 1e3 * values,
        "jacobians_ms": 1e3 * jacobians,
        "energy": s["energy"],
        "target": target,
    }
    # again in the same process: the first solve pays for what a process loads once (the solver's
    # lazy imports, numba's compiler and its compiled kernels from its cache: 0.35 s of the arm's
    # first solve at N = 40, none at N = 10, where the interior point does not serve), the later
    # ones are the work alone, as in a sweep or design loop and as the Crocoddyl script times its
    # solve; the best of AGAIN_SOLVES (or of those that fit in AGAIN_SECONDS): one short solve can
    # read twice its time on this noisy machine
    times, same = [], True
    while len(times) < AGAIN_SOLVES and (not times or sum(times) + times[-1] <= AGAIN_SECONDS):
        again = optimize(task, n_phases=n).summary()
        times.append(again["seconds"] - again.get("certification", {}).get("seconds", 0.0))
        same = same and again["iterations"] == s["iterations"] and again["energy"] == s["energy"]
    out["again_seconds"], out["again_solves"], out["again_same"] = min(times), len(times), same
    if label in SIMULATED:
        out["realtime"] = _simulated(run, task).realtime_factor
        out["realtime_target"] = SIMULATED[label]
    return out


def _simulated(run, task):
    """The plan of a walk's run tracked in MuJoCo over two cycles by the task's controller."""
    arrays = trajectory_arrays(run, periods=2 * task.walk.simulated_cycles)
    return simulate(run.formulation.robot.nominal, Plan.from_arrays(arrays), sim_options(task.validation)[0])


def _warm(labels: list[str]) -> None:
    """Each case solved once (and simulated where the bench simulates it), untimed: numba's kernels
    compiled into its cache, so that no timed solve pays for compiling them."""
    for label in labels:
        name, n, steps, _, hessian = CASES[label]
        task = _task(name, steps, hessian)
        run = optimize(task, n_phases=n)
        if label in SIMULATED:
            _simulated(run, task)


def _croco(python: str) -> dict | None:
    script = ROOT / "tools" / "peers" / "croco_talos_walk.py"
    try:
        done = subprocess.run([python, str(script)], capture_output=True, text=True, timeout=600, check=True)
    except (OSError, subprocess.SubprocessError) as exc:
        print(f"crocoddyl: not run ({exc})", file=sys.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def _one_process(r: dict) -> str:
    """The solve in one process, and the all-CPU speed-up (the same iterates, bit for bit)."""
    if "one_process" not in r:
        return "–"
    one = r["one_process"]
    same = "" if one["energy"] == r["energy"] else f", energy {one['energy']:.4f}: NOT the same"
    return f"{one['seconds']:.2f} ({one['seconds'] / r['seconds']:.2f}x{same})"


def _certification(r: dict) -> str:
    if r["certified"] is None:
        return "–"
    return f"{r['certification_seconds']:.2f}, " + ("certified" if r["certified"] else "not certified")


def _again(r: dict) -> str:
    """The solve again in the same process (the work without a process's first-use costs)."""
    if "again_seconds" not in r:
        return "–"
    same = "" if r["again_same"] else ": NOT the same iterates"
    best = f" (best of {r['again_solves']})" if r["again_solves"] > 1 else ""
    return f"{r['again_seconds']:.2f}{best}{same}"


def _verdict(value: float, target: float | None) -> str:
    if target is None:
        return "–"
    return "met" if value <= target else f"missed ({value / target:.1f}x)"


def table(rows: list[dict], croco: dict | None) -> str:
    lines = [
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}."
        + ("" if TOLERANCE is None else f" Every case solved to tolerance {TOLERANCE:g}: no speed targets."),
        "",
        "| case | parameters | status | iterations | evaluations | solve (s) | solve again (s) | certification (s) "
        "| all (s) | ms per evaluation | values / with Jacobians (ms) | energy (J) | target (solve, s) "
        "| solve (s), one process |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    by = {r["case"]: r for r in rows}
    for r in rows:
        if r["target"] is None or TOLERANCE is not None:
            target = "–"
        else:
            target = f"≤ {r['target']:g}: {_verdict(r['seconds'], r['target'])}"
            if "again_seconds" in r:
                target += f"; again: {_verdict(r['again_seconds'], r['target'])}"
        lines.append(
            f"| {r['case']} | {r['params']} | {r['status']} | {r['iterations']} | {r['evaluations']} "
            f"| {r['seconds']:.2f} | {_again(r)} | {_certification(r)} | {r['wall']:.2f} "
            f"| {r['per_evaluation_ms']:.1f} "
            f"| {r['values_ms']:.1f} / {r['jacobians_ms']:.1f} "
            f"| {r['energy']:.4f} | {target} | {_one_process(r)} |"
        )
    if any("realtime" in r for r in rows):
        lines += ["", "| simulated plan (QP controller) | real-time factor | target |", "|---|---|---|"]
    for r in rows:
        if "realtime" in r:
            ok = (
                "met"
                if r["realtime"] >= r["realtime_target"]
                else f"missed ({r['realtime_target'] / r['realtime']:.1f}x)"
            )
            lines.append(f"| {r['case']} | {r['realtime']:.1f}x | ≥ {r['realtime_target']:g}x: {ok} |")
    pairs = [(a, b, target) for a, b, target in RATIOS if a in by and b in by]
    if pairs:
        lines += ["", "| ratio | first solves | solves again | target |", "|---|---|---|---|"]
    for a, b, target in pairs:
        ratio = by[a]["seconds"] / by[b]["seconds"]
        cells = f"{ratio:.2f} | –"
        verdict = _verdict(ratio, target)
        if "again_seconds" in by[a] and "again_seconds" in by[b]:
            again = by[a]["again_seconds"] / by[b]["again_seconds"]
            cells = f"{ratio:.2f} | {again:.2f}"
            verdict += f"; again: {_verdict(again, target)}"
        lines.append(f"| time of {a} / {b} | {cells} | ≤ {target:g}: {verdict} |")
    if croco is not None and "talos walk" in by:
        ratio = by["talos walk"].get("again_seconds", by["talos walk"]["seconds"]) / croco["seconds"]
        lines += [
            "",
            f"Crocoddyl (FDDP, its own Talos-legs walk, {croco.get('nodes', '?')} nodes): {croco['seconds']:.3f} s, "
            f"{croco.get('iterations', '?')} iterations; mjtraj's Talos walk (solved again in its process: the "
            f"script times Crocoddyl's solve alone, its libraries loaded) takes {ratio:.0f}x as long "
            "(a different problem: no hard friction cone, box torque limits, fixed timing, no energy criterion).",
        ]
    return "\n".join(lines) + "\n"


def _started(label: str, code: Path, extra: list[str]) -> subprocess.Popen:
    """``--one label`` on the tree ``code`` in a process of its own, with one BLAS thread (two
    processes on two cores, whether or not the tree limits its own)."""
    env = {**os.environ, **{name: "1" for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}}
    tight = [] if TOLERANCE is None else ["--tolerance", repr(TOLERANCE)]
    command = [sys.executable, __file__, "--one", label, *tight, "--code", str(code), *extra]
    return subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env)


def _row(proc: subprocess.Popen, label: str) -> dict:
    stdout, _ = proc.communicate()
    if proc.returncode:
        raise SystemExit(f"bench_speed: case {label} failed on {proc.args[proc.args.index('--code') + 1]}")
    return json.loads(stdout.strip().splitlines()[-1])


def _pair(label: str, baseline: Path) -> tuple[dict, dict]:
    """One case on this code (in one process) and on the baseline's, at the same time."""
    procs = [_started(label, ROOT, ["--workers", "1"]), _started(label, baseline, [])]
    return _row(procs[0], label), _row(procs[1], label)


def _same(a: str, b: str) -> str:
    return a if a == b else f"{a} / {b}"


def comparison(rows: list[dict], base: list[dict], baseline: Path) -> str:
    """This code against the baseline's, case by case, both run at the same time."""
    lines = [
        f"Against the baseline {baseline}, each case on both codes at once (one per core; this code in "
        "one process too); every pair of numbers is baseline / this code:",
        "",
        "| case | status (baseline / this) | iterations | solve s | speed-up | certification s | all s | speed-up "
        "| ms per evaluation | values / with Jacobians ms | energy J | change | this, all CPUs: solve s, speed-up |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for every, b in zip(rows, base, strict=True):
        r = every["paired"]  # this code in one process, beside the baseline
        alone = f"{every['seconds']:.2f}, {b['seconds'] / every['seconds']:.2f}x" if "one_process" in every else "–"
        change = 100.0 * (r["energy"] - b["energy"]) / abs(b["energy"])
        lines.append(
            f"| {r['case']} | {_same(b['status'], r['status'])} | {b['iterations']} / {r['iterations']} "
            f"| {b['seconds']:.2f} / {r['seconds']:.2f} | {b['seconds'] / r['seconds']:.2f}x "
            f"| {b['certification_seconds']:.2f} / {r['certification_seconds']:.2f} "
            f"| {b['wall']:.2f} / {r['wall']:.2f} | {b['wall'] / r['wall']:.2f}x "
            f"| {b['per_evaluation_ms']:.1f} / {r['per_evaluation_ms']:.1f} "
            f"| {b['values_ms']:.1f} / {b['jacobians_ms']:.1f} → {r['values_ms']:.1f} / {r['jacobians_ms']:.1f} "
            f"| {b['energy']:.4f} / {r['energy']:.4f} | {change:+.3f} % | {alone} |"
        )
    sims = [(r, b) for r, b in zip(rows, base, strict=True) if "realtime" in r]
    if sims:
        lines += ["", "| simulated plan (QP controller) | real-time factor (baseline / this) |", "|---|---|"]
        lines += [f"| {r['case']} | {b['realtime']:.1f}x / {r['paired']['realtime']:.1f}x |" for r, b in sims]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", default=",".join(CASES), help="comma-separated case names")
    parser.add_argument("--croco", help="a Python interpreter with crocoddyl (tools/peers/README.md)")
    parser.add_argument("--out", type=Path, help="also write the table to this Markdown file")
    parser.add_argument("--baseline", type=Path, help="another mjtraj source tree to run every case on as well")
    parser.add_argument(
        "--tolerance", type=float, help="solve every case to this stationarity tolerance (up to 5000 iterations)"
    )
    parser.add_argument("--no-warm", action="store_true", help="skip the untimed solve of every case first")
    parser.add_argument("--warm", help=argparse.SUPPRESS)  # comma-separated cases to solve once, untimed
    parser.add_argument("--one", help=argparse.SUPPRESS)  # a single case, its row as JSON (for --baseline)
    parser.add_argument("--code", help=argparse.SUPPRESS)  # the tree whose mjtraj --one times (read at import)
    parser.add_argument("--workers", help=argparse.SUPPRESS)  # --one: the case with this many processes
    args = parser.parse_args()
    if args.tolerance is not None and not 0.0 < args.tolerance < 1.0:
        parser.error(f"--tolerance {args.tolerance}: must lie in (0, 1)")
    global TOLERANCE
    TOLERANCE = args.tolerance
    if args.warm:
        _warm(args.warm.split(","))
        return
    if args.one:
        workers = None if args.workers is None else args.workers if args.workers == "auto" else int(args.workers)
        print(json.dumps(_case(args.one, workers), default=float))
        return
    if args.baseline is not None and not (args.baseline / "mjtraj" / "__init__.py").is_file():
        parser.error(f"--baseline {args.baseline}: not an mjtraj source tree (no mjtraj/__init__.py)")
    labels = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [c for c in labels if c not in CASES]
    if unknown:
        parser.error(f"unknown case(s) {', '.join(unknown)}; cases: {', '.join(CASES)}")
    if not args.no_warm:
        print("bench_speed: solving every case once, untimed (numba's kernels into its cache)", file=sys.stderr)
        started = time.perf_counter()
        for code in [ROOT] + ([] if args.baseline is None else [args.baseline]):  # each tree has its own cache
            command = [sys.executable, __file__, "--code", str(code), "--warm", ",".join(labels)]
            if subprocess.run(command).returncode:
                raise SystemExit(f"bench_speed: the untimed first solves failed on {code} (see above)")
        print(f"bench_speed: warmed in {time.perf_counter() - started:.0f} s", file=sys.stderr, flush=True)
    rows, base = [], []
    for label in labels:
        if args.baseline is None:
            rows.append(_case(label))
            rows[-1]["one_process"] = _case(label, 1)
        else:
            paired, theirs = _pair(label, args.baseline)
            base.append(theirs)
            # then alone on the machine: the task's own way, and in one process (the fair comparison:
            # one process beside the baseline shares the machine, the two alone do not)
            rows.append(_row(_started(label, ROOT, []), label))
            rows[-1]["one_process"] = _row(_started(label, ROOT, ["--workers", "1"]), label)
            rows[-1]["paired"] = paired
        r = rows[-1]
        print(
            f"{label}: {r['status']}, {r['iterations']} iterations, {r['seconds']:.2f} s", file=sys.stderr, flush=True
        )
    croco = _croco(args.croco) if args.croco else None
    text = table(rows, croco)
    if base:
        text += "\n" + comparison(rows, base, args.baseline)
    print(text)
    if args.out:
        args.out.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
