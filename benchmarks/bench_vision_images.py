"""The lab camera's cost and the lab's calibration (issue 15): ms per rendered 1280x720 image of the T2D1 arm
(29 markers, 36 bars, 46 strings) seen by the rig that frames it (``rig_for``), plain and with the sensor's
blur, exposure and noise; the closed loop's 600 images (two cameras, 60 Hz, 5 s). Then the simulated
calibration (18 board views, the default rig 1 m above the floor): time split into rendering, corner finding
and fitting, and the floor registration, and its accuracy against sensor noise (intrinsics, baseline, the
cameras' world centres, and the world error of noise-free points in the structure's space triangulated with
the calibration: what calibration alone costs the estimate).

Target: <= 3 ms per image (the closed loop's rendering: 600 images in under 2 s).

Run:  python benchmarks/bench_vision_images.py
"""

from __future__ import annotations

import time

import cv2
import numpy as np

from structures.presets import PRESETS, build
from structures.vision.calibration import (
    DEFAULT_BOARD,
    calibrate_stereo,
    floor_views,
    simulated_views,
    world_from_board,
)
from structures.vision.cameras import rig_above, rig_for
from structures.vision.images import MarkerStyle, render_board, render_view

STYLES = {"plain": MarkerStyle(), "noise 0.5": MarkerStyle(noise=0.5),
          "noise 2, blur 0.8, exposure 1.3": MarkerStyle(noise=2.0, blur_px=0.8, exposure=1.3)}


def _ms_per_image(render, repeats: int = 300) -> float:
    render()  # warm up
    best = []
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeats):
            render()
        best.append((time.perf_counter() - t0) / repeats * 1e3)
    return min(best)


def images() -> float:
    worst = 0.0
    for name in ("t2d1-arm", "triplex"):
        if name not in PRESETS:
            continue
        s = build(name)
        rig = rig_for(s.N)
        print(f"{name}: {s.n} markers, {s.beta} bars, {s.alpha} strings; camera {rig.left.center[2]:.2f} m up")
        rng = np.random.default_rng(0)
        for label, style in STYLES.items():
            ms = _ms_per_image(lambda: render_view(rig.left, s, s.N, style, rng))
            worst = max(worst, ms)
            print(f"    {label:32s} {ms:6.2f} ms/image   600 images (2 x 60 Hz x 5 s): {0.6 * ms:5.2f} s")
    rig = rig_above(height=1.0)
    R_wb = np.diag([1.0, -1.0, -1.0])
    ms = _ms_per_image(lambda: render_board(rig.left, DEFAULT_BOARD, R_wb, np.array([-0.2, 0.1, 0.3])), 50)
    print(f"board view (9x6, 40 mm, 0.7 m away): {ms:.2f} ms/image")
    return worst


def _point_error_mm(cal, rig) -> float:
    """Largest world error, mm, of points in the structure's space (a 0.5 x 0.4 x 0.3 m box on the floor)
    projected by the true rig and triangulated (DLT, Hartley & Zisserman Sec. 12.2) by the calibrated one."""
    g = np.mgrid[-0.25:0.26:0.125, -0.2:0.21:0.1, 0.0:0.31:0.1].reshape(3, -1)
    rays = []
    for true, est in zip(rig.cameras, cal.rig.cameras):
        uv, _ = true.project(g)
        n = cv2.undistortPoints(uv.reshape(-1, 1, 2), est.intrinsics.K, est.intrinsics.distortion).reshape(-1, 2)
        rays.append((n.T.copy(), np.hstack([est.R, est.t[:, None]])))
    X = cv2.triangulatePoints(rays[0][1], rays[1][1], rays[0][0], rays[1][0])
    return 1e3 * float(np.linalg.norm(X[:3] / X[3] - g, axis=0).max())


def calibration() -> None:
    rig = rig_above(height=1.0)
    print("calibration, 18 views, default rig (f 1000 px, b 250 mm, 1 m up):")
    print("    noise   render s   calibrate s   floor s   RMS L/R/stereo px      fx err %   cx err px  baseline err mm"
          "  centres err mm  points err mm")
    for noise in (0.0, 2.0, 5.0, 10.0):
        style = MarkerStyle(noise=noise)
        t0 = time.perf_counter()
        lefts, rights = simulated_views(rig, DEFAULT_BOARD, 18, style, seed=0)
        t1 = time.perf_counter()
        cal = calibrate_stereo(lefts, rights, DEFAULT_BOARD, (1280, 720))
        t2 = time.perf_counter()
        cal = world_from_board(cal, *floor_views(rig, DEFAULT_BOARD, 0.0, style, 0))
        t3 = time.perf_counter()
        i = cal.rig.left.intrinsics
        centres = max(float(np.linalg.norm(c.center - r.center)) for c, r in zip(cal.rig.cameras, rig.cameras))
        print(f"    {noise:5.1f}   {t1 - t0:8.2f}   {t2 - t1:11.2f}   {t3 - t2:7.3f}   "
              f"{cal.rms_left:.3f}/{cal.rms_right:.3f}/{cal.rms_stereo:.3f}      {100 * (i.fx / 1000 - 1):+7.3f}"
              f"   {i.cx - 639.5:+8.2f}   {1e3 * (cal.rig.baseline - 0.25):+8.3f}   {1e3 * centres:10.3f}"
              f"   {_point_error_mm(cal, rig):12.3f}")


def main() -> None:
    worst = images()
    print(f"target: <= 3 ms per 1280x720 image: {'met' if worst <= 3.0 else 'NOT met'} (worst {worst:.2f} ms)")
    calibration()


if __name__ == "__main__":
    main()
