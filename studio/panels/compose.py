"""Compose panel: T- and D-iterate the selected bars (thesis Fig. 4.1 / Fig. 4.2, :mod:`structures.compose`)
with a preview ghost before applying, and the design's recipe listed step by step, a step removable.

Every iteration is a recipe step: applying one to a design without a recipe starts one whose base is the
current structure (or, for an unedited preset, the preset and its parameters), so that a step can later be
edited or removed and the design rebuilt (:func:`structures.compose.build_recipe`). A T_kD_1 or T2D1-arm
preset can be expanded into its steps (:func:`structures.compose.preset_recipe`); that renumbers its nodes,
and the objectives follow (:func:`structures.compose.node_permutation`). The library names steps 0-based
(``recipe.steps[1]``); what this panel shows names them 1-based (``step 2``): :func:`one_based`. The physics
is all in ``structures``; this module draws and asks.
"""

from __future__ import annotations

import dataclasses
import re
import threading
from typing import Any

import numpy as np

from structures import compose, formats, presets
from structures.model import Structure, StructureError

from ..scene import viser_rgb
from . import Context
from .structure import LatestBuilder

__all__ = ["build", "step_text", "recipe_markdown", "recipe_of", "live_recipe", "recipe_for", "iterate",
           "iteration_step", "ghost_segments", "bar_labels", "Preview", "PREVIEW", "one_based", "step_fields",
           "edited_step", "preset_base", "expand_preset", "base_text", "deployment_objective", "RecipeControls",
           "coincident_nodes", "preview_text"]

PREVIEW = "/compose/preview"  # the ghost's scene objects live under this name
#: the ghost's colours: magenta, apart from the objectives' orange targets, the amber selection, red pins
#: and the strings' viridis
PREVIEW_BARS = np.array([230, 30, 160], dtype=np.uint8)
PREVIEW_STRINGS = np.array([240, 110, 200], dtype=np.uint8)
PREVIEW_BAR_WIDTH = 5.0  # px: the new members alone are drawn, thick enough to read beside the design's bars
PREVIEW_STRING_WIDTH = 2.0  # px
NO_STEP = "-"
OP_NAMES = {"T": "T-iterate", "D": "D-iterate", "S": "add strings"}
#: the parameter fields' defaults: those of compose.t_iterate / compose.d_iterate (0 = vertical from the angle)
FIELD_DEFAULTS = {"alpha_T": 45.0, "vertical": 0.0, "alpha_D": 30.0}
COINCIDENT_RTOL = 1e-6  # a new node this close to another (a fraction of the design's size) lies on it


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


def base_text(recipe: compose.Recipe) -> str:
    """The recipe's base in words, with the node numbering in force: a preset's own (the steps' new nodes
    appended), or the recipe's (its base structure's, then each step's: an expanded preset is renumbered)."""
    base = recipe.base
    if "preset" in base:
        return f"base: preset {base['preset']} · numbering: the preset's, each step's nodes appended"
    d = base.get("structure", {})
    nodes = d.get("nodes", []) if isinstance(d, dict) else []
    name = d.get("name") if isinstance(d, dict) and d.get("name") else "a structure"
    return f"base: {name} ({len(nodes)} nodes) · numbering: the recipe's, each step's nodes appended"


def recipe_markdown(recipe: compose.Recipe | None) -> str:
    """The recipe as its base line and a numbered markdown list (what the panel shows)."""
    if recipe is None:
        return "no recipe: an iteration applied here starts one (base: the current design)"
    if not recipe.steps:
        return f"{base_text(recipe)}\n\nrecipe: the base alone (no steps)"
    return f"{base_text(recipe)}\n\n" + "\n".join(step_text(j, st) for j, st in enumerate(recipe.steps))


def one_based(message: str, removed: int | None = None) -> str:
    """A recipe library message as the panel shows it: its 0-based step references (``recipe.steps[1]``,
    ``step 1 does not exist``, ``an earlier step (0..1)``, ``step 0 created no bars``) as 1-based ``step 2``
    etc. ``removed``: the 0-based step the failing rebuild was without, so that later steps keep the numbers
    the user reads in the list (the rebuilt recipe's step j is then the list's j + 2 from ``removed`` on)."""
    def label(j: str) -> str:
        k = int(j)
        return str(k + 1 if removed is None or k < removed else k + 2)

    def count(m: re.Match) -> str:
        return f"step {label(m[1])} does not exist (the recipe has {m[2]} steps: 1..{m[2]})"

    out = re.sub(r"recipe\.steps\[(\d+)\]", lambda m: f"step {label(m[1])}", message)
    out = re.sub(r"step (\d+) does not exist \(the recipe has (\d+) steps: [^)]*\)", count, out)
    out = re.sub(r"earlier step \((\d+)\.\.(\d+)\)", lambda m: f"earlier step ({label(m[1])}..{label(m[2])})", out)
    return re.sub(r"\bstep (\d+) created no bars", lambda m: f"step {label(m[1])} created no bars", out)


def step_fields(step: compose.Step) -> dict[str, float] | None:
    """The parameter fields' values for a T or D step (its alpha_T and vertical, or alpha_D; the library's
    defaults where the step sets none); None for an S step, which has none."""
    if step.op == "S":
        return None
    p = step.params
    keys = ("alpha_T", "vertical") if step.op == "T" else ("alpha_D",)
    return {k: float(p[k]) if p.get(k) is not None else FIELD_DEFAULTS[k] for k in keys}


def edited_step(step: compose.Step, alpha_T: float, vertical: float, alpha_D: float) -> compose.Step:
    """``step`` with the fields' values: a T step gets ``vertical`` m when it is > 0, else ``alpha_T`` deg
    (the other removed: one knob sets the vertical length); a D step ``alpha_D`` deg. Its bars and other
    parameters (dim, phase, mass, strings) stay."""
    p = {k: v for k, v in step.params.items() if k not in ("alpha_T", "vertical", "alpha_D")}
    if step.op == "T":
        p.update({"vertical": float(vertical)} if vertical > 0 else {"alpha_T": float(alpha_T)})
    elif step.op == "D":
        p["alpha_D"] = float(alpha_D)
    else:
        raise StructureError("an S step (strings added) has no parameters to edit")
    return dataclasses.replace(step, params=p)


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
    """Same nodes (to 1e-9 m), bars, strings, pins and member properties (masses, radii, stiffness, damping,
    rest lengths): a recipe that rebuilds to ``b`` still describes ``a``, and a rebuild loses no hand edit."""
    if not (a.N.shape == b.N.shape and np.array_equal(a.bars, b.bars) and np.array_equal(a.strings, b.strings)
            and np.allclose(a.N, b.N, atol=1e-9) and tuple(a.pinned) == tuple(b.pinned)):
        return False
    return all(np.allclose(getattr(a, f), getattr(b, f), rtol=1e-9, atol=1e-12)
               for f in ("bar_mass", "bar_radius", "node_mass", "stiffness", "damping", "rest_length"))


def live_recipe(s: Structure) -> compose.Recipe | None:
    """The design's recipe when it still rebuilds to the design (not edited by hand since), else None."""
    r = recipe_of(s)
    if r is None:
        return None
    try:
        return r if _same_shape(compose.build_recipe(r), s) else None
    except StructureError:
        return None


def preset_base(s: Structure) -> dict | None:
    """``{"preset": name, "params": params}`` when ``s`` is an unedited preset (its ``meta`` names one and
    :func:`presets.build` rebuilds exactly ``s``), else None."""
    name, params = s.meta.get("preset"), s.meta.get("params")
    if not isinstance(name, str) or not isinstance(params, dict):
        return None
    try:
        return {"preset": name, "params": params} if _same_shape(presets.build(name, params), s) else None
    except StructureError:
        return None


def recipe_for(s: Structure) -> compose.Recipe:
    """The recipe to extend with a new step: the design's own when it is live (:func:`live_recipe`), else a
    new one whose base is the preset it is (:func:`preset_base`: compact and replayable) or the design as it
    is (a stale recipe dropped)."""
    r = live_recipe(s)
    if r is not None:
        return r
    base = preset_base(s)
    if base is not None:
        return compose.Recipe(base)
    plain = s.replace(meta={k: v for k, v in s.meta.items() if k != "recipe"})
    return compose.Recipe({"structure": formats.structure_to_dict(plain)})


def deployment_objective(control: dict | None) -> int | None:
    """The 0-based index of the first objective whose trajectory is the deployment model (it needs a preset's
    numbering: :func:`structures.presets.deployment_basis`), or None."""
    for k, o in enumerate((control or {}).get("objectives", [])):
        trajectory = o.get("trajectory") if isinstance(o, dict) else None
        if isinstance(trajectory, dict) and trajectory.get("type") == "deployment":
            return k
    return None


def _pairs(members: np.ndarray, perm: np.ndarray | None = None) -> set[frozenset[int]]:
    m = members if perm is None else perm[members]
    return {frozenset(map(int, p)) for p in m}


def expand_preset(s: Structure) -> tuple[Structure, np.ndarray]:
    """The preset design ``s`` rebuilt from its steps (:func:`compose.preset_recipe`), and the renumbering:
    (n,) the new index of each node of ``s`` (:func:`compose.node_permutation`). StructureError when ``s``
    is no such preset, was edited since it was built, or the recipe's structure differs from it."""
    name = s.meta.get("preset")
    if name not in compose.PRESET_RECIPES:
        raise StructureError(f"expand preset: only the {' and '.join(compose.PRESET_RECIPES)} presets expand into "
                             f"steps; this design is {'preset ' + repr(name) if name else 'no preset'}")
    base = preset_base(s)
    if base is None:
        raise StructureError(f"expand preset: the design was edited after preset {name} built it; expanding "
                             "would lose those edits")
    new = compose.build_recipe(compose.preset_recipe(name, base["params"]))
    perm = compose.node_permutation(s, new)
    if (_pairs(s.bars, perm), _pairs(s.strings, perm)) != (_pairs(new.bars), _pairs(new.strings)) \
            or set(perm[list(s.pinned)].tolist()) != set(new.pinned):
        raise StructureError(f"expand preset: the recipe's structure has the preset's nodes but not its members; "
                             f"preset {name} with these parameters cannot be expanded")
    return new, perm


def iterate(s: Structure, step: compose.Step) -> Structure:
    """The design with ``step`` applied, as a recipe step (``meta["recipe"]`` extended; prestressed once at
    the end, Eq. 3.2): :func:`compose.t_iterate` / :func:`compose.d_iterate` through
    :func:`compose.build_recipe`. Raises StructureError naming the step and field."""
    return compose.build_recipe(recipe_for(s).append(step))


def _changed(members: np.ndarray, before: np.ndarray | None) -> np.ndarray:
    """Indices of the rows of ``members`` that are not ``before``'s row of the same index (an iteration keeps
    old indices and appends: compose's numbering rule), all of them without ``before``."""
    if before is None:
        return np.arange(len(members))
    kept = min(len(members), len(before))
    same = np.zeros(len(members), dtype=bool)
    same[:kept] = (members[:kept] == before[:kept]).all(axis=1)
    return np.flatnonzero(~same)


def ghost_segments(s: Structure, base: Structure | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(k, 2, 3) and (j, 2, 3) float32 end points (m) of a structure's bars and strings; with ``base`` (the
    design it was iterated from) only the members the iteration created or changed, so the ghost is not
    hidden under the design's own bars."""
    P = s.N.T
    bars = s.bars[_changed(s.bars, None if base is None else base.bars)]
    strings = s.strings[_changed(s.strings, None if base is None else base.strings)]
    return P[bars].astype(np.float32), P[strings].astype(np.float32)


def coincident_nodes(s: Structure, first_new: int, rtol: float = COINCIDENT_RTOL) -> list[tuple[int, int]]:
    """(new, other) 0-based pairs of nodes of ``s`` at one point: each node from ``first_new`` on (those an
    iteration appended) that lies within ``rtol`` x the design's size (bounding-box diagonal) of another node."""
    P = s.N.T
    size = float(np.linalg.norm(P.max(axis=0) - P.min(axis=0))) if len(P) else 0.0
    out = []
    for j in range(first_new, s.n):
        d = np.linalg.norm(P[:j] - P[j], axis=1)
        hit = np.flatnonzero(d <= rtol * max(size, 1e-12))
        if len(hit):
            out.append((j, int(hit[0])))
    return out


def preview_text(base: Structure, result: Structure, what: str) -> str:
    """What a shown preview makes, for the panel (1-based labels, markdown): the counts it adds, where the
    ghost is, what Apply and Cancel do, and a warning when a new node lands on another one (e.g. the 2D
    T-bar's b1 T-iterated at alpha_T 45 deg: the tips fall on the vertical bar's ends, so nothing shows)."""
    text = (f"preview: {what} adds {result.n - base.n} nodes, {result.beta - base.beta} bars, "
            f"{result.alpha - base.alpha} strings (the new members in magenta); Apply keeps it, Cancel drops it")
    pairs = coincident_nodes(result, base.n)
    if pairs:
        where = ", ".join(f"n{j + 1} on n{i + 1}" for j, i in pairs)
        text += (f"  \n**warning: new nodes lie on others ({where})**: their members overlap the design's; "
                 "change the angle or the vertical length")
    return text


# ============================================================================ panel state
@dataclasses.dataclass
class Preview:
    """A tab's preview: the iterated structure (None when none is shown), what it does, the design version it
    was computed on, and its scene handles. ``lock`` guards them (worker, refresher and listeners)."""

    result: Structure | None = None
    what: str = ""
    version: int = -1
    handles: list[Any] = dataclasses.field(default_factory=list)
    summary: str = ""  # what the shown preview makes (:func:`preview_text`), "" when none is shown
    status: Any = None  # viser.GuiMarkdownHandle: the panel's status line, which shows the summary
    lock: threading.RLock = dataclasses.field(default_factory=threading.RLock)


def _clear_ghost(preview: Preview) -> None:
    with preview.lock:
        for h in preview.handles:
            h.remove()
        preview.handles, preview.result, preview.what, preview.version = [], None, "", -1
        if preview.summary and preview.status is not None:
            preview.status.content = ""
        preview.summary = ""


def _show_ghost(ctx: Context, preview: Preview, base: Structure, result: Structure, what: str) -> None:
    """Draw the members ``result`` adds to ``base`` as lines under :data:`PREVIEW` (the design untouched)."""
    bars, strings = ghost_segments(result, base)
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
        preview.summary = preview_text(base, result, what)
        if preview.status is not None:
            preview.status.content = preview.summary


@dataclasses.dataclass(frozen=True)
class RecipeControls:
    """The recipe's part of the panel: its list, the step picker and the note under it, the step buttons, the
    expand button, and the parameter fields (shared with the iteration: a picked step fills them)."""

    markdown: Any  # viser.GuiMarkdownHandle
    step: Any  # viser.GuiDropdownHandle: NO_STEP or "1".."k" (1-based)
    note: Any  # viser.GuiMarkdownHandle
    update: Any  # viser.GuiButtonHandle
    remove: Any
    expand: Any
    fields: dict[str, Any]  # "alpha_T", "vertical", "alpha_D" -> viser.GuiNumberHandle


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
        rc = RecipeControls(recipe, gui.add_dropdown("Recipe step", [NO_STEP]), gui.add_markdown(""),
                            gui.add_button("Update step"), gui.add_button("Remove step"),
                            gui.add_button("Expand preset into steps", disabled=True), fields)
    preview = Preview(status=status)
    builder = _make_builder(ctx, preview, status)
    _bind_iteration(ctx, preview, builder, fields, buttons)
    _bind_recipe(ctx, rc)
    _bind_step_fields(ctx, rc)
    _bind_expand(ctx, rc.expand)
    ctx.session.design_listeners.append(lambda: _clear_ghost(preview))  # a new design: the ghost is stale


def _make_builder(ctx: Context, preview: Preview, status) -> LatestBuilder:
    """The worker that computes previews off the GUI thread (the newest request only; stale ones dropped)."""
    session = ctx.session

    def make(params: dict) -> tuple[Structure, Structure, str]:
        return params["structure"], iterate(params["structure"], params["step"]), params["what"]

    def refused(message: str) -> None:
        session.notify("compose: refused", one_based(message), True)

    def show_status(text: str) -> None:  # idle (""): the shown preview's summary stays
        status.content = text or preview.summary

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


def _picked_step(ctx: Context, step, verb: str) -> tuple[Structure, int, compose.Recipe, int] | None:
    """(design, its version, its live recipe, the picked step's 0-based index), or None after telling the
    user why not: no step picked, no recipe, or a recipe the design no longer follows (edited by hand)."""
    session = ctx.session
    with session.lock:
        s, version = session.structure, session.design_version
    r = recipe_of(s)
    if r is None or step.value == NO_STEP or not 0 < int(step.value) <= len(r.steps):
        session.notify(verb, "pick a recipe step first (the design must have a recipe)", True)
        return None
    j = int(step.value) - 1
    if live_recipe(s) is None:
        session.notify(f"{verb} {j + 1}: refused", "the design was edited by hand after its recipe was made; "
                       "rebuilding it would lose those edits", True)
        return None
    return s, version, r, j


def _rebuild(ctx: Context, version: int, recipe: compose.Recipe, what: str, removed: int | None = None) -> bool:
    """Rebuild ``recipe`` and make it the design as one undoable edit, unless the design changed since
    ``version``; a failing rebuild is refused with the library's reason (steps named 1-based)."""
    session = ctx.session
    try:
        rebuilt = compose.build_recipe(recipe)
    except StructureError as exc:
        session.notify(f"{what}: refused", one_based(str(exc), removed), True)
        return False
    with session.lock:
        if session.design_version != version:
            session.notify(what, "the design changed meanwhile: pick the step again", True)
            return False
        return session.edit(lambda _s: rebuilt, what)


def _bind_recipe(ctx: Context, rc: RecipeControls) -> None:
    session, step, fields = ctx.session, rc.step, rc.fields
    shown: dict[str, Any] = {}

    def refresh() -> None:
        s = session.structure
        if shown.get("structure") is s:
            return
        shown["structure"] = s
        r = recipe_of(s)
        rc.markdown.content = recipe_markdown(r)
        options = [NO_STEP] + [str(j + 1) for j in range(len(r.steps) if r else 0)]
        if list(step.options) != options:
            step.options = options
            rc.note.content = ""  # the steps changed: the note named one of the old list
        elif r is not None and step.value != NO_STEP:  # same steps, new values (undo, redo): the fields follow
            _fill_fields(r, int(step.value) - 1, rc)
        rc.expand.disabled = s.meta.get("preset") not in compose.PRESET_RECIPES

    @rc.remove.on_click
    def _(_) -> None:
        picked = _picked_step(ctx, step, "remove step")
        if picked is not None:
            _s, version, r, j = picked
            _rebuild(ctx, version, r.remove_step(j), f"remove step {step_text(j, r.steps[j])}", removed=j)

    @rc.update.on_click
    def _(_) -> None:
        picked = _picked_step(ctx, step, "update step")
        if picked is None:
            return
        _s, version, r, j = picked
        try:
            new = edited_step(r.steps[j], *(float(fields[k].value) for k in ("alpha_T", "vertical", "alpha_D")))
        except StructureError as exc:
            session.notify(f"update step {j + 1}: refused", f"step {j + 1}: {exc}", True)
            return
        _rebuild(ctx, version, r.replace_step(j, new), f"update step {step_text(j, new)}")

    ctx.refreshers.append(refresh)


def _bind_step_fields(ctx: Context, rc: RecipeControls) -> None:
    """Picking a recipe step fills the parameter fields from it (an S step has none: the note says so)."""
    step, note = rc.step, rc.note

    @step.on_update
    def _(_) -> None:
        r = recipe_of(ctx.session.structure)
        if r is None or step.value == NO_STEP or not 0 < int(step.value) <= len(r.steps):
            note.content = ""
            return
        _fill_fields(r, int(step.value) - 1, rc)


def _fill_fields(r: compose.Recipe, j: int, rc: RecipeControls) -> None:
    """The parameter fields from step ``j`` (0-based) of ``r`` and the note on it (an S step has none)."""
    if not 0 <= j < len(r.steps):
        return
    values = step_fields(r.steps[j])
    if values is None:
        rc.note.content = f"step {j + 1} adds strings: it has no parameters to edit (Remove step removes it)"
        return
    for k, v in values.items():
        rc.fields[k].value = v
    rc.note.content = f"step {j + 1} ({r.steps[j].op}): its parameters are in the fields above; edit them, " \
                      "then Update step"


def _bind_expand(ctx: Context, expand) -> None:
    """"Expand preset into steps": the T_kD_1 / arm preset replaced by its recipe's build (one undoable edit,
    the objectives' node indices renumbered with it)."""
    session = ctx.session

    @expand.on_click
    def _(_) -> None:
        with session.lock:
            s, version = session.structure, session.design_version
        try:
            new, perm = expand_preset(s)
        except StructureError as exc:
            session.notify("expand preset: refused", one_based(str(exc)), True)
            return
        name = s.meta.get("preset")
        k = deployment_objective(session.control)
        if k is not None:
            session.notify("expand preset: refused", f"objective {k + 1} follows the deployment model of preset "
                           f"{name} (Sec. 4.3), which needs the preset's own numbering; remove that objective "
                           "first", True)
            return
        with session.lock:
            if session.design_version != version:
                session.notify("expand preset", "the design changed meanwhile: press Expand again", True)
                return
            ok = session.edit(lambda _s: new, f"expand preset {name} into steps", renumbered=perm)
        if ok:
            session.clear_selection()  # the selection named the preset's numbering: it would mark other members
            session.notify(f"preset {name} expanded into {len(recipe_of(new).steps)} steps",
                           "nodes renumbered as the recipe builds them (base first, then each step's); the "
                           "objectives' nodes follow, the selection is cleared. Pick a step to edit it.", False)
