"""Export times of a 5 s T2D1 arm deployment (assets/t2d1_deploy.json, 501 samples): GLB frames, CSV tables,
the replay page and the MJCF model. (The MP4 export has its own script, bench_export_video.py.)

Run:  python benchmarks/bench_export.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from structures.export.meshes import write_mesh_frames
from structures.export.mjcf import write_mjcf
from structures.export.replay import write_replay_html
from structures.export.tables import write_nodes_csv, write_strings_csv
from structures.formats import load_scenario
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"


def timed(label: str, fn, path: Path) -> None:
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        fn(path)
        best = min(best, time.perf_counter() - t0)
    print(f"{label:38s} {best:7.3f} s   {path.stat().st_size / 1e6:6.2f} MB")


def main() -> None:
    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    print(f"T2D1 deployment: {len(traj.t)} samples, {sc.structure.n} nodes, {sc.structure.beta} bars, "
          f"{sc.structure.alpha} strings")
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        timed("GLB frames, every 10th sample (51)", lambda p: write_mesh_frames(traj, p, slice(None, None, 10)),
              d / "frames.zip")
        timed("GLB frames, every sample (501)", lambda p: write_mesh_frames(traj, p), d / "all.zip")
        timed("nodes.csv (T x n rows)", lambda p: write_nodes_csv(traj, p), d / "nodes.csv")
        timed("strings.csv (T x alpha rows)", lambda p: write_strings_csv(traj, p), d / "strings.csv")
        timed("replay page, 30 fps (151 frames)", lambda p: write_replay_html(traj, p), d / "replay.html")
        timed("MJCF model", lambda p: write_mjcf(sc.structure, p), d / "model.xml")


if __name__ == "__main__":
    main()
