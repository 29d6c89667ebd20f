"""Compose panel: T- and D-iterate the selected bars (thesis Fig. 4.1 / Fig. 4.2, :mod:`structures.compose`)
with a preview ghost before applying, and the design's recipe listed step by step, a step removable.

Every iteration is a recipe step: applying one to a design without a recipe starts one whose base is the
current structure, so that a step can later be removed and the design rebuilt
(:func:`structures.compose.build_recipe`). The physics is all in ``structures``; this module draws and asks.
"""

from __future__ import annotations

import dataclasses
import threading
from typing import Any

import numpy as np

from structures import compose, formats
from structures.model import Structure, StructureError

from ..scene import viser_rgb
from . import Context
from .structure import LatestBuilder

__all__ = ["build", "step_text", "recipe_markdown", "recipe_of", "live_recipe", "recipe_for", "iterate",
           "iteration_step", "ghost_segments", "bar_labels", "Preview", "PREVIEW"]

PREVIEW = "/compose/preview"  # the ghost's scene objects live under this name
#: the ghost's colours: magenta, apart from the objectives' orange targets, the amber selection, red pins
#: and the strings' viridis
PREVIEW_BARS = np.array([230, 30, 160], dtype=np.uint8)
PREVIEW_STRINGS = np.array([240, 140, 205], dtype=np.uint8)
PREVIEW_BAR_WIDTH = 2.5  # px
PREVIEW_STRING_WIDTH = 1.0  # px
NO_STEP = "-"
OP_NAMES = {"T": "T-iterate", "D": "D-iterate", "S": "add strings"}


# ============================================================================ pure helpers (no GUI)
def bar_labels(bars: list[int]) -> str:
    """0-based bar indices as the thesis's labels: ``[0, 2]`` -> ``"b1, b3"``."""
    return ", ".join(f"b{i + 1}" for i in bars)


def _selection_text(bars: Any) -> str:
    """A recipe step's bar selection in words (1-based labels)."""
    if isinstance(bars, str) and bars == "all":
        return "all bars"
    if isinstance(bars, dict):
        return f"the {bars.get('role')} bars of step {int(bars.get('step', -1)) + 1}"
    try:
        return bar_labels([int(i) for i in bars])
    except (TypeError, ValueError):
        return str(bars)


def step_text(j: int, step: compose.Step) -> str:
    """One recipe step as the panel lists it, e.g. ``"1. T on b1 (alpha_T 45)"`` (``j`` 0-based)."""
    p = step.params
    if step.op == "S":
        pairs = ", ".join(f"n{a + 1}-n{b + 1}" for a, b in p.get("pairs", []))
        return f"{j + 1}. strings {pairs}"
    knobs = [f"{k} {float(p[k]):g}" for k in ("alpha_T", "vertical", "alpha_D") if p.get(k) is not None]
    return f"{j + 1}. {step.op} on {_selection_text(step.bars)}" + (f" ({', '.join(knobs)})" if knobs else "")


def recipe_of(s: Structure) -> compose.Recipe | None:
    """The design's recipe (``meta["recipe"]``), or None when it has none or a broken one."""
    d = s.meta.get("recipe")
    if d is None:
        return None
    try:
        return compose.Recipe.from_dict(d)
    except StructureError:
        return None


def recipe_markdown(recipe: compose.Recipe | None) -> str:
    """The recipe as a numbered markdown list (what the panel shows)."""
    if recipe is None:
        return "no recipe: an iteration applied here starts one (base: the current design)"
    if not recipe.steps:
        return "recipe: the base alone (no steps)"
    return "\n".join(step_text(j, st) for j, st in enumerate(recipe.steps))


def iteration_step(op: str, bars: list[int], angle: float, vertical: float, dim: int) -> compose.Step:
    """The recipe step of a T (``angle`` = alpha_T deg; ``vertical`` m, 0 = from the angle) or D (``angle`` =
    alpha_D deg) iteration of the 0-based ``bars``; new bars' masses scale with length (compose's default)."""
    if op == "T":
        params: dict[str, Any] = {"alpha_T": float(angle), "dim": dim}
        if vertical > 0:
            params["vertical"] = float(vertical)
    else:
        params = {"alpha_D": float(angle), "dim": dim}
    return compose.Step(op, sorted(int(i) for i in bars), params)


def _same_shape(a: Structure, b: Structure) -> bool:
    """Same nodes (to 1e-9 m), bars and strings: a recipe that rebuilds to ``b`` still describes ``a``."""
    return (a.N.shape == b.N.shape and np.array_equal(a.bars, b.bars) and np.array_equal(a.strings, b.strings)
            and np.allclose(a.N, b.N, atol=1e-9))


def live_recipe(s: Structure) -> compose.Recipe | None:
    """The design's recipe when it still rebuilds to the design (not edited by hand since), else None."""
    r = recipe_of(s)
    if r is None:
        return None
    try:
        return r if _same_shape(compose.build_recipe(r), s) else None
    except StructureError:
        return None


def recipe_for(s: Structure) -> compose.Recipe:
    """The recipe to extend with a new step: the design's own when it is live (:func:`live_recipe`), else a
    new one whose base is the design as it is (its stale recipe dropped)."""
    r = live_recipe(s)
    if r is not None:
        return r
    plain = s.replace(meta={k: v for k, v in s.meta.items() if k != "recipe"})
    return compose.Recipe({"structure": formats.structure_to_dict(plain)})


def iterate(s: Structure, step: compose.Step) -> Structure:
    """The design with ``step`` applied, as a recipe step (``meta["recipe"]`` extended; prestressed once at
    the end, Eq. 3.2): :func:`compose.t_iterate` / :func:`compose.d_iterate` through
    :func:`compose.build_recipe`. Raises StructureError naming the step and field."""
    return compose.build_recipe(recipe_for(s).append(step))


def ghost_segments(s: Structure) -> tuple[np.ndarray, np.ndarray]:
    """(beta, 2, 3) and (alpha, 2, 3) float32 end points (m) of a structure's bars and strings."""
    P = s.N.T
    return P[s.bars].astype(np.float32), P[s.strings].astype(np.float32)


# ============================================================================ panel state
@dataclasses.dataclass
class Preview:
    """A tab's preview: the iterated structure (None when none is shown), what it does, the design version it
    was computed on, and its scene handles. ``lock`` guards them (worker, refresher and listeners)."""

    result: Structure | None = None
    what: str = ""
    version: int = -1
    handles: list[Any] = dataclasses.field(default_factory=list)
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


def _clear_ghost(preview: Preview) -> None:
    with preview.lock:
        for h in preview.handles:
            h.remove()
        preview.handles, preview.result, preview.what, preview.version = [], None, "", -1


def _show_ghost(ctx: Context, preview: Preview, result: Structure, what: str) -> None:
    """Draw ``result`` as thin lines under :data:`PREVIEW` (the design itself untouched)."""
    bars, strings = ghost_segments(result)
    with preview.lock:
        _clear_ghost(preview)
        scene = ctx.client.scene
        for name, pts, colour, width in (("bars", bars, PREVIEW_BARS, PREVIEW_BAR_WIDTH),
                                         ("strings", strings, PREVIEW_STRINGS, PREVIEW_STRING_WIDTH)):
            if len(pts):
                preview.handles.append(scene.add_line_segments(
                    f"{PREVIEW}/{name}", pts, viser_rgb(np.tile(colour, (len(pts), 2, 1))), thickness=width,
                    thickness_units="screen"))
        preview.result, preview.what, preview.version = result, what, ctx.session.design_version


# ============================================================================ GUI
def build(ctx: Context) -> None:
    gui = ctx.gui
    with gui.add_folder("Compose"):
        gui.add_markdown("Iterate the selected bars: T (Fig. 4.1) or D (Fig. 4.2); preview, then apply.")
        fields = {"alpha_T": gui.add_number("T angle alpha_T (deg)", 45.0, min=0.1, max=89.9, step=0.1),
                  "vertical": gui.add_number("T vertical length (m, 0 = from the angle)", 0.0, min=0.0,
                                             step=0.01),
                  "alpha_D": gui.add_number("D angle alpha_D (deg)", 30.0, min=0.1, max=89.9, step=0.1)}
        buttons = {label: gui.add_button(label) for label in ("Preview T", "Preview D", "Apply", "Cancel")}
        status = gui.add_markdown("")
        recipe = gui.add_markdown(recipe_markdown(None))
        step = gui.add_dropdown("Recipe step", [NO_STEP])
        remove = gui.add_button("Remove step")
    preview = Preview()
    builder = _make_builder(ctx, preview, status)
    _bind_iteration(ctx, preview, builder, fields, buttons)
    _bind_recipe(ctx, recipe, step, remove)
    ctx.session.design_listeners.append(lambda: _clear_ghost(preview))  # a new design: the ghost is stale


def _make_builder(ctx: Context, preview: Preview, status) -> LatestBuilder:
    """The worker that computes previews off the GUI thread (the newest request only; stale ones dropped)."""
    session = ctx.session

    def make(params: dict) -> tuple[Structure, str]:
        return iterate(params["structure"], params["step"]), params["what"]

    def refused(message: str) -> None:
        session.notify("compose: refused", message, True)

    def show_status(text: str) -> None:
        status.content = text

    return LatestBuilder(session, make, lambda out: _show_ghost(ctx, preview, *out), show_status, refused,
                         debounce=0.0)


def _bind_iteration(ctx: Context, preview: Preview, builder: LatestBuilder, fields: dict, buttons: dict) -> None:
    session = ctx.session

    def ask(op: str) -> None:
        with session.lock:  # the design read and the request's design version in step
            s, bars = session.structure, sorted(session.selected_bars)
            if not bars:
                session.notify(f"preview {op}", f"select the bars to {OP_NAMES[op]} first (click them in the "
                               "scene)", True)
                return
            angle = float(fields["alpha_T" if op == "T" else "alpha_D"].value)
            st = iteration_step(op, bars, angle, float(fields["vertical"].value), 2 if s.planar else 3)
            what = f"{OP_NAMES[op]} {bar_labels(bars)}"
            builder.request({"structure": s, "step": st, "what": what}, what)

    buttons["Preview T"].on_click(lambda _: ask("T"))
    buttons["Preview D"].on_click(lambda _: ask("D"))
    buttons["Cancel"].on_click(lambda _: _clear_ghost(preview))

    @buttons["Apply"].on_click
    def _(_) -> None:
        with session.lock, preview.lock:
            result, what, version = preview.result, preview.what, preview.version
            if result is None or version != session.design_version:
                session.notify("apply", "nothing to apply: press Preview T or Preview D first", True)
                return
            session.edit(lambda s: result, what)  # validated, undoable; the design listener removes the ghost


def _bind_recipe(ctx: Context, markdown, step, remove) -> None:
    session = ctx.session
    shown: dict[str, Any] = {}

    def refresh() -> None:
        s = session.structure
        if shown.get("structure") is s:
            return
        shown["structure"] = s
        r = recipe_of(s)
        markdown.content = recipe_markdown(r)
        options = [NO_STEP] + [str(j + 1) for j in range(len(r.steps) if r else 0)]
        if list(step.options) != options:
            step.options = options

    @remove.on_click
    def _(_) -> None:
        with session.lock:
            s, version = session.structure, session.design_version
        r = recipe_of(s)
        if r is None or step.value == NO_STEP:
            session.notify("remove step", "pick a recipe step first (the design must have a recipe)", True)
            return
        j = int(step.value) - 1
        what = f"remove step {step_text(j, r.steps[j])}" if j < len(r.steps) else "remove step"
        if live_recipe(s) is None:
            session.notify(f"{what}: refused", "the design was edited by hand after its recipe was made; "
                           "rebuilding it would lose those edits", True)
            return
        try:
            rebuilt = compose.build_recipe(r.remove_step(j))
        except StructureError as exc:
            session.notify(f"{what}: refused", str(exc), True)
            return
        with session.lock:
            if session.design_version != version:
                session.notify(what, "the design changed meanwhile: pick the step again", True)
                return
            session.edit(lambda _s: rebuilt, what)

    ctx.refreshers.append(refresh)
