"""The paper's comparison (section III-B, Fig. 3 and 4): both formulations for each N."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from mjtraj.model import load_robot
from mjtraj.optimize import optimize
from mjtraj.task import Task

ROW_KEYS = (
    "phases",
    "method",
    "n_params",
    "iterations",
    "evaluations",
    "seconds",
    "energy",
    "final_time",
    "path_violation",
    "constraint_violation",
    "status",
)


def compare(
    task: Task, phases: list[int], methods=("reduced", "full"), solver: str | None = None, progress=None
) -> list[dict]:
    """One row per (N, method) with the keys of docs/method.md; violations on the 10x denser grid."""
    robot = load_robot(task.model)
    rows = []
    for n in phases:
        for method in methods:
            run = optimize(task, method=method, n_phases=n, solver=solver, robot=robot)
            summary = run.summary()
            row = {key: summary[key] for key in ROW_KEYS if key in summary}
            row["phases"], row["method"] = n, method
            row["out_of_domain_evaluations"] = summary["out_of_domain_evaluations"]
            cert = summary.get("certification")  # the constraints on the 10x grid: mjtraj.certify
            row["certified"] = cert["certified"] if cert else None
            row["certification_seconds"] = cert["seconds"] if cert else 0.0
            rows.append(row)
            if progress:
                progress(row)
    return rows


def markdown_table(rows: list[dict]) -> str:
    head = (
        "| N | method | params | iterations | evaluations | time (s) | energy (J) | t_f (s) "
        "| path violation (m) | constraint violation | certified | status |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        certified = {True: "yes", False: "no", None: "–"}[r.get("certified")]
        lines.append(
            f"| {r['phases']} | {r['method']} | {r['n_params']} | {r['iterations']} | {r['evaluations']} | "
            f"{r['seconds']:.3f} | {r['energy']:.6f} | {r['final_time']:.4f} | {r['path_violation']:.2e} | "
            f"{r['constraint_violation']:.2e} | {certified} | {r['status']} |"
        )
    return "\n".join(lines)


def write_atomically(path: Path, data: bytes) -> None:
    """Write to a temporary file beside ``path`` and rename: a reader never sees half a file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(rows: list[dict], path: Path) -> None:
    write_atomically(path, (json.dumps({"rows": rows}, indent=2) + "\n").encode())


def plot(rows: list[dict], path: Path, title: str = "") -> None:
    """Time, iterations, energy and path violation against N for each method (Fig. 3 and 4)."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    panels = [
        ("seconds", "time (s)", "log"),
        ("iterations", "iterations", "linear"),
        ("energy", "energy (28) (J)", "linear"),
        ("path_violation", "max path violation (m)", "log"),
    ]
    styles = {"reduced": dict(marker="o", color="tab:blue"), "full": dict(marker="s", color="tab:orange")}
    for ax, (key, label, scale) in zip(axes.flat, panels, strict=True):
        for method in dict.fromkeys(r["method"] for r in rows):
            sel = [r for r in rows if r["method"] == method]
            values = [max(r[key], 1e-17) if scale == "log" else r[key] for r in sel]
            ax.plot([r["phases"] for r in sel], values, label=method, **styles.get(method, {}))
        ax.set_ylabel(label)
        ax.set_yscale(scale)
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("number of phases N")
    axes[0, 0].legend()
    fig.suptitle(title or "reduced (II-D) vs full (II-C) formulation")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    write_atomically(path, buf.getvalue())
