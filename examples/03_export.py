"""Exports: run the T-bar, then write its run folder, a glTF mesh of the last frame and an H.264 video.

    python examples/03_export.py [OUT_DIR]
"""

import sys
from pathlib import Path

from structures.export.meshes import write_mesh
from structures.export.video import write_video
from structures.formats import load_scenario
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parents[1] / "assets"
out = Path(sys.argv[1] if len(sys.argv) > 1 else "out")

scenario = load_scenario(ASSETS / "tbar_free.json").replace(duration=1.0)
traj = simulate(scenario.structure, **scenario.simulate_kwargs())
traj.save(out / "run")  # trajectory.npz, structure.json, summary.json (read back by Trajectory.load)
write_mesh(traj.structure, traj.N[-1], out / "tbar.glb")  # bars as cylinders, strings by tension
write_video(traj, out / "tbar.mp4", width=640, height=360)  # plays in a browser (H.264, yuv420p)
for path in sorted(out.rglob("*.*")):
    print(f"{path}  {path.stat().st_size / 1024:.0f} KiB")
