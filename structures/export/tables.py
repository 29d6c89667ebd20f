"""A run as tables: tidy CSV (one row per sample and node, one per sample and string) and one JSON document.

Every number is written with Python's shortest round-trip repr, so reading a CSV back gives the stored
float64 values exactly. Units are in the column names (``x_m``, ``gamma_N_per_m`` ...) and in the JSON's
``units`` block.

The rest-length column is the motor schedule: ``rest_length_command`` of a closed-loop run when the run
holds it, otherwise the string law solved for rho at each sample (:func:`structures.strings.rest_lengths`,
``rho_j = |s_j| (1 - gamma_j / k_j) + z_j (s_j.s'_j / |s_j|) / k_j``): the rest length that delivers gamma_j
(for a free run, the strings' constant rest lengths while taut; for a slack string, gamma = 0, its own
length, the shortest rest length that keeps it slack). Strings with k = 0 report their structure rest length.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import strings
from ..fileio import atomic_write_text
from ..model import StructureError
from .meshes import frame_indices

if TYPE_CHECKING:
    from ..simulate import Trajectory

__all__ = [
    "NODE_COLUMNS",
    "STRING_COLUMNS",
    "TRAJECTORY_FORMAT",
    "nodes_csv",
    "rest_length_schedule",
    "strings_csv",
    "trajectory_dict",
    "write_json",
    "write_nodes_csv",
    "write_strings_csv",
]

NODE_COLUMNS = ("t_s", "node", "label", "x_m", "y_m", "z_m")
STRING_COLUMNS = ("t_s", "string", "a", "b", "gamma_N_per_m", "tension_N", "rest_length_command_m")
TRAJECTORY_FORMAT = "tensegrity-trajectory/1"
UNITS = {"t": "s", "positions": "m", "velocities": "m/s", "reference": "m", "gamma": "N/m", "tension": "N",
         "rest_length_command": "m", "energy": "J", "bar_error": "m"}


def rest_length_schedule(traj: Trajectory) -> np.ndarray:
    """(T, alpha) rest lengths, m: ``traj.extra["rest_length_command"]`` when present, else Eq. A.2 inverted
    (see the module docstring)."""
    s = traj.structure
    cmd = traj.extra.get("rest_length_command")
    if cmd is not None and np.shape(cmd) == (len(traj.t), s.alpha):
        return np.asarray(cmd, dtype=float)
    if s.alpha == 0:
        return np.zeros((len(traj.t), 0))
    a, b = s.strings[:, 0], s.strings[:, 1]
    S = traj.N[:, :, b] - traj.N[:, :, a]  # (T, 3, alpha)
    L = np.sqrt(np.einsum("tdj,tdj->tj", S, S))
    rate = np.divide(np.einsum("tdj,tdj->tj", S, traj.Nd[:, :, b] - traj.Nd[:, :, a]), L,
                     out=np.zeros_like(L), where=L > 0)  # m/s: s.s'/||s||
    rho = strings.rest_lengths(traj.gamma, L, s.stiffness, s.damping, rate)  # Eq. A.2 solved for rho
    return np.where(s.stiffness > 0, rho, s.rest_length)


def _num(x: float) -> str:
    """Shortest round-trip text of a float; NaN as an empty cell."""
    x = float(x)
    return repr(x) if np.isfinite(x) else ("" if np.isnan(x) else ("inf" if x > 0 else "-inf"))


def _csv_label(text: str) -> str:
    if any(c in text for c in ',"\n\r'):
        return '"' + text.replace('"', '""') + '"'
    return text


def nodes_csv(traj: Trajectory, frames: slice | None = None) -> str:
    """Tidy node table: header ``t_s,node,label,x_m,y_m,z_m``, then one row per (sample, node), samples in
    time order and nodes in structure order within a sample."""
    s = traj.structure
    labels = [_csv_label(lab) for lab in s.labels]
    out = io.StringIO()
    out.write(",".join(NODE_COLUMNS) + "\n")
    for k in frame_indices(len(traj.t), frames):
        t = _num(traj.t[k])
        X = traj.N[k]
        for i in range(s.n):
            out.write(f"{t},{i},{labels[i]},{_num(X[0, i])},{_num(X[1, i])},{_num(X[2, i])}\n")
    return out.getvalue()


def strings_csv(traj: Trajectory, frames: slice | None = None) -> str:
    """Per-string table: header ``t_s,string,a,b,gamma_N_per_m,tension_N,rest_length_command_m`` (a, b: the
    string's node indices), one row per (sample, string)."""
    s = traj.structure
    rho = rest_length_schedule(traj)
    out = io.StringIO()
    out.write(",".join(STRING_COLUMNS) + "\n")
    for k in frame_indices(len(traj.t), frames):
        t = _num(traj.t[k])
        g, f, r = traj.gamma[k], traj.tension[k], rho[k]
        for j, (a, b) in enumerate(s.strings):
            out.write(f"{t},{j},{a},{b},{_num(g[j])},{_num(f[j])},{_num(r[j])}\n")
    return out.getvalue()


def _nested(a: np.ndarray) -> Any:
    """A float array as nested lists, NaN/inf as null (JSON has no NaN)."""
    a = np.asarray(a, dtype=float)
    obj = a.astype(object)
    obj[~np.isfinite(a)] = None
    return obj.tolist()


def trajectory_dict(traj: Trajectory, frames: slice | None = None) -> dict[str, Any]:
    """The ``tensegrity-trajectory/1`` document. Positions are (T, n, 3): ``nodes.positions[t][i] = [x, y, z]``;
    per-string arrays are (T, alpha); ``reference`` (closed-loop runs) is (T, n, 3) with null where no
    objective sets a coordinate."""
    from ..formats import structure_to_dict

    s = traj.structure
    idx = frame_indices(len(traj.t), frames)
    doc: dict[str, Any] = {
        "format": TRAJECTORY_FORMAT,
        "units": dict(UNITS),
        "status": traj.status,
        "samples": [int(k) for k in idx],
        "t": _nested(traj.t[idx]),
        "nodes": {"labels": list(s.labels), "pinned": [int(p) for p in s.pinned],
                  "positions": _nested(np.swapaxes(traj.N[idx], 1, 2)),
                  "velocities": _nested(np.swapaxes(traj.Nd[idx], 1, 2))},
        "bars": {"nodes": s.bars.tolist()},
        "strings": {"nodes": s.strings.tolist(), "gamma": _nested(traj.gamma[idx]),
                    "tension": _nested(traj.tension[idx]),
                    "rest_length_command": _nested(rest_length_schedule(traj)[idx])},
        "energy": _nested(traj.energy[idx]),
        "bar_error": _nested(traj.bar_error[idx]),
        "structure": structure_to_dict(s),
    }
    ref = traj.extra.get("reference")
    if ref is not None and np.shape(ref) == traj.N.shape:
        doc["nodes"]["reference"] = _nested(np.swapaxes(np.asarray(ref)[idx], 1, 2))
    return doc


def write_nodes_csv(traj: Trajectory, path: str | os.PathLike, frames: slice | None = None) -> Path:
    """:func:`nodes_csv` written atomically to ``path``."""
    atomic_write_text(path, nodes_csv(traj, frames))
    return Path(path)


def write_strings_csv(traj: Trajectory, path: str | os.PathLike, frames: slice | None = None) -> Path:
    """:func:`strings_csv` written atomically to ``path``."""
    atomic_write_text(path, strings_csv(traj, frames))
    return Path(path)


def write_json(traj: Trajectory, path: str | os.PathLike, frames: slice | None = None) -> Path:
    """:func:`trajectory_dict` written atomically to ``path`` (compact JSON, no NaN)."""
    try:
        text = json.dumps(trajectory_dict(traj, frames), allow_nan=False, separators=(",", ":")) + "\n"
    except ValueError as exc:  # pragma: no cover - _nested removes NaN
        raise StructureError(f"{path}: cannot be written as JSON ({exc})") from None
    atomic_write_text(path, text)
    return Path(path)
