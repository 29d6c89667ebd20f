"""MP4 export cost: the T2D1 arm deployment (Sec. 4.3, 5 s closed loop) written at 1280x720, 30 fps
(150 frames), with the time split into rendering (OpenCV drawing) and encoding ("mp4v" through
cv2.VideoWriter). Target: faster than real time (< 5 s wall for the 5 s run).

Run:  python benchmarks/bench_export_video.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from structures.export import video as V
from structures.formats import load_scenario
from structures.simulate import simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"
WIDTH, HEIGHT, FPS = 1280, 720, 30


def main(repeats: int = 3) -> None:
    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    duration = float(traj.t[-1] - traj.t[0])
    s = traj.structure
    print(f"T2D1 arm deployment: {duration:g} s, {len(traj.t)} samples, {s.n} nodes, {s.beta} bars, "
          f"{s.alpha} strings, status {traj.status}")
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "t2d1.mp4"
        best = {}
        for trails, label in (((), "no trails"), (("n23",), "trail of n23")):
            V.write_video(traj, out, width=WIDTH, height=HEIGHT, fps=FPS, trails=trails)  # warm up
            walls = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                info = V.write_video(traj, out, width=WIDTH, height=HEIGHT, fps=FPS, trails=trails)
                walls.append(time.perf_counter() - t0)
            wall = best[label] = min(walls)
            size = out.stat().st_size / 1e6
            print(f"export {WIDTH}x{HEIGHT} {FPS} fps, {label}: {info.frames} frames in {wall:.3f} s wall "
                  f"({info.frames / wall:.0f} frames/s, {duration / wall:.1f}x real time), {size:.1f} MB")
        # rendering alone (the drawing), same camera and frame times
        cam = V.make_camera(traj, "iso", WIDTH, HEIGHT)
        r = V._Renderer(traj, cam, WIDTH, HEIGHT)
        ks = np.interp(V.frame_times(traj, FPS), traj.t, np.arange(len(traj.t)))
        t0 = time.perf_counter()
        for k in ks:
            r.frame(float(k))
        render = time.perf_counter() - t0
        print(f"    rendering alone: {render / len(ks) * 1e3:.2f} ms/frame; encoding and the rest: "
              f"{(best['no trails'] - render) / len(ks) * 1e3:.2f} ms/frame (no trails)")
    wall = max(best.values())
    verdict = "met" if wall < duration else "NOT met"
    print(f"target: export faster than real time (< {duration:g} s wall): {verdict} ({wall:.2f} s)")


if __name__ == "__main__":
    main()
