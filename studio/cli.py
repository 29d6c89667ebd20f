"""The ``tensegrity`` command line.

Subcommands: ``preset`` (list presets, or write one to a file), ``info`` (what a structure or scenario file
holds, and whether it is in static equilibrium), ``simulate`` (run a scenario, open or closed loop, write the
trajectory) and ``check`` (whether a scenario's control objectives can be met, before running it).
Room is kept for ``export`` and ``studio``.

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
from structures.fileio import atomic_write_text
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


def _positive_seconds(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return x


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
    p.add_argument("--integrator", choices=INTEGRATORS, help="override the scenario's integrator")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_cmd_simulate)

    p = sub.add_parser("check", help="check a scenario's control objectives before running it",
                       description="Diagnose SCENARIO.json's control section at its initial state: whether "
                                   "Gamma gamma = mu can be met within the bounds, and what to change if not. "
                                   "Exit 0 when feasible, 1 when not.")
    p.add_argument("scenario", metavar="SCENARIO.json", help="a tensegrity-scenario/1 file with a control section")
    p.add_argument("--json", action="store_true", help="print the diagnosis as JSON")
    p.add_argument("--no-suggest", action="store_true", help="do not suggest changes")
    p.set_defaults(run=_cmd_check)
    return parser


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
    report = info_report(load_any(args.file), source=args.file)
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
    """What ``tensegrity info`` shows, as a JSON-ready dict."""
    s = obj.structure if isinstance(obj, Scenario) else obj
    report: dict[str, Any] = {"file": source, "kind": "scenario" if isinstance(obj, Scenario) else "structure"}
    report.update(s.summary())
    report["pinned_nodes"] = [int(p) for p in s.pinned]
    report["free_nodes"] = len(s.free)
    report["planar"] = s.planar
    report["joints"] = _joints(s)
    report["equilibrium"] = _equilibrium(obj)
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
    pinned = ", ".join(str(p) for p in r["pinned_nodes"])
    rows += [
        ("name", r["name"] or "unnamed"),
        ("nodes", f"{r['nodes']}" + (" (planar, z = 0)" if r["planar"] else "")),
        ("bars", str(r["bars"])),
        ("strings", str(r["strings"])),
        ("pinned", f"{r['pinned']}" + (f" (nodes {pinned})" if pinned else "")),
        ("class", f"{r['class']}"),
        ("dof", f"{r['dof']} (3 x {r['free_nodes']} free nodes)"),
        ("mechanism dof", str(r["mechanism_dof"])),
        ("total mass", f"{r['total_mass_kg']:g} kg"),
        ("joints", ", ".join(f"{c} {k}" for k, c in r["joints"].items()) or "none"),
        ("equilibrium", _equilibrium_text(r["equilibrium"])),
    ]
    width = max(len(k) for k, _ in rows) + 1
    return "\n".join(f"{k + ':':<{width}} {v}" for k, v in rows)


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
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return _error(f"--out {args.out}: cannot create the folder ({exc.strerror or exc})")
    from structures.simulate import simulate  # imported here: the loop pulls in the compiled dynamics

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
        atomic_write_text(files[1], json.dumps(summary, indent=2, allow_nan=False, default=_json_default) + "\n")
    for w in trajectory.warnings:
        _warn(w)
    print(_run_summary(scenario, summary, files))
    if trajectory.status != "ok":
        print(f"{PROG}: the simulation {trajectory.status} (the trajectory up to there was written)",
              file=sys.stderr)
        return 1
    return 0


def _with_overrides(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """Apply ``--duration``, ``--dt`` and ``--integrator``; a clash between them is an option error."""
    changes = {k: getattr(args, k) for k in ("duration", "dt", "integrator") if getattr(args, k) is not None}
    if not changes:
        return scenario
    duration = changes.get("duration", scenario.duration)
    dt = changes.get("dt", scenario.dt)
    if dt > duration:
        raise StructureError(f"--dt: the step ({dt:g} s) exceeds the duration ({duration:g} s)")
    if scenario.output_dt is not None and scenario.output_dt > duration:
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
    figures = [f"{label} {g(key):.3g}{unit}" for key, label, unit in (
        ("max_bar_length_error_m", "max bar-length error", " m"), ("max_pin_error_m", "max pin error", " m"),
        ("energy_drift_relative", "relative energy drift", "")) if isinstance(g(key), (int, float))]
    if figures:
        lines.append("  " + ", ".join(figures))
    if isinstance(g("control"), dict):
        lines += _control_lines(g("control"))
    if isinstance(g("wall_time_s"), (int, float)):
        rt = g("realtime_factor")
        lines.append(f"  wall time {g('wall_time_s'):.3g} s" + (f" ({rt:.3g}x real time)" if rt else ""))
    lines.append("  wrote " + ", ".join(str(f) for f in files))
    return "\n".join(lines)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _figure(x: Any, unit: str = "") -> str:
    return "n/a" if x is None else f"{x:.3g}{unit}"


def _nodes_text(nodes: Sequence[int]) -> str:
    if len(nodes) > 6:
        return f"{len(nodes)} nodes"
    return ("node " if len(nodes) == 1 else "nodes ") + ", ".join(str(i) for i in nodes)


def _control_lines(c: dict[str, Any]) -> list[str]:
    """The closed-loop part of the end summary (see structures.reports.control_summary)."""
    flagged = f"{c['steps_flagged']} steps flagged (fallback) of {c['calls']} controller calls"
    if not c.get("every_step"):
        flagged += " recorded at the stored samples"
    if c.get("steps_soft"):
        flagged += f", {c['steps_soft']} soft"
    lines = [f"  control: {flagged}; residual median {_figure(c['residual_median'])}, "
             f"max {_figure(c['residual_max'])} m/s^2",
             f"  controller time per step: solve median {_figure(c['solve_ms_median'], ' ms')}, "
             f"assemble median {_figure(c['assemble_ms_median'], ' ms')}"]
    for o in c.get("objectives", []):
        what = f"{o['kind']} {o['axes']} of {_nodes_text(o['nodes'])}"
        if "final_error_m" in o:
            lines.append(f"  objective {o['index']} ({what}): final error {_figure(o['final_error_m'], ' m')}")
        elif "final_error_m_per_s" in o:
            lines.append(f"  objective {o['index']} ({what}): final error "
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
    if args.json:
        print(json.dumps(diagnosis.as_dict(), indent=2, allow_nan=False, default=_json_default))
    else:
        print("\n".join(diagnosis.lines()))
    return 0 if _feasible(diagnosis) else 1


def _feasible(diagnosis: Any) -> bool:
    """``diagnosis.feasible`` (or its ``as_dict()["feasible"]``)."""
    if hasattr(diagnosis, "feasible"):
        return bool(diagnosis.feasible)
    return bool(diagnosis.as_dict().get("feasible"))
