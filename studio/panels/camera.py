"""Camera panel: the stereo testbed of Sec. 5.2.1 (Fig. 5.2), two cameras above the design whose estimate of
the nodes the controller sees instead of the exact state.

- "camera feedback": the scenario's ``camera`` section (:class:`structures.vision.feedback.CameraSettings`)
  on or off, written through the session as one undoable step, exactly as a file holds it (what the studio
  saves, ``tensegrity simulate`` runs the same); the rig's settings: frame rate (Hz), latency (ms), pixel
  noise (px), baseline and height above the design (m), with what one frame's depth is worth on that rig
  (the stereo depth-error law at the nearest and farthest node). While feedback is off the fields still place
  the cameras drawn and the images shown (a draft the box then writes).
- The cameras as frusta in the scene (:class:`studio.camera_view.CameraOverlay`), and "show camera images":
  what each camera sees of the frame shown (the TRUE state, rendered by :mod:`structures.vision.images`)
  with the markers :mod:`structures.vision.detection` finds there circled, redrawn from the refresher (a few
  times a second, never from the simulation or playback threads) when the frame changes.
- The run's estimate (its ``N_estimate``, what the controller saw) as hollow blue spheres around the true
  nodes during playback, and the frame's estimation error as a line ("estimate at t = 1.20 s: error rms
  0.410 mm, max 1.20 mm (n3) · 9 of 9 markers seen").

Every label a person reads is 1-based (n1..); the section's fields are SI (s, m, px) as the file holds them.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np
import viser

from structures.model import Structure, StructureError
from structures.vision.cameras import StereoRig
from structures.vision.feedback import CameraSettings, RigSettings

from .. import camera_view
from ..camera_view import CAMERA_NAMES, CameraOverlay
from ..text import md_text
from . import Context

MS_PER_S = 1000.0
#: the section's fields the panel edits as numbers: (handle name, the section's field, units shown per SI unit)
FIELDS = (("rate", "rate_hz", 1.0), ("latency", "latency_s", MS_PER_S), ("noise", "noise_px", 1.0))
BLANK = np.zeros((9, 16, 3), np.uint8)  # an image handle's content before the first render
#: m: a height shown that differs from the framed rig's by less than this is not the user's (no ``rig.height``)
SAME_HEIGHT = 1e-6


# ============================================================================ pure parts
def start_nodes(structure: Structure, run: dict[str, Any]) -> np.ndarray:
    """(3, n) m: where the scenario's run starts (its initial nodes, else the reference shape): what the
    run's rig is framed on (:class:`structures.vision.feedback.CameraObserver`)."""
    N0 = run.get("initial_nodes")
    return np.asarray(structure.N if N0 is None else N0, dtype=float)


def framed_points(structure: Structure, run: dict[str, Any], control: dict[str, Any] | None) -> np.ndarray:
    """(3, m) m what a framed rig sees over the scenario's run: its start and where the objectives send the
    nodes (:func:`structures.vision.feedback.manoeuvre`, as the run's own camera is framed by
    ``structures.simulate.camera_observer``); the start alone without objectives or with objectives that do
    not build (the run says why)."""
    N0 = start_nodes(structure, run)
    if not (control or {}).get("objectives"):
        return N0
    from structures import formats
    from structures.control import Controller
    from structures.dynamics import Dynamics
    from structures.vision.feedback import manoeuvre

    try:
        spec = formats.control_from_dict(control, structure, initial_nodes=N0)
        ctrl = Controller(Dynamics(structure), spec)
    except StructureError:
        return N0
    return manoeuvre(N0, ctrl.reference_nodes, float(run.get("duration") or 0.0))


def _framed(panel: "CameraPanel", session) -> np.ndarray:
    """:func:`framed_points` of the session's scenario, made once per design, start, objectives and duration."""
    with session.lock:
        s, run, control = session.structure, session.run_settings, session.control
        key = (s, run.get("initial_nodes"), control, float(run.get("duration") or 0.0))
    if not _same_key(key, panel.frame_key):
        panel.frame = framed_points(s, run, control)
        panel.frame_key = key
    return panel.frame


def rig_height(rig: StereoRig, N0: np.ndarray) -> float:
    """m: the rig's height above the highest start node (the section's ``rig.height``)."""
    return float(rig.left.center[2] - np.max(N0[2]))


def shown_values(settings: CameraSettings, rig: StereoRig, N0: np.ndarray) -> dict[str, float]:
    """What the panel's fields show for ``settings`` and the rig it makes over the start nodes N0 (3, n):
    rate (Hz), latency (ms), noise (px), baseline (m) and the rig's height above the start's top (m)."""
    out = {name: round(float(getattr(settings, field)) * per, 9) for name, field, per in FIELDS}
    out["baseline"] = round(rig.baseline, 9)
    out["height"] = round(rig_height(rig, N0), 9)
    return out


def edited_settings(settings: CameraSettings, values: dict[str, float], N0: np.ndarray) -> CameraSettings:
    """``settings`` with the panel's fields (``values`` in the units shown) written into the section: rate,
    latency, noise and ``images`` (if given) as they are, baseline into its ``rig``, and the height into
    ``rig.height`` only when it differs from the height the section frames over the start nodes N0 (3, n) (so
    a rig framed on the structure stays framed). StructureError (naming the field: "camera.rate_hz: ...") for a value the section
    refuses."""
    rig = settings.rig or RigSettings()
    framed = rig_height(settings.rig_for(N0), N0)
    height = rig.height if abs(float(values["height"]) - framed) <= SAME_HEIGHT else float(values["height"])
    fields: dict[str, Any] = {field: float(values[name]) / per for name, field, per in FIELDS}
    if "images" in values:
        fields["images"] = bool(values["images"])
    new_rig = dataclasses.replace(rig, baseline=float(values["baseline"]), height=height)
    return dataclasses.replace(settings, rig=None if new_rig == RigSettings() else new_rig, **fields)


def frame_estimate(live: Any, k: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(N_estimate (3, n) m, seen (n,) bool) of run sample ``k``: what the controller saw at that sample and
    which markers its estimate had matched in both images (the run's record,
    :class:`structures.simulate.LiveRun`), or None for a run without camera feedback or a sample not
    recorded yet (the lists grow; ``t`` last)."""
    if live is None or getattr(live, "observer", None) is None or not 0 <= k < len(live.t):
        return None
    return live.N_estimate[k], live.seen[k]


# ============================================================================ the panel
@dataclasses.dataclass
class CameraPanel:
    """The panel's handles, its scene objects and what it follows."""

    feedback: viser.GuiCheckboxHandle
    rate: viser.GuiNumberHandle
    latency: viser.GuiNumberHandle
    noise: viser.GuiNumberHandle
    render: viser.GuiCheckboxHandle
    baseline: viser.GuiNumberHandle
    height: viser.GuiNumberHandle
    depth: viser.GuiMarkdownHandle
    show_cameras: viser.GuiCheckboxHandle
    show_images: viser.GuiCheckboxHandle
    images: tuple[viser.GuiImageHandle, viser.GuiImageHandle]
    detections: viser.GuiMarkdownHandle
    error: viser.GuiMarkdownHandle
    overlay: CameraOverlay
    #: the settings the fields edit while the scenario has no camera section (feedback off)
    draft: CameraSettings = dataclasses.field(default_factory=CameraSettings)
    following: bool = False  # the panel is showing the session's settings: updates are not the user's
    rig_key: tuple[Any, ...] | None = None  # what the rig below was made for
    rig: StereoRig | None = None
    frame_key: tuple[Any, ...] | None = None  # what the points below were made for
    frame: np.ndarray | None = None  # (3, m) m: what a framed rig frames (framed_points)
    image_key: tuple[Any, ...] | None = None  # what the images shown were rendered from
    renders: int = 0  # how many times the images were rendered (tests read it)
    lost_for: Any = None  # the run whose lost camera loop was notified (once a run)
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


def build(ctx: Context) -> CameraPanel:
    """Build the Camera folder in the tab's GUI; returns its handles (tests read them)."""
    panel = _make_controls(ctx.gui, CameraOverlay(ctx.client.scene))
    _attach(panel, ctx.session)
    session = ctx.session
    session.design_listeners.append(lambda: _follow(panel, session))
    session.view.frame_listeners.append(lambda N: _draw_estimate(panel, session))
    ctx.refreshers.append(lambda: _refresh(panel, session))
    _follow(panel, session)
    return panel


def _make_controls(gui, overlay: CameraOverlay) -> CameraPanel:
    d = CameraSettings()
    with gui.add_folder("Camera", expand_by_default=False):
        gui.add_markdown("Two cameras above the design (Sec. 5.2.1, Fig. 5.2). With feedback on, the controller "
                         "sees their estimate of the nodes, not the exact state.")
        h: dict[str, Any] = dict(
            feedback=gui.add_checkbox("camera feedback", False,
                                      hint="the scenario's camera section: the run's controller sees the estimate"),
            rate=gui.add_number("frame rate (Hz)", d.rate_hz, min=0.1, step=10.0),
            latency=gui.add_number("latency (ms)", d.latency_s * MS_PER_S, min=0.0, step=5.0,
                                   hint="from a frame's exposure until its estimate reaches the controller"),
            noise=gui.add_number("pixel noise (px)", d.noise_px, min=0.0, step=0.1,
                                 hint="the estimator's measurement sigma; without rendered images also the "
                                      "noise added to the true projections"),
            render=gui.add_checkbox("render images", d.images,
                                    hint="on: markers rendered and detected (occlusion, blur); off: the true "
                                         "projections plus pixel noise (fast)"),
            baseline=gui.add_number("baseline (m)", RigSettings().baseline, min=1e-3, step=0.05,
                                    hint="between the two lenses"),
            height=gui.add_number("height above the design (m)", 1.0, min=1e-3, step=0.1,
                                  hint="the cameras above the design's highest node at the start"),
            depth=gui.add_markdown(""),  # the depth-error law's figure for this rig (camera_view.depth_text)
            show_cameras=gui.add_checkbox("show cameras without feedback", False,
                                          hint="the two frusta in the scene (always drawn while feedback is on, "
                                               "and while the images are shown)"),
            show_images=gui.add_checkbox("show camera images", False,
                                         hint="what each camera sees of the frame shown, detected markers circled"),
        )
        h["images"] = tuple(gui.add_image(BLANK, label=f"{name} camera", format="jpeg", visible=False)
                            for name in CAMERA_NAMES)
        h.update(detections=gui.add_markdown(""), error=gui.add_markdown(""))
    return CameraPanel(overlay=overlay, **h)


def _attach(panel: CameraPanel, session) -> None:
    @panel.feedback.on_update
    def _(_) -> None:
        if not panel.following:
            _write(panel, session, on=bool(panel.feedback.value))

    def edited(_) -> None:
        if panel.following:
            return
        if session.run_settings.get("camera") is not None:
            _write(panel, session, on=True)
            return
        try:  # feedback off: the draft places the cameras drawn and the images shown
            panel.draft = edited_settings(panel.draft, _values(panel), _framed(panel, session))
        except StructureError as exc:
            session.notify("camera: refused", str(exc), True)
        _follow(panel, session)

    for handle in (panel.rate, panel.latency, panel.noise, panel.render, panel.baseline, panel.height):
        handle.on_update(edited)
    for box in (panel.show_cameras, panel.show_images):
        box.on_update(lambda _: _follow(panel, session))


def _values(panel: CameraPanel) -> dict[str, float]:
    out = {name: float(getattr(panel, name).value) for name in ("rate", "latency", "noise", "baseline", "height")}
    return out | {"images": bool(panel.render.value)}


def _write(panel: CameraPanel, session, on: bool) -> None:
    """Camera feedback on (the section written from the fields) or off (the section removed), one undoable
    step through the session; refused, with the reason, without objectives (the camera acts through the
    controller) or for a value the section refuses (naming its field): the fields go back to the session's."""
    with session.lock:
        current = session.run_settings.get("camera")
        has_objectives = bool((session.control or {}).get("objectives"))
    settings, N0 = None, _framed(panel, session)
    if on:
        try:
            if not has_objectives:
                raise StructureError("camera feedback acts through the controller: add an objective first (a run "
                                     "without one is a free response), or load a scenario that has one — the "
                                     "triplex's: assets/triplex_height.json, assets/triplex_twist.json")
            settings = edited_settings(current or panel.draft, _values(panel), N0)
        except StructureError as exc:
            session.notify("camera feedback: refused", str(exc), True)
            _follow(panel, session)
            return
    elif current is not None:
        panel.draft = current  # off keeps what was set, for the box's next tick
    if not session.set_run_fields({"camera": settings}, "camera feedback"):
        _follow(panel, session)


def _same_key(a: tuple[Any, ...], b: tuple[Any, ...] | None) -> bool:
    """Whether two cache keys are the same: designs, arrays, rigs and runs by identity (their == compares
    arrays), settings and bytes by value."""
    if b is None or len(a) != len(b):
        return False
    by_value = (CameraSettings, bytes, int, float, str)
    return all(x == y if isinstance(x, by_value) and isinstance(y, by_value) else x is y for x, y in zip(a, b))


def _settings(panel: CameraPanel, session) -> CameraSettings:
    """The camera settings in force: the scenario's section, else the panel's draft."""
    return session.run_settings.get("camera") or panel.draft


def _rig(panel: CameraPanel, session) -> tuple[StereoRig, np.ndarray]:
    """(the true rig, the points (3, m) m it is framed on: :func:`framed_points`) of the frame shown: the run's
    own when a run with camera feedback of the current design is shown, else the one the settings in force
    make over the scenario's manoeuvre (made once per design, start, objectives and settings)."""
    with session.lock:
        s, live = session.structure, session.live
        observer = getattr(live, "observer", None) if live is not None and live.dyn.structure is s else None
        settings = _settings(panel, session)
    frame = _framed(panel, session)
    key = (s, settings, frame, observer)
    if not _same_key(key, panel.rig_key):
        panel.rig = observer.rig if observer is not None else settings.rig_for(frame)
        panel.rig_key = key
    return panel.rig, frame


def _follow(panel: CameraPanel, session) -> None:
    """Show the session's camera settings (after any change: this panel's, an undo, a file) and the rig."""
    with session.lock, panel.lock:  # in this order always: a design listener runs under the session's lock
        on = session.run_settings.get("camera") is not None
        rig, N0 = _rig(panel, session)
        panel.following = True  # viser calls on_update for the server's own sets too
        try:
            panel.feedback.value = on
            settings = _settings(panel, session)
            for name, value in shown_values(settings, rig, N0).items():
                getattr(panel, name).value = value
            panel.render.value = settings.images
        finally:
            panel.following = False
        panel.depth.content = md_text(camera_view.depth_text(rig, N0, settings.noise_px))
        shown = on or bool(panel.show_cameras.value) or bool(panel.show_images.value)
        panel.overlay.show_rig(rig if shown else None, camera_view.frustum_size(rig, N0))
        for image in panel.images:
            image.visible = bool(panel.show_images.value)
        panel.detections.visible = bool(panel.show_images.value)
        panel.image_key = None  # the next refresh renders the images for the settings now in force


# ---------------------------------------------------------------------------- per frame
def _shown_frame(session) -> tuple[Structure, np.ndarray, int, Any]:
    """(design, nodes (3, n) m as drawn, run sample index or -1 at rest, the run) of the frame shown."""
    with session.lock:
        s, live = session.structure, session.live
        N = session.view.N if session.view.N is not None else s.N
        k = session.frame_index() if live is not None and live.dyn.structure is s else -1
    return s, np.array(N, dtype=float), k, live


def _draw_estimate(panel: CameraPanel, session) -> None:
    """The run's estimate at the frame shown as hollow blue spheres (from every frame drawn: positions only)."""
    s, _, k, live = _shown_frame(session)
    est = frame_estimate(live, k)
    sizes = session.view.sizes
    radius = camera_view.estimate_radius(s, sizes.node) if sizes is not None else 0.01
    panel.overlay.show_estimate(None if est is None else est[0], radius)


def estimate_line(session, s: Structure, N: np.ndarray, k: int, live: Any) -> str:
    """The folder's line about the frame's estimate: its error against the truth N (3, n) (free nodes), or
    why there is none (no camera feedback in the run shown; feedback on but the run is a free response)."""
    est = frame_estimate(live, k)
    if est is not None:
        err = camera_view.frame_error(N, est[0], est[1], free=~np.asarray(s.pinned_mask))
        return camera_view.error_text(err, s.labels, float(live.t[k]))
    if session.run_settings.get("camera") is not None and not session.run_settings.get("closed_loop", True):
        return "camera feedback is on, but the run is a free response: no controller sees the estimate"
    if live is None:
        return "estimate: shown once a run with camera feedback plays" if session.run_settings.get("camera") \
            else ""
    return camera_view.error_text(None, s.labels)


def lost_text(s: Structure, live: Any) -> str | None:
    """Why a run with camera feedback ended early, in words ("camera loop lost: the run diverged at t = 0.73 s
    while the controller acted on an estimate 2.47 m off (n16), 0 of 29 markers seen ..."), from its last
    sample; None for a run without camera feedback or one that did not diverge."""
    if live is None or getattr(live, "observer", None) is None or live.dyn.structure is not s or \
            not str(live.status).startswith("diverged"):
        return None
    k = min(len(live.t), len(live.N_samples), len(live.N_estimate), len(live.seen)) - 1
    err = None if k < 0 else camera_view.frame_error(live.N_samples[k], live.N_estimate[k], live.seen[k],
                                                     free=~np.asarray(s.pinned_mask))
    if err is None:
        return None
    return (f"camera loop lost: the run diverged at t = {float(live.t[k]):.2f} s while the controller acted on "
            f"an estimate {camera_view.length_text(err.max)} off ({s.labels[err.worst]}), {err.seen} of {err.n} "
            f"markers seen: the camera's error (one frame's depth error above; the filter's lag on a fast "
            f"manoeuvre) is more than this controller tolerates")


def _refresh(panel: CameraPanel, session) -> None:
    """Read-outs: the frame's estimation error (and, once, a notification when the camera loop was lost), and
    the camera images when shown and the frame changed."""
    s, N, k, live = _shown_frame(session)
    lost = lost_text(s, live)
    line = md_text(estimate_line(session, s, N, k, live))
    panel.error.content = line if lost is None else f"{line}\n\n{md_text(lost)}"  # two inert paragraphs
    if lost is not None and panel.lost_for is not live:
        panel.lost_for = live
        session.notify("camera loop lost", lost, True)
    if panel.show_images.value:
        _refresh_images(panel, session, s, N, k, live)


def _refresh_images(panel: CameraPanel, session, s: Structure, N: np.ndarray, k: int, live: Any) -> None:
    """Render both cameras' images of the frame's true state N (3, n), circle the detections and cross the
    run's estimate (sample ``k`` of ``live``) where the camera sees it; only when the frame, the design or the
    settings changed."""
    rig, _ = _rig(panel, session)
    settings = _settings(panel, session)
    key = (s, settings, rig, k, N.tobytes())
    if _same_key(key, panel.image_key):
        return
    views = camera_view.camera_views(rig, s, N, settings.style, settings.seed, max(k, 0))
    est = frame_estimate(live, k)
    for handle, cam, (image, found) in zip(panel.images, rig.cameras, views):
        handle.image = camera_view.camera_thumbnail(image, found, estimated=None if est is None else
                                                    cam.project(est[0])[0])
    panel.detections.content = md_text(" · ".join(
        f"{name}: {len(found)} of {s.n} markers detected" for name, (_, found) in zip(CAMERA_NAMES, views)))
    panel.image_key = key
    panel.renders += 1
