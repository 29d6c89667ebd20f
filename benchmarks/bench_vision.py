"""The stereo tracker of Sec. 5.2.1 (``structures.vision.detection`` and ``tracking``): how well it estimates, and
how fast it runs.

Run: ``python benchmarks/bench_vision.py`` (~1 min). No test asserts a figure.

(a) Estimation error against pixel noise, at 1 m: the triplex (the ``triplex`` preset: three base nodes
pinned, three bars of 0.3 m) twisting back and forth by +-10 degrees at 0.5 Hz about its axis (the top nodes
on their bars' spheres: an exact motion of the model, written here), seen by Fig. 5.2's rig 1 m above its
centroid (1280 x 720, f = 1000 px, b = 0.25 m) at 60 frames/s for 4 s. Measurements are the true projections
plus Gaussian pixel noise sigma (the fast measurement model), so the figures isolate the estimator. Columns:
``law`` sigma_z = z^2 sqrt(2) sigma / (f b) at the free nodes' mean depth; ``raw z`` the triangulated depth
error's RMS (along the optical axis: the law's quantity); ``raw`` and ``filtered`` the RMS 3D position error
of the free nodes, mm, triangulated and estimated (Kalman filter + pins + projection onto the bar lengths),
after the first 0.5 s; ``vel`` the estimated velocities' RMS error, mm/s. The tracker is told sigma
(``TrackerSettings.sigma_px``); q is its process noise, m^2/s^3.

(b) Frames per second of the tracking pipeline on the T2D1 arm (29 markers, ``assets/t2d1_deploy.json``'s
structure): stereo frames rendered beforehand by ``images.render_stereo`` (sensor noise 2 grey levels, blur
0.7 px; rig_for the arm, ~4.4 m above it, so a ball is ~2 px in radius) of the arm turning +-5 degrees about
the vertical through its centre (pins released: an exact rigid motion); per frame, timed: detect in both
images + associate + triangulate + filter + project. Goal of issue 15: >= 120 frames/s. Best of 3 passes over
120 frames.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import numpy as np

from structures import presets
from structures.formats import load_scenario
from structures.vision.cameras import depth_sigma, rig_above, rig_for
from structures.vision.detection import detect_markers
from structures.vision.images import MarkerStyle, render_stereo
from structures.vision.tracking import Tracker, TrackerSettings

FPS = 60.0
ASSETS = Path(__file__).resolve().parent.parent / "assets"
NOISES = (0.1, 0.25, 0.5, 1.0, 2.0)


# ---------------------------------------------------------------------------------------------- (a)
def triplex_twist(s, t: float, amplitude: float = math.radians(10.0), freq: float = 0.5) -> np.ndarray:
    """(3, n) the triplex with its top triangle turned by amplitude sin(2 pi freq t) about the vertical axis
    through the centre of its pinned base, each top node lifted or lowered so that its bar keeps its
    length: h = sqrt(l^2 - |top_xy - base_xy|^2)."""
    N = s.N.copy()
    c = s.N[:2, list(s.pinned)].mean(axis=1)
    a = amplitude * math.sin(2 * math.pi * freq * t)
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    for (i, j), length in zip(s.bars, s.bar_lengths):
        base, top = (i, j) if i in s.pinned else (j, i)
        xy = R @ (s.N[:2, top] - c) + c
        N[:2, top] = xy
        N[2, top] = s.N[2, base] + math.sqrt(length**2 - float(np.sum((xy - s.N[:2, base]) ** 2)))
    return N


def tracked_errors(s, rig, tracker: Tracker, motion, sigma: float, seed: int = 0, after: float = 0.5
                   ) -> dict[str, float]:
    """Track ``motion`` (an iterable of (t s, N (3, n) m, Nd (3, n) m/s)) seen by ``rig`` through the fast
    measurement model (true projections + Gaussian noise ``sigma`` px): the RMS figures of the free nodes after
    ``after`` s — law (at their mean depth), raw depth, raw 3D, filtered 3D (m) and velocity (m/s)."""
    free = ~s.pinned_mask
    rng = np.random.default_rng(seed)
    raw, est, raw_z, vel, depth = [], [], [], [], []
    for t, N, Nd in motion:
        e = tracker.update(float(t), *[cam.project(N)[0] + rng.normal(0.0, sigma, (s.n, 2)) for cam in rig.cameras])
        if t < after:
            continue
        raw.append(np.linalg.norm(e.raw - N, axis=0)[free])
        est.append(np.linalg.norm(e.N - N, axis=0)[free])
        vel.append(np.linalg.norm(e.Nd - Nd, axis=0)[free])
        raw_z.append((rig.left.to_camera(e.raw)[2] - rig.left.to_camera(N)[2])[free])
        depth.append(rig.left.to_camera(N)[2][free])

    def rms(x):
        return float(np.sqrt(np.nanmean(np.concatenate(x) ** 2)))

    z = float(np.mean(np.concatenate(depth)))
    return {"law": float(depth_sigma(z, sigma, rig.left.intrinsics.fx, rig.baseline)), "raw_z": rms(raw_z),
            "raw": rms(raw), "est": rms(est), "vel": rms(vel), "z": z}


def estimation_error(sigma: float, q: float, seconds: float = 4.0, seed: int = 0) -> dict[str, float]:
    s = presets.build("triplex")
    rig = rig_above(s.N.mean(axis=1), height=1.0)
    tracker = Tracker(s, rig, TrackerSettings(sigma_px=sigma, process_noise=q))
    dt = 1e-6

    def motion():
        for k in range(int(seconds * FPS)):
            t = k / FPS
            yield t, triplex_twist(s, t), (triplex_twist(s, t + dt) - triplex_twist(s, t - dt)) / (2 * dt)

    return tracked_errors(s, rig, tracker, motion(), sigma, seed)


def table_a() -> None:
    print("(a) triplex twisting +-10 deg at 0.5 Hz, rig 1 m above, 60 frames/s, 4 s (fast measurement model)")
    print(f"{'sigma px':>8} {'q':>5} {'law mm':>7} {'raw z mm':>8} {'raw mm':>7} {'filtered mm':>11} "
          f"{'vel mm/s':>8}")
    for q in (1.0, 0.1):
        for sigma in NOISES:
            r = estimation_error(sigma, q)
            print(f"{sigma:8.2f} {q:5.1f} {r['law'] * 1e3:7.3f} {r['raw_z'] * 1e3:8.3f} {r['raw'] * 1e3:7.3f} "
                  f"{r['est'] * 1e3:11.3f} {r['vel'] * 1e3:8.1f}")
    print(f"(free nodes' mean depth {r['z']:.3f} m)")


# ---------------------------------------------------------------------------------------------- (b)
def arm_frames(frames: int = 120) -> tuple:
    s = load_scenario("assets/t2d1_deploy.json").structure
    s = dataclasses.replace(s, pinned=())
    rig = rig_for(s.N)
    c = s.N.mean(axis=1, keepdims=True)
    style = MarkerStyle(noise=2.0, blur_px=0.7)
    rng = np.random.default_rng(1)
    images, truth = [], []
    for k in range(frames):
        a = math.radians(5.0) * math.sin(2 * math.pi * 0.5 * k / FPS)
        R = np.array([[math.cos(a), -math.sin(a), 0.0], [math.sin(a), math.cos(a), 0.0], [0.0, 0.0, 1.0]])
        N = R @ (s.N - c) + c
        images.append(render_stereo(rig, s, N, style, rng))
        truth.append(N)
    return s, rig, images, truth


def table_b(passes: int = 3) -> None:
    s, rig, images, truth = arm_frames()
    best, det_best, cpu_best, cpu_det, seen, err = np.inf, np.inf, np.inf, np.inf, 0.0, 0.0
    for _ in range(passes):
        tracker = Tracker(s, rig)
        t_det, c_det, n_seen, errs = 0.0, 0.0, 0, []
        t0, c0 = time.perf_counter(), time.process_time()
        for k, (left, right) in enumerate(images):
            a, ac = time.perf_counter(), time.process_time()
            dl, dr = detect_markers(left), detect_markers(right)
            t_det += time.perf_counter() - a
            c_det += time.process_time() - ac
            e = tracker.update(k / FPS, dl, dr)
            n_seen += int(e.seen.sum())
            errs.append(np.linalg.norm(e.N - truth[k], axis=0))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        if wall < best:
            best, det_best = wall, t_det
            seen = n_seen / len(images)
            err = float(np.sqrt(np.mean(np.array(errs[30:]) ** 2)))
        if cpu < cpu_best:
            cpu_best, cpu_det = cpu, c_det
    m = len(images)
    print(f"(b) T2D1 arm, {s.n} markers, {m} stereo frames {images[0][0].shape[1]}x{images[0][0].shape[0]}, "
          f"rig {rig.left.center[2]:.2f} m up")
    print(f"    pipeline {best / m * 1e3:.2f} ms/frame = {m / best:.0f} frames/s "
          f"(detect x2 {det_best / m * 1e3:.2f} ms, associate + triangulate + filter + project "
          f"{(best - det_best) / m * 1e3:.2f} ms)")
    print(f"    CPU time {cpu_best / m * 1e3:.2f} ms/frame = {m / cpu_best:.0f} frames/s of one core (detect x2 "
          f"{cpu_det / m * 1e3:.2f} ms, the rest {(cpu_best - cpu_det) / m * 1e3:.2f} ms): the figure to read "
          f"when other work shares the cores (load average {os.getloadavg()[0]:.1f} at the end)")
    print(f"    markers seen in both images {seen:.1f} of {s.n} a frame (the rest hidden behind nearer ones "
          f"from above); RMS position error {err * 1e3:.1f} mm (law at 0.5 px, 4 m: "
          f"{depth_sigma(4.0, 0.5, rig.left.intrinsics.fx, rig.baseline) * 1e3:.0f} mm)")



# ---------------------------------------------------------------------------------------------- (c)
def arm_estimation(sigma: float, q: float = 1.0) -> dict[str, float]:
    """The T2D1 arm's deployment (assets/t2d1_deploy.json, perfect state feedback: the true motion) seen at 100
    frames/s by the rig the camera loop frames on it (the start and the objectives' targets, ~9 m up), the fast
    measurement model, tracked open loop: the same figures as (a), after the first 0.5 s."""
    from structures.control import Controller
    from structures.dynamics import Dynamics
    from structures.simulate import simulate
    from structures.vision.feedback import CameraSettings, manoeuvre

    sc = load_scenario(ASSETS / "t2d1_deploy.json")
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    s = sc.structure
    ctrl = Controller(Dynamics(s), sc.control_spec)
    rig = CameraSettings().rig_for(manoeuvre(s.N, ctrl.reference_nodes, sc.duration))
    tracker = Tracker(s, rig, TrackerSettings(sigma_px=sigma, process_noise=q, gate_px=30.0))
    return tracked_errors(s, rig, tracker, zip(traj.t, traj.N, traj.Nd), sigma)


def table_c() -> None:
    print("(c) T2D1 arm deploying (x 1 -> 7 m in 3 s, up to 3.1 m/s), the loop's framed rig, 100 frames/s, open loop")
    print(f"{'sigma px':>8} {'q':>5} {'law mm':>7} {'raw z mm':>8} {'raw mm':>7} {'filtered mm':>11} "
          f"{'vel mm/s':>8}")
    for sigma in (0.1, 0.5, 1.0):
        for q in (1.0, 100.0):
            r = arm_estimation(sigma, q)
            print(f"{sigma:8.2f} {q:5.0f} {r['law'] * 1e3:7.2f} {r['raw_z'] * 1e3:8.2f} {r['raw'] * 1e3:7.2f} "
                  f"{r['est'] * 1e3:11.2f} {r['vel'] * 1e3:8.1f}")
    print(f"(free nodes' mean depth {r['z']:.2f} m)")

if __name__ == "__main__":
    table_a()
    print()
    table_b()
    print()
    table_c()
