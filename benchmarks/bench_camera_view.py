"""What the studio's camera view (studio/camera_view.py, the Camera folder) costs the server: one refresh of
the two camera images (render both views of the frame's true state, detect the markers, shrink to the
panel's thumbnails with the detections circled and the estimate crossed) and one frame of the estimate's
markers (the playback thread's share, 30 frames a second).

Run: ``python benchmarks/bench_camera_view.py`` (~10 s). Cases: the triplex (6 markers, assets/triplex_height.json)
and the T2D1 arm (29 markers), the default camera section (1280 x 720, rig framed on the design). The images
are redrawn from the refresher (5 Hz) only when the frame changes, so a refresh's cost over 200 ms is the
share of one thread the images take; no test asserts a time.
"""

from __future__ import annotations

import contextlib
import io
import time
from pathlib import Path

import numpy as np
import viser

from structures import formats, presets
from structures.vision.feedback import CameraSettings
from studio import camera_view
from studio.panels.camera import start_nodes
from studio.scene import member_sizes

ASSETS = Path(__file__).resolve().parent.parent / "assets"
REFRESH_S = 0.2  # the studio's refresher: 5 Hz


def best_ms(f, repeats: int = 20) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best * 1e3


def case(name: str, s, run: dict) -> None:
    settings = CameraSettings()
    N0 = start_nodes(s, run)
    rig = settings.rig_for(N0)
    est = N0 + 1e-3

    def refresh() -> None:
        views = camera_view.camera_views(rig, s, N0, settings.style, settings.seed, 1)
        for cam, (image, found) in zip(rig.cameras, views):
            camera_view.camera_thumbnail(image, found, estimated=cam.project(est)[0])

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        overlay = camera_view.CameraOverlay(server.scene)
        r = camera_view.estimate_radius(s, member_sizes(s).node)
        overlay.show_estimate(est, r)
        frame = best_ms(lambda: overlay.show_estimate(est + 1e-4 * np.random.rand(*est.shape), r), 200)
    finally:
        with contextlib.redirect_stdout(io.StringIO()):  # viser's "server stopped"
            server.stop()
    ms = best_ms(refresh)
    print(f"{name}: {s.n} markers; images refresh {ms:.1f} ms ({ms / (REFRESH_S * 1e3) * 100:.0f} % of a "
          f"thread at 5 Hz); estimate markers {frame:.3f} ms a frame")


def main() -> None:
    sc = formats.load_any(ASSETS / "triplex_height.json")
    case("triplex", sc.structure, {"initial_nodes": sc.initial_nodes})
    case("t2d1-arm", presets.build("t2d1-arm"), {})


if __name__ == "__main__":
    main()
