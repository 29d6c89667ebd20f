"""The ``tensegrity`` command line.

Subcommands: ``preset`` (list presets, or write one to a file), ``info`` (what a structure or scenario file
holds, and whether it is in static equilibrium), ``simulate`` (run a scenario, open or closed loop, write the
trajectory), ``check`` (whether a scenario's control objectives can be met, before running it) and
``export`` (a run or a structure to meshes, tables, video, a replay page, MJCF or its analysis) and
``analyse`` (modes, stability, strength and minimal-mass sizing of a design) and ``sweep`` (a design sweep's
cases on Dask: structures.sweep) and ``calibrate`` (the stereo camera from checkerboard views:
structures.vision.calibration) and ``track`` (node tracks from two recorded stereo videos:
structures.vision.videos; ``simulate --camera-videos`` films a run for it). Room is kept for ``studio``.

Exit status: 0 success; 1 a simulation that diverged (its trajectory up to that point is still written), or
``check`` finding the objectives infeasible; 2 a user mistake (bad file, bad option): one line
``tensegrity: error: ...`` on stderr, never a traceback.
This is the only module of the package that prints.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from structures.formats import (
    INTEGRATORS,
    Scenario,
    build_preset,
    load_any,
    load_scenario,
    save_structure,
    structure_to_json,
)
from structures.fileio import atomic_path, atomic_write_text, json_default
from structures.model import Structure, StructureError
from structures.reports import control_summary

__all__ = ["main", "build_parser", "info_report", "EQUILIBRIUM_TOLERANCE_N"]

PROG = "tensegrity"
#: ``info`` calls a structure in static equilibrium when no free node coordinate is left with more than this, N.
EQUILIBRIUM_TOLERANCE_N = 1e-6


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors read ``tensegrity: error: ...`` for every subcommand."""

    def error(self, message: str) -> NoReturn:
        self.print_usage(sys.stderr)
        self.exit(2, f"{PROG}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        x = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if x <= 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return x


def _positive(text: str, unit: str = "") -> float:
    """A positive finite number (``unit`` names it in messages, e.g. "of seconds")."""
    what = f"a number{' ' + unit if unit else ''}"
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a positive {what[2:]}, got {text!r}")
    return x


def _positive_number(text: str) -> float:
    return _positive(text)


def _positive_seconds(text: str) -> float:
    return _positive(text, "of seconds")


# ====================================================================== parser

def build_parser() -> argparse.ArgumentParser:
    """The ``tensegrity`` argument parser (subcommands set ``run``, the function that handles them)."""
    parser = _Parser(prog=PROG, description="Tendon-actuated tensegrity structures: presets, files, simulation.")
    sub = parser.add_subparsers(title="commands", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("preset", help="list the presets, or write one to a structure file",
                       description="Without NAME, list the presets and their parameters. With NAME, build that "
                                   "preset and write it to FILE (or print it).")
    p.add_argument("name", nargs="?", metavar="NAME", help="preset name (see the listing)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="set a preset parameter; repeat for several")
    p.add_argument("-o", "--output", metavar="FILE.json", help="write the structure here (default: print it)")
    p.set_defaults(run=_cmd_preset)

    p = sub.add_parser("info", help="summarise a structure or scenario file",
                       description="Counts, class, degrees of freedom, mass, joints and static equilibrium.")
    p.add_argument("file", metavar="FILE.json", help="a tensegrity-structure/1 or tensegrity-scenario/1 file")
    p.add_argument("--json", action="store_true", help="print the same as JSON")
    p.set_defaults(run=_cmd_info)

    p = sub.add_parser("simulate", help="run a scenario and write its trajectory",
                       description="Run SCENARIO.json and write DIR/trajectory.npz and DIR/summary.json. "
                                   "Exit 1 if the run diverged.")
    p.add_argument("scenario", metavar="SCENARIO.json", help="a tensegrity-scenario/1 file")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--duration", type=_positive_seconds, metavar="S", help="override the scenario's duration, s")
    p.add_argument("--dt", type=_positive_seconds, metavar="S", help="override the scenario's time step, s")
    p.add_argument("--output-dt", type=_positive_seconds, metavar="S", dest="output_dt",
                   help="override the scenario's output spacing, s (a multiple of dt for rk4): fewer samples kept")
    p.add_argument("--integrator", choices=INTEGRATORS, help="override the scenario's integrator")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--camera-videos", metavar="VIDEO_DIR", dest="camera_videos",
                   help="also film the run with the scenario's stereo camera (its camera section, else the "
                        "defaults): VIDEO_DIR/left.mp4, right.mp4 and rig_true.json, for tensegrity track")
    p.set_defaults(run=_cmd_simulate)

    p = sub.add_parser("check", help="check a scenario's control objectives before running it",
                       description="Diagnose SCENARIO.json's control section at its initial state: whether "
                                   "Gamma gamma = mu can be met within the bounds, and what to change if not. "
                                   "Exit 0 when feasible, 1 when not.")
    p.add_argument("scenario", metavar="SCENARIO.json", help="a tensegrity-scenario/1 file with a control section")
    p.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    p.add_argument("--no-suggest", action="store_true", help="do not suggest changes")
    p.set_defaults(run=_cmd_check)

    _add_export_parser(sub)
    _add_analyse_parser(sub)
    _add_complexity_parser(sub)
    _add_sweep_parser(sub)
    _add_calibrate_parser(sub)
    _add_track_parser(sub)

    p = sub.add_parser("studio", help="serve the browser design studio",
                       description="Serve Tensegrity Studio (viser) and print its address, which carries this "
                                   "start's access token. Each browser tab is "
                                   "its own session. Opens on FILE (a structure or scenario), else on the T2D1 "
                                   "arm, stowed, with its deployment objective ready to run.")
    p.add_argument("file", nargs="?", metavar="FILE.json", help="a structure or scenario to open")
    p.add_argument("--host", default="127.0.0.1",
                   help="address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 exposes it to "
                        "the network, with a warning; the token in the printed address guards it)")
    p.add_argument("--port", type=int, default=8080,
                   help="port (default 8080; 0 picks a free one; a port in use is refused)")
    p.add_argument("--workspace", metavar="DIR",
                   help="where designs autosave (default ~/.tensegrity-studio)")
    p.add_argument("--sweep", metavar="DIR",
                   help="a sweep's results folder (tensegrity sweep --out DIR) to browse: its scatter plot in "
                        "the scene, a click on a point loads that case's design and scenario")
    p.set_defaults(run=_cmd_studio)
    return parser


def _cmd_studio(args: argparse.Namespace) -> int:
    from .app import serve

    if not 0 <= args.port <= 65535:
        raise StructureError(f"--port: must be 0..65535, got {args.port}")
    try:
        serve(args.file, host=args.host, port=args.port, workspace=args.workspace, sweep=args.sweep)
    except OSError as exc:
        raise StructureError(f"cannot listen on {args.host}:{args.port} ({exc.strerror or exc})") from None
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2, already reported on stderr)
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    run: Callable[[argparse.Namespace], int] | None = getattr(args, "run", None)
    if run is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        return run(args)
    except StructureError as exc:
        return _error(str(exc))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `tensegrity preset | head`: the reader left; stay quiet
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        except (OSError, ValueError, AttributeError):
            pass
        return 1


def _error(message: str) -> int:
    print(f"{PROG}: error: {message}", file=sys.stderr)
    return 2


def _warn(message: str) -> None:
    print(f"{PROG}: warning: {message}", file=sys.stderr)


# ====================================================================== preset

def _cmd_preset(args: argparse.Namespace) -> int:
    if args.name is None:
        if args.set or args.output:
            return _error("--set and -o need a preset NAME (run 'tensegrity preset' for the list)")
        print(_preset_listing())
        return 0
    structure = build_preset(args.name, _parse_sets(args.set))
    if args.output is None:
        sys.stdout.write(structure_to_json(structure))
        return 0
    save_structure(structure, args.output)
    print(f"wrote {args.output}: {_one_line(structure)}")
    return 0


def _parse_sets(items: Sequence[str]) -> dict[str, str]:
    """``["k=3", "dim=3"]`` -> ``{"k": "3", "dim": "3"}``; values stay strings (the presets convert them)."""
    params: dict[str, str] = {}
    for item in items:
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise StructureError(f"--set {item!r}: expected KEY=VALUE, e.g. --set k=3")
        if key in params:
            raise StructureError(f"--set {key}: given twice ({params[key]!r} and {value!r})")
        params[key] = value
    return params


def _preset_listing() -> str:
    try:
        from structures import presets
    except ModuleNotFoundError as exc:
        if exc.name != "structures.presets":
            raise
        raise StructureError("presets are not available (structures.presets is not installed)") from None
    lines = ["Presets: tensegrity preset NAME [--set KEY=VALUE ...] -o FILE.json", ""]
    for entry in presets.describe():
        lines.append(f"{entry['name']}")
        lines.append(f"    {entry.get('doc', '')}")
        for param in _param_entries(entry.get("params")):
            lines.append("      " + _param_line(param))
        lines.append("")
    return "\n".join(lines).rstrip()


def _param_entries(params: Any) -> list[dict]:
    """A preset's parameters as a list of dicts with at least ``name`` (accepts a list or a name->default map)."""
    if isinstance(params, dict):
        return [v if isinstance(v, dict) and "name" in v else {"name": k, "default": v} for k, v in params.items()]
    return [p if isinstance(p, dict) else {"name": str(p)} for p in (params or [])]


def _param_line(p: dict) -> str:
    default = p.get("default")
    text = f"{p['name']}={_value_text(default)}"
    if p.get("unit"):
        text += f" {p['unit']}"
    notes = [str(p["doc"])] if p.get("doc") else []
    if p.get("choices"):
        notes.append("one of " + ", ".join(_value_text(c) for c in p["choices"]))
    if p.get("range"):
        notes.append(str(p["range"]))
    if p.get("dims"):
        notes.append("dim " + "/".join(str(d) for d in p["dims"]) + " only")
    return f"{text:<28} " + "; ".join(notes) if notes else text


def _value_text(v: Any) -> str:
    if isinstance(v, str):
        return v
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return ",".join(_value_text(x) for x in v) if v else "[]"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _one_line(s: Structure) -> str:
    return (f"{s.name or 'unnamed'}: {s.n} nodes, {s.beta} bars, {s.alpha} strings, "
            f"{len(s.pinned)} pinned, class {s.class_k}")


# ====================================================================== info

def _cmd_info(args: argparse.Namespace) -> int:
    obj = load_any(args.file)
    try:
        report = info_report(obj, source=args.file)
    except StructureError as exc:  # e.g. a self-stressed bar framework: the verdict simulate gives
        raise StructureError(f"{args.file}: {exc}") from None
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(_format_info(report))
    return 0


def _joints(s: Structure) -> dict[str, int]:
    """Nodes by how many bars meet there: ``{"class-1": 4}``; ``"no-bar"`` counts string-only nodes."""
    counts = np.bincount(s.bars_per_node, minlength=1)
    out = {f"class-{k}": int(c) for k, c in enumerate(counts) if k >= 1 and c}
    if counts[0]:
        out["no-bar"] = int(counts[0])
    return out


def _equilibrium(obj: Structure | Scenario) -> dict[str, Any] | None:
    """Static equilibrium at the starting configuration under the scenario's loads (none for a structure)."""
    try:
        from structures.statics import equilibrium_residual
    except ModuleNotFoundError as exc:
        if exc.name != "structures.statics":
            raise
        return None
    if isinstance(obj, Scenario):
        s = obj.structure if obj.initial_nodes is None else obj.structure.with_nodes(obj.initial_nodes)
        W = np.zeros((3, s.n)) if obj.external_forces is None else np.array(obj.external_forces)
        if obj.gravity is not None:
            from structures.dynamics import gravity_forces
            W = W + gravity_forces(s, obj.gravity)
        at = "initial_nodes" if obj.initial_nodes is not None else "reference"
        loads = [name for name, v in (("gravity", obj.gravity), ("external_forces", obj.external_forces))
                 if v is not None]
    else:
        s, W, at, loads = obj, None, "reference", []
    residual = float(equilibrium_residual(s, W=W))
    return {"in_equilibrium": bool(residual <= EQUILIBRIUM_TOLERANCE_N), "residual_N": residual,
            "tolerance_N": EQUILIBRIUM_TOLERANCE_N, "at": at, "loads": loads}


def info_report(obj: Structure | Scenario, source: str = "") -> dict[str, Any]:
    """What ``tensegrity info`` shows, as a JSON-ready dict.

    A bar framework with a self-stress is refused with the message ``simulate`` gives (one verdict). On a
    structure too large for a figure (a huge bar cluster), that figure is None and ``not_computed`` says why.
    """
    s = obj.structure if isinstance(obj, Scenario) else obj
    s.check_self_stress()
    report: dict[str, Any] = {"file": source, "kind": "scenario" if isinstance(obj, Scenario) else "structure"}
    report.update(s.summary())
    not_computed: dict[str, str] = {}
    if report["mechanism_dof"] is None:
        not_computed["mechanism_dof"] = s.mechanism_dof_unavailable
    report["pinned_nodes"] = [int(p) for p in s.pinned]  # 0-based, as in the files
    report["pinned_labels"] = [s.labels[p] for p in s.pinned]  # what a person reads (n1 ..)
    report["free_nodes"] = len(s.free)
    report["planar"] = s.planar
    report["joints"] = _joints(s)
    try:
        report["equilibrium"] = _equilibrium(obj)
    except StructureError as exc:  # a bar cluster too large for the least-squares solve
        report["equilibrium"] = None
        not_computed["equilibrium"] = str(exc)
    report["not_computed"] = not_computed
    if isinstance(obj, Scenario):
        report["scenario"] = {
            "name": obj.name, "structure": obj.structure_ref, "duration_s": obj.duration, "dt_s": obj.dt,
            "integrator": obj.integrator, "output_dt_s": obj.output_step,
            "gravity": None if obj.gravity is None else obj.gravity.tolist(),
            "external_forces": obj.external_forces is not None, "initial_nodes": obj.initial_nodes is not None,
            "initial_velocities": obj.initial_velocities is not None, "control": obj.control is not None,
        }
    return report


def _format_info(r: dict[str, Any]) -> str:
    rows: list[tuple[str, str]] = [("file", f"{r['file']} ({r['kind']})")]
    if r["kind"] == "scenario":
        sc = r["scenario"]
        rows += [("scenario", sc["name"] or "unnamed"), ("structure from", sc["structure"]),
                 ("run", f"{sc['duration_s']:g} s, dt {sc['dt_s']:g} s, {sc['integrator']}, "
                         f"output every {sc['output_dt_s']:g} s")]
        if sc["gravity"] is not None:
            rows.append(("gravity", "[" + ", ".join(f"{g:g}" for g in sc["gravity"]) + "] m/s^2"))
    pinned = ", ".join(r.get("pinned_labels") or [f"n{p + 1}" for p in r["pinned_nodes"]])
    rows += [
        ("name", r["name"] or "unnamed"),
        ("nodes", f"{r['nodes']}" + (" (planar, z = 0)" if r["planar"] else "")),
        ("bars", str(r["bars"])),
        ("strings", str(r["strings"])),
        ("pinned", f"{r['pinned']}" + (f" ({pinned})" if pinned else "")),
        ("class", f"{r['class']}"),
        ("dof", f"{r['dof']} (3 x {r['free_nodes']} free nodes)"),
        ("mechanism dof", _or_why(r, "mechanism_dof", str(r["mechanism_dof"]))),
        ("total mass", f"{r['total_mass_kg']:g} kg"),
        ("joints", ", ".join(f"{c} {k}" for k, c in r["joints"].items()) or "none"),
        ("equilibrium", _or_why(r, "equilibrium", _equilibrium_text(r["equilibrium"]))),
    ]
    width = max(len(k) for k, _ in rows) + 1
    return "\n".join(f"{k + ':':<{width}} {v}" for k, v in rows)


def _or_why(r: dict[str, Any], key: str, text: str) -> str:
    """``text``, or "not computed (why)" when the report could not compute ``key``."""
    why = r.get("not_computed", {}).get(key)
    return f"not computed ({why})" if why else text


def _equilibrium_text(e: dict[str, Any] | None) -> str:
    if e is None:
        return "unknown (structures.statics is not available)"
    verdict = "in static equilibrium" if e["in_equilibrium"] else "NOT in equilibrium"
    where = " at the initial nodes" if e["at"] == "initial_nodes" else ""
    loads = f" under {' and '.join(e['loads'])}" if e["loads"] else ""
    return f"{verdict} (residual {e['residual_N']:.2g} N){where}{loads}"


# ====================================================================== simulate

def _cmd_simulate(args: argparse.Namespace) -> int:
    scenario = _with_overrides(load_scenario(args.scenario), args)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        return _error(f"--out {args.out}: exists and is not a folder")
    if getattr(args, "camera_videos", None):  # before the run, not after it
        _check_folder(Path(args.camera_videos), "--camera-videos")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _error(f"--out {args.out}: cannot create the folder ({exc.strerror or exc})")
    from structures.simulate import simulate  # imported here: the loop pulls in the compiled dynamics

    _compile_if_cold()
    kwargs = scenario.simulate_kwargs()  # control=scenario.control_spec: closed loop when there is one
    bar, progress = _progress_bar(scenario, quiet=args.quiet)
    try:
        trajectory = simulate(scenario.structure, progress=progress, **kwargs)
    except StructureError as exc:
        raise StructureError(f"{scenario.source}: {exc}") from None
    finally:
        if bar is not None:
            bar.close()
    files = trajectory.save(out)
    summary = trajectory.summary()
    if scenario.control_spec is not None:
        summary = summary | {"control": control_summary(trajectory, scenario.control_spec)}
        atomic_write_text(files[1], json.dumps(summary, indent=2, allow_nan=False, default=json_default) + "\n")
    for w in trajectory.warnings:
        _warn(w)
    print(_run_summary(scenario, summary, files))
    if getattr(args, "camera_videos", None):
        _camera_videos(trajectory, scenario, args.camera_videos, args.quiet)
    if trajectory.status != "ok":
        print(f"{PROG}: the simulation {trajectory.status} (the trajectory up to there was written)",
              file=sys.stderr)
        return 1
    return 0


def _compile_if_cold() -> None:
    """On a cold numba cache (a clean clone, or the kernels edited) say so in one line on stderr, then compile
    every kernel before the progress bar starts (so the cache is whole after this run, whatever it runs)."""
    from structures import warmup

    if warmup.cache_is_cold():
        print(f"{PROG}: compiling the solver (first run only, about {warmup.COLD_COMPILE_S} s)", file=sys.stderr,
              flush=True)
        warmup.warm_up()


def _with_overrides(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """Apply ``--duration``, ``--dt``, ``--output-dt`` and ``--integrator``; a clash between them is an
    option error."""
    changes = {k: getattr(args, k) for k in ("duration", "dt", "output_dt", "integrator")
               if getattr(args, k, None) is not None}
    if not changes:
        return scenario
    duration = changes.get("duration", scenario.duration)
    dt = changes.get("dt", scenario.dt)
    if dt > duration:
        raise StructureError(f"--dt: the step ({dt:g} s) exceeds the duration ({duration:g} s)")
    if "output_dt" in changes:
        if changes["output_dt"] > duration:
            raise StructureError(f"--output-dt: {changes['output_dt']:g} s exceeds the duration ({duration:g} s)")
    elif scenario.output_dt is not None and scenario.output_dt > duration:
        _warn(f"{scenario.source}: output_dt {scenario.output_dt:g} s is longer than --duration; storing every step")
        changes["output_dt"] = None
    return scenario.replace(**changes)


def _progress_bar(scenario: Scenario, quiet: bool) -> tuple[Any, Callable[[float, float], None] | None]:
    """A tqdm bar on stderr over simulated time, and the callback that feeds it (both None when quiet)."""
    if quiet:
        return None, None
    from tqdm import tqdm

    bar = tqdm(total=scenario.duration, desc=scenario.name or "simulate", file=sys.stderr, leave=True,
               dynamic_ncols=True, bar_format="{desc}: {percentage:3.0f}%|{bar}| t = {n:.3f}/{total:.3f} s "
                                              "[{elapsed}<{remaining}]")

    def progress(fraction: float, t: float) -> None:
        target = min(max(fraction, 0.0), 1.0) * scenario.duration
        if target > bar.n:
            bar.update(target - bar.n)

    return bar, progress


def _run_summary(scenario: Scenario, summary: dict[str, Any], files: Sequence[Path]) -> str:
    """A few lines: status, steps, accuracy figures, where the files went."""
    g = summary.get
    lines = [f"{scenario.name or scenario.source}: {g('status', '?')}",
             f"  {g('integrator', scenario.integrator)}, dt {scenario.dt:g} s: {g('steps', '?')} steps, "
             f"{g('samples', '?')} samples over {g('simulated_s', 0.0):g} s"]
    closed_loop = isinstance(g("control"), dict)
    figures = [f"{label} {g(key):.3g}{unit}" for key, label, unit in (
        ("max_bar_length_error_m", "max bar-length error", " m"), ("max_pin_error_m", "max pin error", " m"),
        ("energy_drift_relative", "relative energy drift", "")) if isinstance(g(key), (int, float))]
    # (a closed loop's summary has no drift: the controller changes the energy; see Trajectory.summary)
    if figures:
        lines.append("  " + ", ".join(figures))
    if closed_loop:
        lines += _control_lines(g("control"), scenario.structure.labels)
    if isinstance(g("clearance"), dict):
        lines.append("  " + clearance_line(g("clearance")))
    if isinstance(g("avoidance"), dict):
        lines.append("  " + _avoidance_line(g("avoidance")))
    if isinstance(g("camera"), dict):
        lines.append("  " + camera_line(g("camera")))
    if isinstance(g("wall_time_s"), (int, float)):
        rt = g("realtime_factor")
        lines.append(f"  wall time {g('wall_time_s'):.3g} s" + (f" ({rt:.3g}x real time)" if rt else ""))
    lines.append("  wrote " + ", ".join(str(f) for f in files))
    return "\n".join(lines)


def _mm(x: float) -> str:
    """A length in m, 3 significant figures: in millimetres below a metre ("12.3 mm"), else in metres."""
    return f"{1e3 * x:.3g} mm" if abs(x) < 1.0 else f"{x:.3g} m"


def clearance_line(c: dict[str, Any]) -> str:
    """One line on a run's member clearance (summary.json's "clearance" object): the least clearance and
    its pair, or the first contact, the deepest penetration and the frames in contact (labels b1.., s1..)."""
    if c.get("first_contact_t") is not None:
        deep = (f", deepest {_mm(c['deepest_penetration_m'])} at {c['deepest_penetration_t']:.2f} s"
                if c.get("deepest_penetration_t") is not None else "")
        return (f"contact: {'-'.join(c['first_contact_pair'])} first at t = {c['first_contact_t']:.2f} s{deep}, "
                f"{c['contact_frames']} frame{'s' if c['contact_frames'] != 1 else ''}")
    if c.get("min_clearance_m") is None:
        return "clearance: no two members can touch (every pair shares a node or is a design crossing)"
    return (f"clearance: least {_mm(c['min_clearance_m'])} ({'-'.join(c['min_clearance_pair'])} at "
            f"t = {c['min_clearance_t']:.2f} s); no contact")


def _avoidance_line(a: dict[str, Any]) -> str:
    """One line on what the controller's barrier rows did (summary.json's "avoidance" object)."""
    line = (f"avoidance: barrier rows in {a['samples_with_rows']} samples, binding in {a['samples_binding']}, "
            f"objectives yielded to clearance in {a['samples_yielded']}")
    if a.get("samples_lost"):
        line += f", clearance lost (barrier infeasible within the bounds) in {a['samples_lost']}"
    if a.get("pairs"):
        p = a["pairs"][0]
        line += f"; most constrained {p['pair']} (t = {p['first_t']:.2f}-{p['last_t']:.2f} s)"
    return line


def _figure(x: Any, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:.3g}{unit}"


def _nodes_text(nodes: Sequence[int], labels: Sequence[str]) -> str:
    """``"n3"``, ``"n3, n4"`` (the nodes' labels, 1-based by default), or ``"12 nodes"`` past six."""
    if len(nodes) > 6:
        return f"{len(nodes)} nodes"
    return ", ".join(labels[i] for i in nodes)


def _energy_line(e: Any) -> list[str]:
    """A closed loop's energy against the work of its controlled strings (structures.reports.energy_balance),
    in place of a relative drift, which there measures the control, not the integrator."""
    if not isinstance(e, dict):
        return []
    return [f"  energy change {_figure(e.get('energy_change_J'), ' J')}, work of the strings beyond their "
            f"elastic law {_figure(e.get('string_work_J'), ' J')} (balance {_figure(e.get('balance_J'), ' J')})"]


def _control_lines(c: dict[str, Any], labels: Sequence[str]) -> list[str]:
    """The closed-loop part of the end summary (see structures.reports.control_summary); ``labels`` name
    the nodes."""
    flagged = f"{c['steps_flagged']} steps flagged (fallback) of {c['calls']} controller calls"
    if not c.get("every_step"):
        flagged += " recorded at the stored samples"
    if c.get("steps_soft"):
        flagged += f", {c['steps_soft']} soft"
    lines = [f"  control: {flagged}; residual median {_figure(c['residual_median'])}, "
             f"max {_figure(c['residual_max'])} m/s^2",
             f"  controller time per step: solve median {_figure(c['solve_ms_median'], ' ms')}, "
             f"assemble median {_figure(c['assemble_ms_median'], ' ms')}"]
    lines += _energy_line(c.get("energy"))
    for o in c.get("objectives", []):
        what = f"{o['kind']} {o['axes']} of {_nodes_text(o['nodes'], labels)}"
        if "final_error_m" in o:
            lines.append(f"  objective {o['index'] + 1} ({what}): final error {_figure(o['final_error_m'], ' m')}")
        elif "final_error_m_per_s" in o:
            lines.append(f"  objective {o['index'] + 1} ({what}): final error "
                         f"{_figure(o['final_error_m_per_s'], ' m/s')}")
    return lines


# ====================================================================== check

def _cmd_check(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if scenario.control_spec is None:
        raise StructureError(f"{scenario.source}: control: the scenario has no control section (nothing to check)")
    try:
        from structures.diagnostics import diagnose
    except ModuleNotFoundError as exc:
        if exc.name != "structures.diagnostics":
            raise
        raise StructureError("check: not available (structures.diagnostics is not installed)") from None
    try:
        diagnosis = diagnose(scenario.structure, scenario.control_spec, initial_nodes=scenario.initial_nodes,
                             initial_velocities=scenario.initial_velocities, W=scenario.external_forces,
                             gravity=scenario.gravity, suggest=not args.no_suggest)
    except StructureError as exc:
        raise StructureError(f"{scenario.source}: {exc}") from None
    try:
        report = clearance_check(scenario)
    except StructureError as exc:
        raise StructureError(f"{scenario.source}: {exc}") from None
    if args.json:
        print(json.dumps(diagnosis.as_dict() | {"clearance": report}, indent=2, allow_nan=False,
                         default=json_default))
    else:
        print("\n".join([*diagnosis.lines(), *_clearance_check_lines(report)]))
    return 0 if _feasible(diagnosis) else 1


#: ``check`` measures the reference trajectory at every output step, at most this many times
CHECK_SAMPLES = 500


def reference_shapes(scenario: Scenario, times: np.ndarray) -> np.ndarray:
    """(k, 3, n) the shapes the control objectives ask for at ``times`` (k,), s: the position objectives'
    targets Ybar(t) (``Controller.reference_nodes``) put over the initial nodes for the coordinates they
    set; every other coordinate held at its start (the targets need not keep the bar lengths), m."""
    from structures.control import Controller
    from structures.dynamics import Dynamics

    dyn = Dynamics(scenario.structure, W=scenario.external_forces, gravity=scenario.gravity)
    ctrl = Controller(dyn, scenario.control_spec)
    N0 = np.asarray(scenario.start_nodes, dtype=float)
    out = np.repeat(N0[None], len(times), axis=0)
    for k, t in enumerate(times):
        ref = ctrl.reference_nodes(float(t))
        out[k] = np.where(np.isnan(ref), N0, ref)
    return out


def clearance_check(scenario: Scenario) -> dict[str, Any]:
    """``check``'s clearance report (JSON-ready) under the scenario's ``clearance`` section: the initial
    shape's least clearance and the pairs within the margin, the reference trajectory's
    (:func:`reference_shapes` at every output step, at most :data:`CHECK_SAMPLES` times; the figures of
    :meth:`~structures.collisions.RunClearance.summary`) and the design crossings left unmeasured."""
    from structures.collisions import clearance, run_clearance

    s, cs = scenario.structure, scenario.clearance
    pairs = cs.pairs(s)
    c0 = clearance(s, scenario.start_nodes, pairs=pairs, threshold=cs.margin, ground=cs.ground)
    k = int(min(CHECK_SAMPLES, math.floor(scenario.duration / scenario.output_step + 1e-9) + 1))
    times = np.linspace(0.0, scenario.duration, max(k, 2))
    rc = run_clearance(s, reference_shapes(scenario, times), times, threshold=cs.margin, ground=cs.ground,
                       pairs=pairs)
    finite = math.isfinite(c0.minimum)
    close = sorted(zip(c0.close_clearance.tolist(), c0.close_labels(s.beta)))
    return {"settings": cs.to_dict(),
            "initial": {"min_clearance_m": c0.minimum if finite else None,
                        "min_clearance_pair": list(c0.labels) if finite else None,
                        "close_pairs": [{"pair": "-".join(p), "clearance_m": v} for v, p in close]},
            "reference": {"samples": len(times), "duration_s": scenario.duration, **rc.summary()},
            "exempt_pairs": ["-".join(pairs.label(int(i)) for i in p) for p in pairs.exempt_pairs()]}


def _clearance_check_lines(r: dict[str, Any]) -> list[str]:
    """:func:`clearance_check`'s report in words (members as b1.., s1..)."""
    i, ref = r["initial"], r["reference"]
    margin = r["settings"]["margin"]
    if i["min_clearance_m"] is None:
        lines = ["clearance of the initial shape: no two members can touch"]
    else:
        lines = [f"clearance of the initial shape: least {_mm(i['min_clearance_m'])} "
                 f"({i['min_clearance_pair'][0]}-{i['min_clearance_pair'][1]})"
                 + ("; CONTACT" if i["min_clearance_m"] <= 0 else "")]
    if i["close_pairs"]:
        shown = ", ".join(f"{p['pair']} {_mm(p['clearance_m'])}" for p in i["close_pairs"][:8])
        more = f" and {len(i['close_pairs']) - 8} more" if len(i["close_pairs"]) > 8 else ""
        lines.append(f"  pairs closer than the margin ({_mm(margin)}): {shown}{more}")
    lines.append(f"clearance of the reference trajectory ({ref['samples']} shapes over {ref['duration_s']:g} s: "
                 "the position targets over the initial nodes; coordinates no objective sets are held at their "
                 "start, and bar lengths are not kept):")
    lines.append("  " + clearance_line(ref).replace(" frames", " shapes").replace(" frame", " shape"))
    ex = r["exempt_pairs"]
    if ex:
        more = f" and {len(ex) - 12} more" if len(ex) > 12 else ""
        lines.append(f"design crossings left unmeasured (they cross in the design's own shape, built in layers; "
                     f"clearance.design_crossings \"count\" measures them): {', '.join(ex[:12])}{more}")
    return lines


def _feasible(diagnosis: Any) -> bool:
    """``diagnosis.feasible`` (or its ``as_dict()["feasible"]``)."""
    if hasattr(diagnosis, "feasible"):
        return bool(diagnosis.feasible)
    return bool(diagnosis.as_dict().get("feasible"))


# ====================================================================== analyse

_ANALYSE_EPILOG = """\
loads: --gravity GX,GY,GZ (m/s^2) and --load LABEL=FX,FY,FZ (N, on node LABEL, e.g. n3; repeat it); a
scenario's own gravity and external_forces are the load case when neither is given. The modes are those of
the design's prestressed equilibrium (its reference shape, no loads); the forces and the sizing are under the
load case (the prestress plus the least change of the string tensions that balances it, Eq. 3.2).
As built: the same load on the design's own members (bars solid rods of its bar radii, strings of the area
their stiffness gives, A = k rho / E): utilisation per member, safety factor, governing member.
materials: %s; --materials FILE.json adds your own ({"materials": [{"name": ..., "density": kg/m^3,
"youngs_modulus": Pa, "yield_strength": Pa or null, "breaking_strength": Pa, "source": ...}]}).
--csv OUT.csv writes one row per member (as built and sized)."""

#: the analysis options of ``analyse``; ``export --analysis`` analyses with these
_ANALYSE_DEFAULTS = {"bar_material": "aluminium_6061_t6", "string_material": "dyneema_sk75", "wall_ratio": 1.0,
                     "safety_factor": 2.0}


def _add_analyse_parser(sub) -> None:
    from structures.materials import MATERIALS

    p = sub.add_parser("analyse", help="modes, stability, member forces and minimal-mass sizing of a design",
                       description="Analyse FILE (a structure or a scenario): its natural modes and stability "
                                   "about its prestressed equilibrium, and, under a load case, its member forces "
                                   "and the lightest bars and strings that carry them at a safety factor.",
                       epilog=_ANALYSE_EPILOG % ", ".join(MATERIALS),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE.json", help="a structure or scenario file")
    p.add_argument("--modes", type=int, default=6, metavar="K", help="how many of the lowest modes to list (6)")
    p.add_argument("--gravity", metavar="GX,GY,GZ", help="uniform gravity of the load case, m/s^2")
    p.add_argument("--load", action="append", default=[], metavar="LABEL=FX,FY,FZ",
                   help="a node load of the load case, N (repeatable)")
    p.add_argument("--bar-material", default=_ANALYSE_DEFAULTS["bar_material"], metavar="NAME",
                   help="bars' material")
    p.add_argument("--string-material", default=_ANALYSE_DEFAULTS["string_material"], metavar="NAME",
                   help="strings' material")
    p.add_argument("--materials", metavar="FILE.json", help="user-defined materials, usable by name above")
    p.add_argument("--wall-ratio", type=float, default=_ANALYSE_DEFAULTS["wall_ratio"], metavar="R",
                   help="bars as tubes of wall = R x outer radius (1: solid rods)")
    p.add_argument("--safety-factor", type=float, default=_ANALYSE_DEFAULTS["safety_factor"], metavar="SF",
                   help="for the sizing (2)")
    p.add_argument("--bar-radius", type=float, metavar="M",
                   help="as built: the radius (m) of bars whose own radius is 0 (unset; the shipped designs)")
    p.add_argument("--json", action="store_true", help="print the analysis as JSON")
    p.add_argument("--csv", metavar="OUT.csv", help="also write the analysis per member as CSV")
    p.set_defaults(run=_cmd_analyse)


def _vector3(text: str, flag: str) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")], dtype=float)
    except ValueError:
        v = np.zeros(0)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise StructureError(f"{flag} {text}: expected three finite numbers X,Y,Z")
    return v


def _load_case(args: argparse.Namespace, s: Structure, scenario: Scenario | None):
    """The load case of ``analyse``: the options, else the scenario's gravity and external forces."""
    from structures.strength import LoadCase

    if args.gravity is None and not args.load:
        if scenario is not None and (scenario.gravity is not None or scenario.external_forces is not None):
            return LoadCase(gravity=scenario.gravity, W=scenario.external_forces)
        return None
    W = None
    for item in args.load:
        label, eq, vec = item.partition("=")
        if not eq or label not in s.labels:
            raise StructureError(f"--load {item}: expected LABEL=FX,FY,FZ with LABEL a node of the design "
                                 f"({s.labels[0]} .. {s.labels[-1]})")
        W = np.zeros((3, s.n)) if W is None else W
        W[:, s.labels.index(label)] += _vector3(vec, f"--load {label}=")
    g = None if args.gravity is None else _vector3(args.gravity, "--gravity")
    return LoadCase(gravity=g, W=W)


def _mode_lines(m: Any, labels: Sequence[str], most: int) -> list[str]:
    """The zero modes counted, then one line for each of the ``most`` lowest others: frequency, and the node
    that moves most."""
    out = [f"modes: {m.dof} degrees of freedom; {m.zero_modes} zero ({m.rigid_body_modes} rigid-body, "
           f"{m.zero_modes - m.rigid_body_modes} mechanism)"]
    shown = [k for k, f in enumerate(m.frequencies_hz) if f != 0][:most]
    for k in shown:
        f = m.frequencies_hz[k]
        amp = np.linalg.norm(m.shapes[k], axis=0)
        plane = " · out of plane" if m.out_of_plane[k] else ""
        out.append(f"  mode {k + 1}: {f:.4g} Hz{' (negative stiffness)' if f < 0 else ''}, largest at "
                   f"{labels[int(np.argmax(amp))]}{plane}")
    return out


def _analysis_lines(a: Any, report: dict[str, Any], source: str, most: int) -> list[str]:
    """``analyse``'s text: counts, stability, the ``most`` lowest modes, the sizing and the strength as built."""
    s = a.structure
    lines = [f"{s.name or source}: {s.n} nodes, {s.beta} bars, {s.alpha} strings, {len(s.pinned)} pinned",
             *("stability: " + line if i == 0 else "  " + line for i, line in enumerate(a.stability.lines()))]
    if a.modes is not None:
        lines += _mode_lines(a.modes, s.labels, most)
    if a.sizing is not None:
        lines.append(f"load case: {report['load']}")
        lines += a.sizing.lines()
        if a.strength is None:
            lines.append(a.strength_note)
        else:
            lines.append(f"as built (bars {a.bar_material} rods of the design's bar radii, strings "
                         f"{a.string_material} of area k rho / E, Eq. A.1):")
            lines += ["  " + line for line in a.strength.lines(header=False)]
    return lines


def _cmd_analyse(args: argparse.Namespace) -> int:
    from structures.materials import material, read_materials
    from structures.reports import analyse_design, analysis_csv

    obj = load_any(args.file)
    scenario = obj if isinstance(obj, Scenario) else None
    s = obj.structure if scenario is not None else obj
    if args.modes < 1:
        raise StructureError(f"--modes {args.modes}: must be at least 1")
    if args.csv is not None:
        _check_target(Path(args.csv), "--csv")
    user = read_materials(args.materials) if args.materials is not None else {}
    load = _load_case(args, s, scenario)
    a = analyse_design(s, load, safety_factor=args.safety_factor, bar_material=material(args.bar_material, user),
                       string_material=material(args.string_material, user), wall_ratio=args.wall_ratio,
                       bar_radius=args.bar_radius)
    report = a.report()
    lines = _analysis_lines(a, report, args.file, args.modes)
    if args.csv is not None:
        _write_via_temp(Path(args.csv), "--csv", lambda tmp: tmp.write_text(analysis_csv(a), encoding="utf-8"))
        lines.append(f"wrote {args.csv} ({s.beta + s.alpha} rows)")
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False, default=json_default))
    else:
        print("\n".join(lines))
    return 0


# ====================================================================== export

MESH_FORMATS = ("glb", "obj", "stl", "ply")
VIEWS = ("iso", "front", "side", "top")
_VIDEO_DEFAULTS = {"view": "iso", "width": 1280, "height": 720}
_PLAYBACK_DEFAULTS = {"fps": 30.0, "speed": 1.0}

_EXPORT_EPILOG = """\
outputs and names (in --out DIR; default the run folder, or the current folder for a structure file):
  --mesh FMT   a run: frames_FMT.zip holding frame_0000.FMT, frame_0001.FMT ... (numbered in order) and
               frames.csv (file, sample, t_s); one selected sample, or a structure file: one mesh file
               (mesh.FMT for a run, STEM.FMT for STEM.json)
  --csv        nodes.csv (t_s,node,label,x_m,y_m,z_m) and strings.csv
               (t_s,string,a,b,gamma_N_per_m,tension_N,rest_length_command_m)
  --json       trajectory.json (format tensegrity-trajectory/1)
  --analysis   analysis.json (the report of tensegrity analyse --json) and analysis.csv (one row per
               member) of the design: a run's structure under the gravity it ran with, a scenario's under
               its gravity and external forces, a structure unloaded; default materials and safety factor
  --out may name a file instead of a folder when it receives a single output (one mesh file, the frames
  zip, or the JSON).

conventions: metres; z up, as built, except GLB, which is rotated to glTF's y up ((x, y, z) -> (x, z, -y);
Blender's glTF importer turns it back to z up). One named object per member: bar_I, string_J, node_K.
Strings coloured by tension (viridis over [0, largest tension of the exported samples]), slack strings
grey and thinner, pinned nodes red.

examples:
  tensegrity export runs/arm --mesh glb --frames 0::10 --csv
  tensegrity export runs/arm --video arm.mp4 --view iso --speed 0.5
  tensegrity export assets/tbar.json --mesh obj --out tbar.obj
Nothing is written unless every option checks out; each file is written atomically."""


def _add_export_parser(sub: Any) -> None:
    from structures.limits import FPS_RANGE, MAX_VIDEO_FRAMES, SPEED_RANGE

    p = sub.add_parser(
        "export", help="export a run or a structure: meshes, CSV/JSON tables, video, replay page, MJCF",
        description="Export RUN_DIR (written by tensegrity simulate) or a structure or scenario file (meshes\n"
                    "and MJCF only) for Blender, glTF viewers, spreadsheets and papers.",
        epilog=_EXPORT_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("source", metavar="RUN_DIR|STRUCTURE.json",
                   help="a run folder (trajectory.npz + structure.json) or a structure or scenario file")
    p.add_argument("--mesh", choices=MESH_FORMATS, metavar="{glb,obj,stl,ply}",
                   help="meshes of the selected samples (a zip of numbered frames) or of the structure")
    p.add_argument("--frames", metavar="START:STOP:STEP",
                   help="samples for --mesh, --csv and --json, Python slice rules (e.g. 0::10, 100:, or one "
                        "index K); default every sample; out-of-range START/STOP is an error")
    p.add_argument("--out", metavar="PATH|DIR",
                   help="folder for the --mesh/--csv/--json/--analysis files (created if its parent exists), or "
                        "a file name when there is a single such output; default the run folder (a structure: .)")
    p.add_argument("--csv", action="store_true", help="write nodes.csv and strings.csv (a run only)")
    p.add_argument("--json", action="store_true", help="write trajectory.json (a run only)")
    p.add_argument("--analysis", action="store_true",
                   help="write analysis.json and analysis.csv: modes, stability, sizing, strength as built")
    p.add_argument("--bar-radius", type=float, metavar="M",
                   help="with --analysis: as built, the radius (m) of bars whose own radius is 0 (as analyse's)")
    p.add_argument("--video", metavar="OUT.mp4",
                   help="render the run to a video file (a run only): H.264 for .mp4/.m4v/.mov, VP9 for .webm; "
                        "both play in browsers")
    p.add_argument("--view", choices=VIEWS, help="video camera view (default iso)")
    p.add_argument("--width", type=_positive_int, metavar="PX", help="video width, pixels (default 1280)")
    p.add_argument("--height", type=_positive_int, metavar="PX", help="video height, pixels (default 720)")
    p.add_argument("--fps", type=_positive_number, metavar="FPS",
                   help=f"frames per second of --video and --html, {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} "
                        f"(default 30; at most {MAX_VIDEO_FRAMES:,} frames in all)")
    p.add_argument("--speed", type=_positive_number, metavar="X",
                   help=f"playback speed of --video and --html, simulated seconds per second, "
                        f"{SPEED_RANGE[0]:g} to {SPEED_RANGE[1]:g} (default 1)")
    p.add_argument("--html", metavar="REPLAY.html", help="write a self-contained replay page (a run only)")
    p.add_argument("--mjcf", metavar="MODEL.xml",
                   help="write the structure as a MuJoCo MJCF model; a scenario's gravity goes with it and "
                        "its initial state becomes the keyframe 'initial' (mj_resetDataKeyframe)")
    p.add_argument("--min-radius", type=_positive_number, default=0.01, metavar="M",
                   help="smallest radius bars are drawn with in --mesh, m (default 0.01; strings get half)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=_cmd_export)


def _lazy(module: str, function: str, flag: str) -> Callable[..., Any]:
    """``structures.export.<module>.<function>``, or StructureError "not available" when it is missing."""
    import importlib

    name = f"structures.export.{module}"
    try:
        mod = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name not in (name, "structures.export"):
            raise StructureError(f"{flag}: not available ({exc.name} is not installed)") from None
        raise StructureError(f"{flag}: not available ({name} is not installed)") from None
    fn = getattr(mod, function, None)
    if fn is None:
        raise StructureError(f"{flag}: not available ({name} has no {function})")
    return fn


def _check_target(path: Path, flag: str, will_create: Path | None = None) -> None:
    """A file about to be written: its folder must exist (or be the --out folder we create), and it must
    not be a folder."""
    if path.is_dir():
        raise StructureError(f"{flag} {path}: is a folder, expected a file name")
    folder = path.parent
    if will_create is not None and folder == will_create:
        return
    if not folder.is_dir():
        raise StructureError(f"{flag} {path}: cannot write: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise StructureError(f"{flag} {path}: cannot write: folder {str(folder)!r} is not writable")


def _write_via_temp(path: Path, flag: str, write: Callable[[Path], Any]) -> None:
    """Let ``write`` produce a temporary file beside ``path`` (same suffix), renamed over ``path`` when it
    is done (structures.fileio.atomic_path); on any failure ``path`` is left as it was. The exporter's
    error messages name ``path``, not the temporary file."""
    tmp: Path | None = None
    try:
        with atomic_path(path, flag) as tmp:
            write(tmp)
            if not tmp.is_file() or tmp.stat().st_size == 0:
                raise StructureError(f"{flag} {path}: the exporter wrote nothing")
    except StructureError as exc:
        message = str(exc)
        if tmp is not None:
            message = message.replace(str(tmp), str(path)).replace(tmp.name, path.name)
        if message.startswith("path: "):
            message = f"{flag} " + message[len("path: "):]
        raise StructureError(message) from None


def _tqdm(total: float, desc: str, quiet: bool) -> Any:
    if quiet:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, leave=False, dynamic_ncols=True)


def _bar_callback(bar: Any) -> Callable[..., None] | None:
    """A progress callback for ``bar`` taking ``(done, total)`` counts (the bar's total follows them) or one
    fraction in [0, 1] (of the bar's total)."""
    if bar is None:
        return None

    def progress(done: float, of: float | None = None, *_: Any) -> None:
        if of:
            if bar.total != of:
                bar.total = of
                bar.refresh()
            target = min(max(done, 0), of)
        else:
            target = min(max(float(done), 0.0), 1.0) * bar.total
        if target > bar.n:
            bar.update(target - bar.n)

    return progress


def _export_scenario(text: str) -> Scenario | None:
    """The scenario file ``text`` names, or None when it names a structure file or a run folder."""
    path = Path(text)
    if path.is_dir():
        return None
    obj = load_any(path)
    return obj if isinstance(obj, Scenario) else None


def _load_export_source(text: str) -> tuple[Any, Structure, np.ndarray, str]:
    """(trajectory or None, structure, node matrix for a structure export, name stem)."""
    path = Path(text)
    if path.is_dir():
        from structures.simulate import Trajectory

        traj = Trajectory.load(path)
        return traj, traj.structure, traj.N[-1], "mesh"
    if not path.exists():
        raise StructureError(f"{text}: no such run folder or structure file")
    obj = load_any(path)
    if isinstance(obj, Scenario):
        s = obj.structure
        N = np.array(s.N) if obj.initial_nodes is None else np.array(obj.initial_nodes)
        return None, s, N, path.stem
    return None, obj, np.array(obj.N), path.stem


def _export_analysis(traj: Any, structure: Structure, source: str, bar_radius: float | None = None
                     ) -> dict[str, str]:
    """``export --analysis``: {"analysis_json": the report of ``analyse --json``, "analysis_csv": its CSV}
    of the design with :data:`_ANALYSE_DEFAULTS`, under its load case (a run: the gravity it ran with; a
    scenario: its gravity and external forces; a structure: none). Computed before anything is written."""
    from structures.reports import analyse_design, analysis_csv
    from structures.strength import LoadCase

    scenario = None if traj is not None else _export_scenario(source)
    if traj is not None:
        load = None if traj.gravity is None else LoadCase(gravity=traj.gravity)
    elif scenario is not None and (scenario.gravity is not None or scenario.external_forces is not None):
        load = LoadCase(gravity=scenario.gravity, W=scenario.external_forces)
    else:
        load = None
    a = analyse_design(structure, load, **_ANALYSE_DEFAULTS, bar_radius=bar_radius)
    report = json.dumps(a.report(), indent=2, allow_nan=False, default=json_default) + "\n"
    return {"analysis_json": report, "analysis_csv": analysis_csv(a)}


def _cmd_export(args: argparse.Namespace) -> int:
    traj, structure, N_struct, stem = _load_export_source(args.source)
    is_run = traj is not None
    wants = {"--mesh": args.mesh is not None, "--csv": args.csv, "--json": args.json,
             "--video": args.video is not None, "--html": args.html is not None, "--mjcf": args.mjcf is not None,
             "--analysis": args.analysis}
    if not any(wants.values()):
        raise StructureError("export: nothing to export: give --mesh, --csv, --json, --analysis, --video, --html "
                             "or --mjcf")
    if args.bar_radius is not None and not args.analysis:
        raise StructureError("--bar-radius: only with --analysis (it sets the bars' section as built)")
    if not is_run:
        run_only = [f for f in ("--csv", "--json", "--video", "--html") if wants[f]]
        if args.frames is not None:
            run_only.insert(0, "--frames")
        if run_only:
            raise StructureError(f"{run_only[0]}: needs a run folder (written by tensegrity simulate); "
                                 f"{args.source} is a structure file")
    for flag in _VIDEO_DEFAULTS:
        if getattr(args, flag) is not None and not wants["--video"]:
            raise StructureError(f"--{flag}: only applies to --video")
    for flag in _PLAYBACK_DEFAULTS:
        if getattr(args, flag) is not None and not (wants["--video"] or wants["--html"]):
            raise StructureError(f"--{flag}: only applies to --video and --html")
    if args.frames is not None and not (wants["--mesh"] or wants["--csv"] or wants["--json"]):
        raise StructureError("--frames: only applies to --mesh, --csv and --json")
    if wants["--video"] or wants["--html"]:  # ranges and frame count, before OpenCV or viser sees them
        from structures.limits import check_playback

        fps = args.fps if args.fps is not None else _PLAYBACK_DEFAULTS["fps"]
        speed = args.speed if args.speed is not None else _PLAYBACK_DEFAULTS["speed"]
        try:
            check_playback(float(traj.t[-1] - traj.t[0]), fps, speed,
                           "the video" if wants["--video"] else "the replay page")
        except StructureError as exc:
            field, _, why = str(exc).partition(": ")
            flag = {"fps": "--fps", "speed": "--speed"}.get(field, "--fps/--speed")
            raise StructureError(f"{flag}: {why}") from None

    from structures.export import meshes

    frames = meshes.parse_frames(args.frames) if args.frames is not None else None
    try:
        idx = meshes.frame_indices(len(traj.t), frames) if is_run else None
    except StructureError as exc:
        raise StructureError(f"--frames {args.frames}: {str(exc).removeprefix('frames: ')}") from None

    # ------------------------------------------------ plan the files (nothing is written yet)
    mesh_zip = is_run and wants["--mesh"] and len(idx) > 1
    file_outputs: list[tuple[str, str]] = []  # (kind, default name)
    if wants["--mesh"]:
        if mesh_zip:
            file_outputs.append(("mesh", f"frames_{args.mesh}.zip"))
        else:
            file_outputs.append(("mesh", f"{stem}.{args.mesh}"))
    if wants["--csv"]:
        file_outputs += [("nodes_csv", "nodes.csv"), ("strings_csv", "strings.csv")]
    if wants["--json"]:
        file_outputs.append(("json", "trajectory.json"))
    if wants["--analysis"]:
        file_outputs += [("analysis_json", "analysis.json"), ("analysis_csv", "analysis.csv")]
    default_dir = Path(args.source) if is_run else Path(".")
    create_dir: Path | None = None
    targets: dict[str, Path] = {}
    if file_outputs:
        out = Path(args.out) if args.out is not None else default_dir
        as_dir = (args.out is None or out.is_dir() or args.out.endswith(("/", os.sep)) or out.suffix == "")
        if as_dir:
            if out.exists() and not out.is_dir():
                raise StructureError(f"--out {args.out}: exists and is not a folder")
            if not out.exists():
                if not out.parent.is_dir():
                    raise StructureError(f"--out {args.out}: cannot create the folder: "
                                         f"{str(out.parent)!r} does not exist")
                create_dir = out
            targets = {kind: out / name for kind, name in file_outputs}
        else:
            if len(file_outputs) > 1:
                what = ("--csv writes two files" if wants["--csv"] else "--analysis writes two files"
                        if wants["--analysis"] else "there are several outputs")
                raise StructureError(f"--out {args.out}: a file name, but {what}; give a folder")
            kind, name = file_outputs[0]
            expected = Path(name).suffix
            if out.suffix.lower() != expected:
                raise StructureError(f"--out {args.out}: expected a {expected} file name for "
                                     f"{'the frames zip' if mesh_zip else 'this output'}, or a folder")
            targets = {kind: out}
    elif args.out is not None:
        raise StructureError("--out: only applies to --mesh, --csv, --json and --analysis (--video, --html and "
                             "--mjcf take their own file names)")
    for kind, path in targets.items():
        _check_target(path, "--out", will_create=create_dir)
    for flag, value in (("--video", args.video), ("--html", args.html), ("--mjcf", args.mjcf)):
        if value is not None:
            targets[flag] = Path(value)
            _check_target(Path(value), flag)
    seen: dict[Path, str] = {}
    for kind, path in targets.items():
        key = Path(os.path.abspath(path))
        if key in seen:
            raise StructureError(f"{path}: given for two outputs ({seen[key]} and {kind})")
        seen[key] = kind
    writers: dict[str, Callable[..., Any]] = {}
    if wants["--video"]:
        writers["video"] = _lazy("video", "write_video", "--video")
        suffixes = getattr(sys.modules.get("structures.export.video"), "SUFFIXES", None)
        if suffixes and targets["--video"].suffix.lower() not in suffixes:
            raise StructureError(f"--video {args.video}: a video file must end in {', '.join(suffixes)}")
    if wants["--html"]:
        writers["html"] = _lazy("replay", "write_replay_html", "--html")
    mjcf_source: Any = structure
    mjcf_options: dict[str, Any] = {}
    if wants["--mjcf"]:  # a scenario's model carries its gravity and its initial state (a keyframe)
        scenario = None if is_run else _export_scenario(args.source)
        writers["mjcf"] = _lazy("mjcf", "write_mjcf" if scenario is None else "write_scenario_mjcf", "--mjcf")
        mjcf_source = structure if scenario is None else scenario
        if is_run:  # a run's model: the gravity it ran under, its first sample as the keyframe
            mjcf_options = {"gravity": traj.gravity, "key_nodes": traj.N[0], "key_velocities": traj.Nd[0]}
        if scenario is not None and scenario.external_forces is not None:
            _warn(f"--mjcf: {args.source}'s external_forces are not in the model (MuJoCo takes constant "
                  "forces through data.xfrc_applied)")
    if wants["--csv"] or wants["--json"]:
        from structures.export import tables
    analysis = _export_analysis(traj, structure, args.source, args.bar_radius) if wants["--analysis"] else {}

    # ------------------------------------------------ write
    if create_dir is not None:
        try:
            create_dir.mkdir()
        except OSError as exc:
            raise StructureError(f"--out {args.out}: cannot create the folder ({exc.strerror or exc})") from None
    written: list[str] = []
    try:
        # the exporters of other modules first: they check some of their options themselves (video size,
        # suffix), and a rejection there must come before anything else is written
        playback = {k: (getattr(args, k) if getattr(args, k) is not None else v)
                    for k, v in _PLAYBACK_DEFAULTS.items()}
        if wants["--video"]:
            video = {k: (getattr(args, k) if getattr(args, k) is not None else v) for k, v in _VIDEO_DEFAULTS.items()}
            bar = _tqdm(1, "video", args.quiet)
            try:
                _write_via_temp(targets["--video"], "--video", lambda tmp: writers["video"](
                    traj, tmp, **video, **playback, progress=_bar_callback(bar)))
            finally:
                if bar is not None:
                    bar.close()
            written.append(str(targets["--video"]))
        if wants["--html"]:
            _write_via_temp(targets["--html"], "--html", lambda tmp: writers["html"](traj, tmp, **playback))
            written.append(str(targets["--html"]))
        if wants["--mjcf"]:
            _write_via_temp(targets["--mjcf"], "--mjcf", lambda tmp: writers["mjcf"](mjcf_source, tmp, **mjcf_options))
            written.append(str(targets["--mjcf"]))
        if wants["--mesh"]:
            path = targets["mesh"]
            if mesh_zip:
                bar = _tqdm(len(idx), f"{args.mesh} frames", args.quiet)
                try:
                    names = meshes.write_mesh_frames(traj, path, frames, args.mesh, min_radius=args.min_radius,
                                                     progress=_bar_callback(bar))
                finally:
                    if bar is not None:
                        bar.close()
                written.append(f"{path} ({len(names)} frames)")
            elif is_run:
                k = int(idx[0])
                meshes.write_mesh(structure, traj.N[k], path, args.mesh, tension=traj.tension[k],
                                  min_radius=args.min_radius)
                written.append(f"{path} (sample {k}, t = {traj.t[k]:g} s)")
            else:
                meshes.write_mesh(structure, N_struct, path, args.mesh, min_radius=args.min_radius)
                written.append(str(path))
        if wants["--csv"]:
            tables.write_nodes_csv(traj, targets["nodes_csv"], frames)
            tables.write_strings_csv(traj, targets["strings_csv"], frames)
            written += [f"{targets['nodes_csv']} ({len(idx) * structure.n} rows)",
                        f"{targets['strings_csv']} ({len(idx) * structure.alpha} rows)"]
        if wants["--json"]:
            tables.write_json(traj, targets["json"], frames)
            written.append(str(targets["json"]))
        for kind, text in analysis.items():
            _write_via_temp(targets[kind], "--analysis",
                            lambda tmp, text=text: tmp.write_text(text, encoding="utf-8"))
            rows = f" ({structure.beta + structure.alpha} rows)" if kind == "analysis_csv" else ""
            written.append(f"{targets[kind]}{rows}")
    finally:
        if create_dir is not None and create_dir.is_dir() and not any(create_dir.iterdir()):
            create_dir.rmdir()  # nothing went in: leave no empty folder behind
    for line in written:
        print(f"wrote {line}")
    return 0


# ====================================================================== complexity

def _add_complexity_parser(sub) -> None:
    p = sub.add_parser("complexity", help="mass against complexity q: one compressive member as a bar, T- and "
                                          "D-iterations, each minimal-mass sized",
                       description="One member of length L under a compressive load P (equal and opposite end "
                                   "loads) as the bar itself (q = 0), T-iterated and D-iterated q = 1..K times "
                                   "(thesis Sec. 4.1, Figs. 4.1/4.2), each minimal-mass sized for the same load "
                                   "at a safety factor (structures.complexity).")
    p.add_argument("--length", type=float, default=1.0, metavar="M", help="the member's length, m (1)")
    p.add_argument("--load", type=float, default=1000.0, metavar="N", help="the compressive load, N (1000)")
    p.add_argument("--q-max", type=int, default=4, metavar="K", help="the largest complexity (4)")
    p.add_argument("--dim", type=int, choices=(2, 3), default=2, help="2D (Figs. 4.1/4.2) or 3D (Sec. 4.2)")
    p.add_argument("--alpha-t", type=float, default=45.0, metavar="DEG", help="T-bar angle (45)")
    p.add_argument("--alpha-d", type=float, default=30.0, metavar="DEG", help="D-bar angle (30)")
    p.add_argument("--best-angles", metavar="DEG,DEG,..",
                   help="instead, the lightest design per q over these angles (both T and D)")
    p.add_argument("--bar-material", default=_ANALYSE_DEFAULTS["bar_material"], metavar="NAME")
    p.add_argument("--string-material", default=_ANALYSE_DEFAULTS["string_material"], metavar="NAME")
    p.add_argument("--wall-ratio", type=float, default=_ANALYSE_DEFAULTS["wall_ratio"], metavar="R",
                   help="bars as tubes of wall = R x outer radius (1: solid rods)")
    p.add_argument("--safety-factor", type=float, default=_ANALYSE_DEFAULTS["safety_factor"], metavar="SF")
    p.add_argument("--stability", action="store_true",
                   help="also the string mass that keeps each sized design stable under SF x the load (slower)")
    p.add_argument("--json", action="store_true", help="print the study as JSON")
    p.set_defaults(run=_cmd_complexity)


def _angles(text: str) -> tuple[float, ...]:
    try:
        angles = tuple(float(x) for x in text.split(","))
    except ValueError:
        angles = ()
    if not angles or len(angles) > 20:
        raise StructureError(f"--best-angles {text[:40]}: expected 1 to 20 angles in degrees, e.g. 10,30,45")
    return angles


def _cmd_complexity(args: argparse.Namespace) -> int:
    from structures import complexity

    options = {"safety_factor": args.safety_factor, "bar_material": args.bar_material,
               "string_material": args.string_material, "dim": args.dim, "wall_ratio": args.wall_ratio,
               "stability": args.stability}
    if args.best_angles is not None:
        study = complexity.best_angles(args.length, args.load, args.q_max, _angles(args.best_angles), **options)
    else:
        study = complexity.mass_study(args.length, args.load, args.q_max, alpha_T=args.alpha_t, alpha_D=args.alpha_d,
                                      **options)
    print(json.dumps(study.as_dict(), indent=2) if args.json else "\n".join(study.lines()))
    return 0


# ====================================================================== sweep

def _add_sweep_parser(sub) -> None:
    p = sub.add_parser("sweep", help="run a design sweep (tensegrity-sweep/1) on Dask and write its table and plots",
                       description="Run every case of a tensegrity-sweep/1 file (a base scenario, the parameters "
                                   "varied, the metrics recorded) on a Dask LocalCluster (one single-threaded "
                                   "worker process per core) or on the scheduler at --scheduler. Rows are "
                                   "written as cases finish; run it again on the same --out to resume: cases "
                                   "already recorded are not run again. Writes results.parquet, results.csv, "
                                   "sweep_*.png and sweep.html (structures.sweep).")
    p.add_argument("sweep", metavar="SWEEP.json", help="a tensegrity-sweep/1 file")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the results (created; resumed if it "
                                                                "holds some)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: "
                                                          "a LocalCluster on this machine)")
    p.add_argument("--workers", type=_positive_int, metavar="N", help="LocalCluster workers (default: one per core)")
    p.add_argument("--serial", action="store_true", help="no Dask: run the cases one by one in this process")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from time import perf_counter

    from structures.sweep import load_sweep, runner
    from structures.sweep.plots import write_plots

    started = perf_counter()  # s: the whole command (the engine's start and warm-up are no case's time)
    if args.scheduler is not None and (args.workers is not None or args.serial):
        raise StructureError("--scheduler: the cluster's workers are its own; leave out --workers and --serial")
    if args.serial and args.workers is not None:
        raise StructureError("--serial: runs the cases one by one in this process; leave out --workers")
    sweep = load_sweep(args.sweep)
    before = len(runner.recorded(sweep, args.out))  # a file or another sweep's folder refused here, before the bar
    if before:
        print(f"{PROG}: resuming: {before} of {sweep.case_count} cases already recorded in {args.out}",
              file=sys.stderr)
    _compile_if_cold()
    bar = _tqdm(sweep.case_count, sweep.name or "sweep", args.quiet)
    try:
        if args.serial:
            done = runner.run_serial(sweep, args.out, progress=_bar_callback(bar))
        else:
            done = runner.run_sweep(sweep, args.out, scheduler=args.scheduler, workers=args.workers,
                                    progress=_bar_callback(bar))
    except KeyboardInterrupt:  # the rows of finished cases are in DIR/parts: say so, and how to go on
        if bar is not None:
            bar.close()
        print(f"{PROG}: interrupted: {len(runner.recorded(sweep, args.out))} of {sweep.case_count} cases recorded in "
              f"{args.out}; run the same command again to resume", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    files = list(done.files) + (write_plots(sweep, done.rows, args.out) if done.rows else [])
    counts = ", ".join(f"{n} {s}" for s, n in done.counts().items() if n)
    print(f"{sweep.name or sweep.source}: {len(done.rows)} cases ({counts}); {done.ran} run now"
          f"{f' on {done.workers} workers' if done.ran and not args.serial else ''}, {done.skipped} recorded "
          f"before; {done.wall_s:.1f} s running cases, {perf_counter() - started:.1f} s in all")
    for f in files:
        print(f"  {f}")
    failed = [r for r in done.rows if r["status"] == "failed"]
    if failed:  # a diverged case is a result; a failed one (its scenario refused, an error) is not
        print(f"{PROG}: {len(failed)} case{'s' if len(failed) > 1 else ''} failed (status 'failed', the reason "
              f"in 'message'), first: {failed[0].get('message', '')}", file=sys.stderr)
        return 1
    return 0


# ====================================================================== calibrate

_CALIBRATE_EPILOG = """\
The lab's procedure: 15-20 views of a printed checkerboard (one of COLS, ROWS even, the other odd; a white
margin around it), held whole in both cameras' view at varied tilts and positions. Pairs are matched by
sorted file name (PNG/JPG). The file's rig is in the left camera's frame (world "left-camera") unless a
view of the board lying face up on the floor registers it to the lab's world (world "board"): --floor NAME
(that pair, left out of the calibration views), the middle of its inner corners at --floor-at X,Y,Z, its
COLS side along world x. --simulate renders that view too (the board centred below the rig, at 0,0,0;
--save-images writes it as floor.png). The file format is tensegrity-calibration/1
(structures.vision.calibration)."""


def _add_calibrate_parser(sub) -> None:
    from structures.vision.cameras import DEFAULT_BASELINE

    p = sub.add_parser("calibrate", help="calibrate the stereo camera from checkerboard views",
                       description="Calibrate a stereo rig as a lab does (cv2.calibrateCamera per camera, then "
                                   "cv2.stereoCalibrate) from LEFT_DIR and RIGHT_DIR's image pairs, or, with "
                                   "--simulate, from board views rendered by the default rig above the structure "
                                   "(Fig. 5.2). Writes a tensegrity-calibration/1 file; prints the reprojection "
                                   "RMS and the recovered baseline.",
                       epilog=_CALIBRATE_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dirs", nargs="*", metavar="LEFT_DIR RIGHT_DIR", help="folders of the two cameras' images")
    p.add_argument("--simulate", action="store_true", help="render the board views with the default rig")
    p.add_argument("--board", metavar="COLSxROWS", help="inner corners of the board (--simulate: 9x6)")
    p.add_argument("--square", type=_positive_number, metavar="M", help="side of a square, m (--simulate: 0.04)")
    p.add_argument("--height", type=_positive_number, metavar="M", help="--simulate: rig height above the floor, "
                                                                        "m (1)")
    p.add_argument("--baseline", type=_positive_number, metavar="M",
                   help=f"--simulate: distance between the lenses, m ({DEFAULT_BASELINE:g})")
    p.add_argument("--views", type=_positive_int, metavar="K", help="--simulate: board views rendered (18)")
    p.add_argument("--noise", type=float, metavar="GREY", help="--simulate: sensor noise, grey levels sigma (0)")
    p.add_argument("--seed", type=int, metavar="S", help="--simulate: seed of the poses and the noise (0)")
    p.add_argument("--save-images", metavar="DIR", dest="save_images",
                   help="--simulate: also write the rendered pairs as DIR/left/*.png and DIR/right/*.png")
    p.add_argument("--floor", metavar="NAME", help="the image pair (a file name in both folders) of the board on "
                                                   "the floor: registers the rig to the world")
    p.add_argument("--floor-at", metavar="X,Y,Z", dest="floor_at",
                   help="with --floor: world position of the middle of the board's inner corners, m (0,0,0)")
    p.add_argument("--out", required=True, metavar="FILE.json", help="the calibration file written")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(run=_cmd_calibrate)


def _board_option(text: str | None, square: float | None) -> Any:
    """The Board of --board COLSxROWS and --square M (both needed; either may be None only with defaults)."""
    from structures.vision.calibration import DEFAULT_BOARD
    from structures.vision.images import Board

    if text is None and square is None:
        return DEFAULT_BOARD
    cols, _, rows = (text or f"{DEFAULT_BOARD.cols}x{DEFAULT_BOARD.rows}").lower().partition("x")
    if not (cols.isdigit() and rows.isdigit()):
        raise StructureError(f"--board {text}: expected COLSxROWS inner corners, e.g. 9x6")
    try:
        return Board(int(cols), int(rows), DEFAULT_BOARD.square if square is None else square)
    except StructureError as exc:
        field, _, why = str(exc).partition(": ")
        flag = f"--square {square:g}" if field == "board.square" else f"--board {text or f'{cols}x{rows}'}"
        raise StructureError(f"{flag}: {why}") from None


def _simulated_pairs(args: argparse.Namespace, board: Any) -> tuple[Any, list, list, tuple]:
    """--simulate: (the true rig, left images, right images, the floor view (L, R, R_wb, t_wb))."""
    from structures.vision.calibration import floor_views, simulated_views
    from structures.vision.cameras import DEFAULT_BASELINE, rig_above
    from structures.vision.images import MarkerStyle

    try:
        rig = rig_above(height=args.height or 1.0, baseline=args.baseline or DEFAULT_BASELINE)
    except ValueError as exc:
        raise StructureError(str(exc)) from None
    try:
        style = MarkerStyle(noise=0.0 if args.noise is None else args.noise)
    except StructureError as exc:
        raise StructureError(f"--noise {args.noise}: {str(exc).partition(': ')[2]}") from None
    seed = args.seed or 0
    floor = floor_views(rig, board, 0.0, style, seed)  # first: a board too large for the floor view says so now
    bar = _tqdm(args.views or 18, "render", args.quiet)
    try:
        lefts, rights = simulated_views(rig, board, args.views or 18, style, seed, progress=_bar_callback(bar))
    finally:
        if bar is not None:
            bar.close()
    return rig, lefts, rights, floor


def _save_pairs(folder: str, lefts: list, rights: list, floor: tuple) -> None:
    """Write the pairs as FOLDER/left/view_000.png ... and FOLDER/right/..., and the floor view as floor.png
    in both, each file atomically."""
    import cv2

    root = Path(folder)
    for side, images, extra in (("left", lefts, floor[0]), ("right", rights, floor[1])):
        try:
            (root / side).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            why = exc.strerror or exc
            raise StructureError(f"--save-images {folder}: cannot create {root / side} ({why})") from None
        names = [f"view_{k:03d}.png" for k in range(len(images))] + ["floor.png"]
        for name, img in zip(names, images + [extra]):
            target = root / side / name
            with atomic_path(target, "--save-images") as tmp:
                if not cv2.imwrite(str(tmp), img):
                    raise StructureError(f"--save-images {target}: cannot write the image")


def _lab_pairs(args: argparse.Namespace, board: Any) -> tuple[list, list, tuple | None]:
    """The lab form: (left images, right images, the floor view (L, R, R_wb, t_wb) or None)."""
    from structures.vision.calibration import board_on_floor, read_image_folder

    if len(args.dirs) != 2:
        raise StructureError(f"calibrate: give LEFT_DIR RIGHT_DIR (two folders), got {len(args.dirs)}; or --simulate")
    if args.board is None or args.square is None:
        raise StructureError("calibrate: a lab's images need --board COLSxROWS and --square M (the printed board)")
    pairs = []
    for folder in args.dirs:
        bar = _tqdm(0, f"read {folder}", args.quiet)
        try:
            pairs.append(read_image_folder(folder, progress=_bar_callback(bar)))
        finally:
            if bar is not None:
                bar.close()
    (names_l, lefts), (names_r, rights) = pairs
    if len(lefts) != len(rights):
        raise StructureError(f"calibrate: {args.dirs[0]} holds {len(lefts)} images but {args.dirs[1]} holds "
                             f"{len(rights)}; pairs are matched by sorted file name")
    if lefts[0].shape != rights[0].shape:
        raise StructureError(f"calibrate: the left images are {lefts[0].shape[1]}x{lefts[0].shape[0]} px, the right "
                             f"{rights[0].shape[1]}x{rights[0].shape[0]} px")
    if args.floor is None:
        return lefts, rights, None
    for folder, names in zip(args.dirs, (names_l, names_r)):
        if args.floor not in names:
            raise StructureError(f"--floor {args.floor}: no such image in {folder}")
    L, R = lefts.pop(names_l.index(args.floor)), rights.pop(names_r.index(args.floor))
    centre = _vector3(args.floor_at, "--floor-at") if args.floor_at is not None else np.zeros(3)
    return lefts, rights, (L, R, *board_on_floor(board, centre))


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from structures.vision.calibration import calibrate_stereo, save_calibration, world_from_board

    out = Path(args.out)
    _check_target(out, "--out")
    sim_only = [f"--{f.replace('_', '-')}" for f in ("height", "baseline", "views", "noise", "seed", "save_images")
                if getattr(args, f) is not None]
    if args.simulate and args.dirs:
        raise StructureError("calibrate: give either --simulate or LEFT_DIR RIGHT_DIR, not both")
    if not args.simulate and sim_only:
        raise StructureError(f"{sim_only[0]}: only applies with --simulate")
    if args.simulate and args.floor is not None:
        raise StructureError("--floor: the lab form's; --simulate renders its own floor view")
    if args.floor_at is not None and args.floor is None:
        raise StructureError("--floor-at: only applies with --floor")
    board = _board_option(args.board, args.square)
    floor = None
    if args.simulate:
        _rig, lefts, rights, floor = _simulated_pairs(args, board)
        if args.save_images:
            _save_pairs(args.save_images, lefts, rights, floor)
    else:
        lefts, rights, floor = _lab_pairs(args, board)
    size = (lefts[0].shape[1], lefts[0].shape[0])
    bar = _tqdm(len(lefts), "calibrate", args.quiet)
    try:
        cal = calibrate_stereo(lefts, rights, board, size, progress=_bar_callback(bar))
    finally:
        if bar is not None:
            bar.close()
    if floor is not None:
        cal = world_from_board(cal, *floor)
    save_calibration(cal, out)
    print(f"{out}: {cal.views_used} of {cal.views_used + cal.views_skipped} views used; RMS left {cal.rms_left:.3f} "
          f"px, right {cal.rms_right:.3f} px, stereo {cal.rms_stereo:.3f} px; baseline {1e3 * cal.rig.baseline:.2f} "
          f"mm; world {cal.world}")
    if cal.world != "board":  # what the file is good for, said now rather than by the loop's refusal later
        _warn(f"{out}: the rig is in the left camera's frame; camera feedback and tensegrity track need it "
              f"registered to the world: add --floor NAME (a pair of the board lying on the floor)")
    return 0


# ====================================================================== camera: videos of a run, track

def camera_line(c: dict[str, Any]) -> str:
    """One line on a run's camera feedback (summary.json's "camera" object): "camera: 300 frames at 60 Hz,
    20 ms latency, estimate error rms 0.4 mm, max 1.3 mm" (and the marker-frames lost, nodes n1..)."""
    line = (f"camera: {c['frames']} frames at {c['rate_hz']:g} Hz, {1e3 * c['latency_s']:g} ms latency, estimate "
            f"error rms {_mm(c['estimate_error_rms_m'])}, max {_mm(c['estimate_error_max_m'])}")
    if c.get("markers_lost"):
        nodes = ", ".join(f"{k} {v}" for k, v in list(c.get("markers_lost_by_node", {}).items())[:6])
        line += f"; {c['markers_lost']} marker-frames lost ({nodes})"
    return line


def _check_folder(path: Path, flag: str) -> None:
    """A folder about to be created (with its parents, as simulate's --out) or written into: not a file."""
    if path.exists() and not path.is_dir():
        raise StructureError(f"{flag} {path}: exists and is not a folder")


def _camera_videos(traj: Any, scenario: Scenario, folder: str, quiet: bool) -> None:
    """``simulate --camera-videos DIR``: the run filmed by the scenario's rig (structures.vision.videos)."""
    from structures.vision.videos import write_camera_videos

    bar = _tqdm(0, "camera videos", quiet)
    try:
        v = write_camera_videos(traj, folder, scenario.camera, progress=_bar_callback(bar))
    except StructureError as exc:
        raise StructureError(f"--camera-videos {exc}") from None
    finally:
        if bar is not None:
            bar.close()
    print(f"  camera videos: {v.frames} frames at {v.rate_hz:g} Hz; wrote {v.left}, {v.right}, {v.rig_file}")


def _add_track_parser(sub: Any) -> None:
    p = sub.add_parser("track", help="track the markers of recorded stereo videos into node tracks",
                       description="Decode LEFT and RIGHT (synchronised videos of the stereo camera), detect the "
                                   "markers at the nodes in each frame, associate them (from the structure's "
                                   "configuration at the first frame), triangulate with the calibration and "
                                   "filter; write the node tracks as a run folder (tensegrity export replays it).")
    p.add_argument("left", metavar="LEFT", help="the left camera's video")
    p.add_argument("right", metavar="RIGHT", help="the right camera's video")
    p.add_argument("--calibration", required=True, metavar="FILE.json",
                   help="the rig, a tensegrity-calibration/1 file in the structure's world (tensegrity calibrate, "
                        "with a board on the floor; or the rig_true.json of simulate --camera-videos)")
    p.add_argument("--structure", required=True, metavar="FILE.json",
                   help="the structure filmed (a structure file, or a scenario: its initial nodes start the "
                        "tracks)")
    p.add_argument("--out", required=True, metavar="DIR", help="output run folder (created if missing)")
    p.add_argument("--process-noise", type=_positive_number, metavar="Q", dest="process_noise",
                   help="the filter's white-noise acceleration density, m^2/s^3 (default the tracker's, 1)")
    p.add_argument("--sigma-px", type=_positive_number, metavar="PX", dest="sigma_px",
                   help="the detections' pixel noise, px (default 0.5)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_cmd_track)


def _cmd_track(args: argparse.Namespace) -> int:
    from structures.vision.calibration import load_calibration
    from structures.vision.tracking import TrackerSettings
    from structures.vision.videos import track_videos

    out = Path(args.out)
    _check_folder(out, "--out")
    try:
        calibration = load_calibration(args.calibration)
    except StructureError as exc:
        raise StructureError(f"--calibration {exc}") from None
    if not Path(args.structure).is_file():
        raise StructureError(f"--structure {args.structure}: no such file")
    obj = load_any(args.structure)
    structure, N0 = (obj.structure, obj.start_nodes) if isinstance(obj, Scenario) else (obj, obj.N)
    tuning = {k: getattr(args, k) for k in ("process_noise", "sigma_px") if getattr(args, k) is not None}
    bar = _tqdm(0, "track", args.quiet)
    try:
        r = track_videos(args.left, args.right, calibration, structure, N0, TrackerSettings(**tuning),
                         progress=_bar_callback(bar))
    finally:
        if bar is not None:
            bar.close()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StructureError(f"--out {args.out}: cannot create the folder ({exc.strerror or exc})") from None
    files = r.trajectory.save(out)
    for w in r.trajectory.warnings:
        _warn(w)
    lost = int(r.lost.sum())
    print(f"tracked {r.frames} frames ({r.rate_hz:g} Hz, {structure.n} markers): {lost} marker-frames lost; "
          f"{r.fps:.0f} frames/s; wrote {', '.join(str(f) for f in files)}")
    return 0


if __name__ == "__main__":  # python -m studio.cli COMMAND ...: the same as tensegrity COMMAND ...
    raise SystemExit(main())
