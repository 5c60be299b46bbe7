"""``mjtraj view RUN_DIR``: a run's recording in the Rerun viewer.

By default the native viewer is spawned on RUN_DIR/recording.rrd (with the blueprint mjtraj
saved in it); ``web`` serves the web viewer instead; ``connect`` sends the recording to a viewer
(or gRPC proxy) that is already running, e.g. one on another machine.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from mjtraj.errors import MjtrajError


def recording_of(run_dir: Path) -> Path:
    if not run_dir.is_dir():
        raise MjtrajError(f"run directory {run_dir} does not exist")
    path = run_dir / "recording.rrd"
    if not path.is_file():
        raise MjtrajError(f"{run_dir} has no recording.rrd (written by mjtraj run and mjtraj validate)")
    return path


def view(run_dir: Path, web: bool = False, connect: str | None = None) -> int:
    """Show the recording; returns the exit code (the viewer's when it runs in the foreground)."""
    path = recording_of(run_dir)
    if connect is not None:
        import rerun as rr

        rec = rr.RecordingStream("mjtraj")
        try:
            rec.connect_grpc(connect)
            rec.log_file_from_path(path)
            rec.flush(timeout_sec=30.0)
        except Exception as exc:  # the SDK's errors for a bad URL or an unreachable viewer
            raise MjtrajError(f"--connect {connect}: {exc}") from None
        finally:
            rec.disconnect()
        print(f"sent {path} to {connect}")
        return 0
    # the viewer of the installed rerun-sdk, run through this interpreter: no PATH needed
    viewer = [sys.executable, "-m", "rerun"]
    command = viewer + (["--web-viewer", str(path)] if web else [str(path)])
    try:
        return subprocess.run(command, check=False).returncode
    except OSError as exc:
        raise MjtrajError(f"cannot start the Rerun viewer: {exc}") from None
