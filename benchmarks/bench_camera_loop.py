"""The closed loop on the stereo camera's estimate (issue 15, Sec. 5.2.1): tracking error with camera feedback
against perfect state feedback, as the exposure-to-estimate latency (0, 10, 20, 50 ms) and the frame rate
(30, 60, 120 Hz) vary.

Run: ``python benchmarks/bench_camera_loop.py`` (~3 min; ``--quick``: the 60 Hz / 20 ms case only). Cases:

* the triplex's height control (assets/triplex_height.json, Fig. 5.1, the rig of Fig. 5.2 above it: the
  defaults, two 1280 x 720 cameras, f = 1000 px, b = 0.25 m, framed by ``rig_for``) with the whole chain
  (``images`` true: rendered images with sensor noise and blur, marker detection, association,
  triangulation, the filter and the bar-length projection), and with the fast model (true projections plus
  Gaussian noise of 0.5 px, the issue's figure, no images);
* the T2D1 arm's deployment (assets/t2d1_deploy.json, 29 markers, x from 1 to 7 m at up to 3.1 m/s) with
  the fast model (0 px: latency and rate alone, and 0.1 px), the rig 9 m above the middle of the deployment
  (:data:`ARM_RIG`: the default rig framed on the stowed arm loses it as it deploys) and the filter tuned for
  the fast manoeuvre (process noise 100 m^2/s^3, gate 30 px).

First the detector's own pixel error on the triplex's renders (the style used below; the estimator's
``noise_px`` is set to it): detected centres against the true projections, 200 renders.

Columns: ``track`` the RMS over the run of the position objectives' error |N - Ybar| (mm; as
bench_avoidance.py); ``x perfect`` that over perfect state feedback's; ``hold`` the same over the run's last
second (the reference held: what the camera's noise leaves); ``est`` the RMS error of the state
the controller saw (latency and prediction included, free nodes), mm; ``vel`` its velocity's RMS error,
mm/s; ``frames`` fed to the estimator; ``wall`` s. Goal (issue 15): 60 Hz with 20 ms latency within 2x the
perfect feedback's tracking error on the triplex.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from structures.formats import scenario_from_dict
from structures.simulate import Trajectory, simulate

ASSETS = Path(__file__).resolve().parent.parent / "assets"
LATENCIES_S = (0.0, 0.01, 0.02, 0.05)
RATES_HZ = (30.0, 60.0, 120.0)
#: the lab camera of the images cases: 2 grey levels of sensor noise, 0.7 px of blur (defocus)
STYLE = {"noise": 2.0, "blur_px": 0.7}
#: the arm's camera: sees the whole deployment (x 0..7 m) from 9 m above its middle; a fast manoeuvre's filter
ARM_RIG = {"rig": {"height": 9.0, "target": [3.5, 0.0, 1.0]}, "process_noise": 100.0, "gate_px": 30.0}


def scenario(name: str, camera: dict | None):
    d = json.loads((ASSETS / f"{name}.json").read_text())
    if camera is not None:
        d["camera"] = camera
    return scenario_from_dict(d, ASSETS, source=name)


def track_mm(traj: Trajectory, last_s: float | None = None) -> float:
    """RMS over the run (or its last ``last_s`` s) of the position objectives' error |N - Ybar| (coordinates
    no objective sets: 0), mm."""
    keep = slice(None) if last_s is None else traj.t >= traj.t[-1] - last_s
    ref = traj.extra["reference"][keep]
    err = np.where(np.isnan(ref), 0.0, traj.N[keep] - np.nan_to_num(ref))
    return float(np.sqrt(np.mean(np.sum(err * err, axis=1)))) * 1e3


def run(name: str, camera: dict | None) -> dict[str, float]:
    sc = scenario(name, camera)
    t0 = time.perf_counter()
    traj = simulate(sc.structure, **sc.simulate_kwargs())
    out = {"wall": time.perf_counter() - t0, "track": track_mm(traj), "hold": track_mm(traj, 1.0),
           "status": traj.status}
    if camera is not None:
        e, free = traj.extra, ~sc.structure.pinned_mask
        out["est"] = float(np.sqrt(np.mean(np.linalg.norm(e["N_estimate"] - traj.N, axis=1)[:, free] ** 2))) * 1e3
        out["vel"] = float(np.sqrt(np.mean(np.linalg.norm(e["Nd_estimate"] - traj.Nd, axis=1)[:, free] ** 2))) * 1e3
        out["frames"] = len(e["frame_times"])
    return out


def detector_px(renders: int = 200) -> float:
    """RMS pixel error (each of u, v) of the detected marker centres on renders of the triplex at its start
    with :data:`STYLE`, against the true projections (matched by nearest)."""
    from structures.vision.detection import detect_markers
    from structures.vision.feedback import CameraSettings
    from structures.vision.images import MarkerStyle, render_view

    sc = scenario("triplex_height", {})
    cam = CameraSettings().rig_for(sc.start_nodes).left
    uv, _ = cam.project(sc.start_nodes)
    rng, errs = np.random.default_rng(1), []
    for _ in range(renders):
        det = detect_markers(render_view(cam, sc.structure, sc.start_nodes, MarkerStyle(**STYLE), rng))
        d = np.linalg.norm(uv[:, None] - det[None], axis=2)
        errs.append((det[d.argmin(axis=1)] - uv).ravel())
    return float(np.sqrt(np.mean(np.concatenate(errs) ** 2)))


def table(name: str, title: str, camera: dict, quick: bool, seeds: int = 1) -> None:
    perfect = run(name, None)
    print(f"\n{title}\nperfect state feedback: track {perfect['track']:.4f} mm, hold {perfect['hold']:.4f} mm "
          f"({perfect['wall']:.2f} s)")
    print(f"{'rate':>6} {'latency':>8} {'track mm':>9} {'x perfect':>9} {'hold mm':>8} {'est mm':>8} {'vel mm/s':>9} "
          f"{'frames':>6} {'wall s':>7}  status")
    grid = [(60.0, 0.02)] if quick else [(r, l) for r in RATES_HZ for l in LATENCIES_S]
    for rate, latency in grid:
        c = run(name, {**camera, "rate_hz": rate, "latency_s": latency})
        print(f"{rate:6.0f} {1e3 * latency:6.0f}ms {c['track']:9.4f} {c['track'] / perfect['track']:8.2f}x "
              f"{c['hold']:8.4f} {c['est']:8.4f} {c['vel']:9.3f} {c['frames']:6d} {c['wall']:7.2f}  {c['status']}")
    if seeds > 1:  # the goal's case over the noise's seeds: the spread of one figure
        ratios = [run(name, {**camera, "rate_hz": 60.0, "latency_s": 0.02, "seed": k})["track"] / perfect["track"]
                  for k in range(seeds)]
        print(f"60 Hz, 20 ms over seeds 0..{seeds - 1}: {min(ratios):.2f}x .. {max(ratios):.2f}x perfect")


class _NoisyState:
    """What the controller sees in :func:`tolerance`: the true state plus white Gaussian noise (sigma_p m on
    positions, sigma_v m/s on velocities, each free node and axis, every step), projected onto the bars (as the
    estimator projects its estimate) — no camera: an independent probe of how much state error the
    controller itself tolerates (LiveRun's observer hook)."""

    def __init__(self, dyn, sigma_p: float, sigma_v: float, seed: int = 0):
        self.dyn, self.sigma = dyn, (sigma_p, sigma_v)
        self.rng = np.random.default_rng(seed)
        self.free = ~dyn.structure.pinned_mask
        self.seen = np.ones(dyn.structure.n, dtype=bool)

    def observe(self, t, N, Nd):
        from structures.integrate import project_state

        N, Nd = N.copy(), Nd.copy()
        for A, sigma in zip((N, Nd), self.sigma):
            A[:, self.free] += self.rng.normal(0.0, sigma, A[:, self.free].shape)
        N, Nd, _ = project_state(self.dyn, N, Nd)
        return N, Nd

    def control_due(self, t) -> bool:
        return True


def tolerance(name: str, cases: tuple[tuple[float, float], ...]) -> None:
    """The scenario's closed loop with the controller reading the state plus white noise (:class:`_NoisyState`):
    outcome and tracking error per (sigma_p m, sigma_v m/s)."""
    from structures.control import Controller
    from structures.dynamics import Dynamics
    from structures.simulate import LiveRun

    sc = scenario(name, None)
    steps = int(round(sc.duration / sc.dt))
    print(f"\n{name}: the controller reading the state plus white noise (projected onto the bars), no camera")
    print(f"{'sigma_p mm':>10} {'sigma_v mm/s':>12} {'track mm':>9} {'gamma max N/m':>13}  status")
    for sp, sv in cases:
        dyn = Dynamics(sc.structure, W=sc.external_forces, gravity=sc.gravity)
        live = LiveRun(dyn, Controller(dyn, sc.control_spec), sc.start_nodes, np.zeros((3, sc.structure.n)), sc.dt,
                       horizon=steps, observer=_NoisyState(dyn, sp, sv))
        live.advance(steps)
        ref, N = np.array(live.reference), np.array(live.N_samples)
        err = np.where(np.isnan(ref), 0.0, N - np.nan_to_num(ref))
        track = float(np.sqrt(np.mean(np.sum(err * err, axis=1)))) * 1e3
        print(f"{sp * 1e3:10.3g} {sv * 1e3:12.3g} {track:9.4f} {np.nanmax(np.abs(live.gamma)):13.3g}  "
              f"{live.status} at t = {live.steps * sc.dt:.2f} s")


def main() -> None:
    quick = "--quick" in sys.argv[1:]
    simulate(scenario("triplex_height", None).structure, duration=0.02, dt=0.01)  # compile before the clock
    px = detector_px(50 if quick else 200)
    print(f"detector on the triplex's renders (style {STYLE}): {px:.3f} px RMS per coordinate")
    noise = round(max(px, 0.01), 3)
    table("triplex_height", f"triplex height control, images (render + detect), estimator noise_px {noise}",
          {"images": True, "style": STYLE, "noise_px": noise}, quick, 1 if quick else 4)
    table("triplex_height", "triplex height control, fast model: 0.5 px Gaussian noise",
          {"images": False, "noise_px": 0.5}, quick, 1 if quick else 8)
    for noise_px in (0.0, 0.1):
        table("t2d1_deploy", f"T2D1 arm deployment, fast model: {noise_px} px Gaussian noise, rig 9 m above",
              {"images": False, "noise_px": noise_px, **ARM_RIG}, quick)
    for name, probe in (("triplex_height", ((1e-4, 0.0), (1e-4, 1e-3), (1e-4, 1e-2), (1e-3, 0.0))),
                        ("t2d1_deploy", ((1e-3, 0.0), (1e-3, 1e-3), (1e-3, 1e-2), (1e-3, 3e-2), (1e-3, 1e-1)))):
        tolerance(name, probe[:2] if quick else probe)


if __name__ == "__main__":
    main()
