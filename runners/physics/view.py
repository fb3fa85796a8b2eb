"""Open a run's Rerun recording.

    python -m runners.physics.view <run dir | file.rrd> [--print]

Looks for ``trajectory.rrd`` in the run directory (written by ``runners.solve ... viz=rerun``);
if it is missing but ``record.json`` + ``trajectory.npz`` are there, writes it first. Then opens
it in the Rerun viewer when one can be shown (the ``rerun`` executable of rerun-sdk, and a
display: ``DISPLAY`` / ``WAYLAND_DISPLAY``, or macOS / Windows); otherwise — or with
``--print`` — prints the command that opens it (``rerun <file>``; ``rerun --web-viewer <file>``
serves it to a browser).
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
from pathlib import Path


def rerun_executable() -> str | None:
    """The ``rerun`` viewer binary: next to this Python (the venv's ``bin/``) or on ``PATH``."""
    here = Path(sys.executable).parent / "rerun"
    if here.is_file() and os.access(here, os.X_OK):
        return str(here)
    return shutil.which("rerun")


def has_display() -> bool:
    return sys.platform in ("darwin", "win32") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def find_recording(target: str | Path) -> Path:
    """The ``.rrd`` for a run directory (written from its record if needed) or the file itself."""
    target = Path(target)
    if target.suffix == ".rrd":
        if not target.is_file():
            raise FileNotFoundError(f"{target} does not exist")
        return target
    rrd = target / "trajectory.rrd"
    if rrd.is_file():
        return rrd
    if (target / "record.json").is_file() and (target / "trajectory.npz").is_file():
        from runners.physics.motion_figures import load_run
        from runners.physics.rerun_log import write_rrd

        spec, xs, us, dt, record = load_run(target)
        print(f"{rrd} missing: writing it from {target / 'record.json'}")
        return write_rrd(rrd, spec, xs, us, dt, trace=record.get("trace"), title=record.get("run_name"))
    raise FileNotFoundError(f"{target}: no trajectory.rrd, and no record.json + trajectory.npz to write one from "
                            "(run `python -m runners.solve ... viz=rerun`)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m runners.physics.view", description=__doc__.split("\n\n")[0])
    ap.add_argument("target", help="a run directory (with trajectory.rrd or record.json + trajectory.npz) or an .rrd file")
    ap.add_argument("--print", action="store_true", help="only print the command that opens the recording")
    args = ap.parse_args(argv)
    try:
        rrd = find_recording(args.target)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    exe = rerun_executable()
    if exe and has_display() and not args.print:
        print(f"opening {rrd} in the Rerun viewer")
        subprocess.Popen([exe, str(rrd)], start_new_session=True)
        return 0
    why = "no rerun executable found" if not exe else ("no display" if not has_display() else "--print")
    cmd = exe or "rerun"
    print(f"recording: {rrd}\n({why}) open it with:\n  {cmd} {rrd}\nor serve it to a browser:\n  {cmd} --web-viewer {rrd}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
