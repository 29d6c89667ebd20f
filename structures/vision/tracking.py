"""From the two cameras' detections to an estimate of the node positions and velocities (Sec. 5.2.1).

Per frame, :meth:`Tracker.update` does what the thesis's testbed must do between two control steps:

1. predict every node from the last estimate to the frame's time (:meth:`Tracker.predict`: the filter's
   prediction, pins held, projected onto the bar lengths) and project the prediction into each image;
2. associate each image's detections with the predicted markers (:func:`associate`: the optimal assignment of
   ``scipy.optimize.linear_sum_assignment`` on squared pixel distance, with a gate);
3. triangulate the nodes matched in both images (:func:`triangulate`: ``cv2.undistortPoints`` to normalised
   points, then ``cv2.triangulatePoints``, the linear DLT of Hartley & Zisserman 2004, Sec. 12.2);
4. filter: a constant-velocity Kalman filter over every free node's position and velocity with one joint
   covariance (the continuous white-noise acceleration model of Bar-Shalom, Li & Kirubarajan 2001, Sec. 6.2.2,
   spectral density q m^2/s^3). A node matched in both images is measured by its triangulated position, with
   the pixel noise carried through the stereo geometry as covariance (:func:`measurement_covariance`: the
   depth error law along the viewing ray, z sigma_px / f across it); a node matched in one image only by its
   point in that image (an extended Kalman update onto its viewing ray);
5. use the model: pinned nodes are not in the filter's state (held at their known positions, zero
   velocity); the bar lengths |b_i| = l_i (Eq. 2.16) and b_i . b_i' = 0 (Eq. 2.17) enter as measurements
   without noise (Simon 2010's "perfect measurements", the covariance-weighted projection: a correction goes
   to the coordinates the cameras know least, mostly depth), and the estimate is then projected onto them
   exactly with :func:`structures.integrate.project_state` — the simulator's own M-metric projection, one
   implementation, which here only removes the linearisation's second-order remainder. The projected
   estimate is the filter's mean from then on.

A marker seen in neither or only one image is *lost* for that frame (flagged unseen): it keeps the
prediction, corrected through the bars it is on (and onto its ray if one camera saw it), its covariance
grows, and the association looks for it again in the next frame, in a gate that has grown with it.
Two markers merged into one blob are given to neither (:func:`associate`).

Code and arrays are 0-based (node i is column i); what a person reads calls it n{i+1}. Units: m, s, px.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from ..dynamics import Dynamics
from ..integrate import project_state
from ..materials import positive
from ..model import Structure, StructureError
from ..simulate import _single_threaded_blas
from .cameras import Camera, StereoRig, depth_sigma

__all__ = ["associate", "triangulate", "measurement_covariance", "TrackerSettings", "Estimate", "Tracker",
           "MAX_TRACKED_NODES"]

#: free nodes one tracker follows at most: its joint covariance is (6 n)^2 numbers (400: 46 MB) and each frame
#: costs ~(6 n)^3 — beyond what a lab camera resolves as separate markers anyway
MAX_TRACKED_NODES = 400

#: cv2.undistortPoints' iteration: until the reprojection moves less than 1e-10 px (at most 100 steps; the
#: default is a fixed 5, which leaves ~0.01 px towards the corners of a strongly distorted lens)
_UNDISTORT = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)


def _points(value: np.ndarray, field: str) -> np.ndarray:
    """(k, 2) float pixels from ``value`` ((k, 2), or an empty array); else a one-line StructureError."""
    a = np.asarray(value, dtype=float)
    if a.size == 0:
        return np.zeros((0, 2))
    if a.ndim != 2 or a.shape[1] != 2:
        raise StructureError(f"{field}: expected (k, 2) pixel coordinates, got shape {a.shape}")
    return a


def _gates(gate_px: float | np.ndarray, n: int) -> np.ndarray:
    """(n,) positive finite gate radii, px, from a scalar or an (n,) array; else a one-line error."""
    try:
        g = np.asarray(gate_px, dtype=float)
    except (TypeError, ValueError):
        raise StructureError(f"tracker.gate_px: expected a radius in px, got {gate_px!r}") from None
    if g.ndim == 0:
        return np.full(n, positive(float(g), "tracker.gate_px", "px"))
    if g.shape != (n,) or not (np.isfinite(g).all() and (g > 0).all()):
        raise StructureError(f"tracker.gate_px: expected one positive radius, px, or one per marker ({n}), "
                             f"got shape {g.shape}")
    return g


def associate(predicted: np.ndarray, detections: np.ndarray, gate_px: float | np.ndarray) -> np.ndarray:
    """(n,) int: for each predicted marker (n, 2) px, the index of its detection in ``detections`` (k, 2) px,
    or -1 (none within its gate; a NaN prediction — out of view — is never matched). ``gate_px``: one
    radius for all, px, or one per marker (n,) (the tracker's: a few standard deviations of each prediction).

    The global nearest-neighbour assignment: minimise the sum of squared distances d^2 / g^2 (each in units
    of its marker's gate g) over one-to-one pairs, where leaving a marker unmatched costs 1 (so a cost matrix
    clipped at 1 is the same problem) and a detection may stay unused (clutter), solved by
    ``scipy.optimize.linear_sum_assignment``. Then merges are undone: a detection that a marker left unmatched
    has in its gate, no more than :data:`_MERGE_RATIO` (3) times as far (in gate units) from that marker as
    from the one it was given to, may be both in one blob (two balls overlapping in the image: its centre lies
    between theirs, neither's), so it is given to no marker (both are lost in this image for the frame, rather
    than one placed at a wrong centre); a detection close to its own marker and far from the unmatched one
    stays."""
    P = _points(predicted, "predicted")
    D = _points(detections, "detections")
    gate = _gates(gate_px, len(P))
    out = np.full(len(P), -1, dtype=np.int64)
    cols, d2 = _candidates(P, D, gate)
    near = d2 <= 1.0
    rows = np.flatnonzero(near.any(axis=1))
    if len(rows) == 0:
        return out
    r, c = linear_sum_assignment(np.where(near[rows], d2[rows], 1.0))
    ok = near[rows[r], c]
    match = np.full(len(P), -1)  # a column of d2
    match[rows[r[ok]]] = c[ok]
    lone = (match < 0) & near.any(axis=1)  # markers left unmatched with a detection in their gate
    if lone.any():
        other = np.where(near[lone], d2[lone], np.inf).min(axis=0)  # the nearest such marker, gate units^2
        mine = np.flatnonzero(match >= 0)
        match[mine[other[match[mine]] <= _MERGE_RATIO**2 * d2[mine, match[mine]]]] = -1
    out[match >= 0] = cols[match[match >= 0]]
    return out


#: a marker is matched to one of its this many nearest detections (in its gate) at most ...
_CANDIDATES = 8
#: ... unless markers x detections is at most this: then all pairs are compared directly (a k-d tree's
#: build costs more than a few thousand distances)
_DIRECT_PAIRS = 20_000
#: a detection is taken for two merged markers when an unmatched marker's gate holds it no more than this
#: many times as far (in gate units) as the marker it was given to (a blob's centre between two balls)
_MERGE_RATIO = 3.0


def _candidates(P: np.ndarray, D: np.ndarray, gate: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cols (c,) indices into D, d2 (n, c)): the squared distances, in units of each marker's gate, from the
    predictions P (n, 2) px to the detections D (k, 2) px that are among a marker's :data:`_CANDIDATES`
    nearest within its gate (inf elsewhere), found with a k-d tree: memory grows with n, not n k, so
    thousands of clutter detections cost little (a frame's few dozen are compared directly)."""
    okp = np.flatnonzero(np.isfinite(P).all(axis=1))
    okd = np.flatnonzero(np.isfinite(D).all(axis=1))
    if not len(okp) or not len(okd):
        return np.zeros(0, np.int64), np.full((len(P), 0), np.inf)
    if len(okp) * len(okd) <= _DIRECT_PAIRS:
        d2 = np.full((len(P), len(okd)), np.inf)
        d2[okp] = ((P[okp, None, :] - D[None, okd, :]) ** 2).sum(axis=2) / (gate[okp] ** 2)[:, None]
        return okd, d2
    kk = min(_CANDIDATES, len(okd))
    dist, j = cKDTree(D[okd]).query(P[okp], k=kk, distance_upper_bound=float(gate[okp].max()))
    dist, j = dist.reshape(len(okp), kk), j.reshape(len(okp), kk)
    inside = dist <= gate[okp][:, None]  # False for the missing neighbours (inf)
    r = np.repeat(okp[:, None], kk, axis=1)[inside]
    cols, c = np.unique(okd[j[inside]], return_inverse=True)
    d2 = np.full((len(P), len(cols)), np.inf)
    d2[r, c] = (dist[inside] / gate[r]) ** 2
    return cols, d2


def _normalised(camera: Camera, uv: np.ndarray) -> np.ndarray:
    """(2, m) normalised image points (x/z, y/z in the camera frame) of distorted pixels uv (m, 2)."""
    intr = camera.intrinsics
    pts = cv2.undistortPoints(np.ascontiguousarray(uv, dtype=float).reshape(-1, 1, 2), intr.K, intr.distortion,
                              criteria=_UNDISTORT)
    return pts.reshape(-1, 2).T


def triangulate(rig: StereoRig, uv_left: np.ndarray, uv_right: np.ndarray) -> np.ndarray:
    """(3, m) world points, m, seen at distorted pixels uv_left (m, 2) and uv_right (m, 2) of ``rig``'s two
    cameras (a NaN pixel gives a NaN point).

    The linear triangulation of Hartley & Zisserman 2004, Sec. 12.2 (the DLT: A X = 0 from x cross P X = 0 in
    both views, X the right singular vector of A): the pixels undistorted to normalised points, so each view's
    camera matrix is [R | t] (the intrinsics already removed), then ``cv2.triangulatePoints``."""
    L, R = _points(uv_left, "uv_left"), _points(uv_right, "uv_right")
    if len(L) != len(R):
        raise StructureError(f"triangulate: {len(L)} left and {len(R)} right points; expected pairs")
    out = np.full((3, len(L)), np.nan)
    ok = np.isfinite(L).all(axis=1) & np.isfinite(R).all(axis=1)
    if not ok.any():
        return out
    cams = rig.cameras
    P = [np.hstack([c.R, c.t[:, None]]) for c in cams]
    X = cv2.triangulatePoints(P[0], P[1], _normalised(cams[0], L[ok]), _normalised(cams[1], R[ok]))
    with np.errstate(invalid="ignore", divide="ignore"):
        out[:, ok] = X[:3] / X[3]
    return out


def measurement_covariance(rig: StereoRig, X: np.ndarray, sigma_px: float) -> np.ndarray:
    """(m, 3, 3) world covariances, m^2, of points X (3, m) m triangulated from pixels with independent noise
    sigma_px px on each coordinate.

    In the frame of the left camera's axes centred between the lenses, at depth z: the depth error of the
    stereo law, sigma_z = z^2 sqrt(2) sigma_px / (f b) (:func:`~structures.vision.cameras.depth_sigma`), lies
    along the viewing ray r = X_c / z (a depth error moves the point along its ray), and the image error,
    z sigma_px / f, across it in x and y: Sigma_c = sigma_z^2 r r^T + (z sigma_px / f)^2 diag(1, 1, 0);
    Sigma = R^T Sigma_c R in the world (R the left camera's rotation)."""
    left = rig.left
    f = 0.5 * (left.intrinsics.fx + left.intrinsics.fy)
    mid = 0.5 * (rig.left.center + rig.right.center)
    Xc = left.R @ (np.asarray(X, float).reshape(3, -1) - mid[:, None])  # (3, m)
    z = Xc[2]
    r = (Xc / z).T  # (m, 3) the ray, unit depth
    sz = depth_sigma(z, sigma_px, f, rig.baseline)
    sxy = z * sigma_px / f
    S = (sz**2)[:, None, None] * r[:, :, None] * r[:, None, :]
    S[:, 0, 0] += sxy**2
    S[:, 1, 1] += sxy**2
    return left.R.T @ S @ left.R


@dataclasses.dataclass(frozen=True)
class TrackerSettings:
    """How the tracker associates and filters.

    Attributes:
        gate_px: a detection farther than this from a marker's predicted pixel is never that marker, px
            (the gate while the prediction is uncertain: at the start, or a marker lost for a while).
        gate_sigma: ... and none farther than this many standard deviations of the predicted pixel (the
            prediction's covariance carried into the image, plus the pixel noise): once the filter has
            settled, a gate of a few pixels, which keeps two markers merged into one blob from passing as one.
        process_noise: q, the spectral density of each node's white-noise acceleration, m^2/s^3 (larger
            follows sharper manoeuvres, smooths less; the velocity's variance grows by q per second).
        sigma_px: the pixel noise of a detected centre (each of u, v), px: the measurements' covariance.
        init_sigma_m, init_sigma_mps: the standard deviation of the initial positions, m, and velocities,
            m/s, given to :meth:`Tracker.reset`.
        project: use the model — the bar constraints as measurements in the filter, then every estimate
            projected onto the bar lengths; False: the filter alone (pins are held either way).
        planar: the run stays in the plane z = 0 (a planar structure, Chs. 2-3, with no force out of its
            plane: the dynamics keep z = z' = 0 exactly), so z = 0 and z' = 0 enter as exact measurements —
            the model, as the bars are; the stereo depth's noise (z^2 sigma / (f b), the largest by far from
            a rig high above a long arm) then never reaches the in-plane estimate through the bars.
    """

    gate_px: float = 30.0
    gate_sigma: float = 5.0
    process_noise: float = 1.0
    sigma_px: float = 0.5
    init_sigma_m: float = 0.005
    init_sigma_mps: float = 0.5
    project: bool = True
    planar: bool = False

    def __post_init__(self) -> None:
        for name, unit in (("gate_px", "px"), ("gate_sigma", ""), ("process_noise", "m^2/s^3"), ("sigma_px", "px"),
                           ("init_sigma_m", "m"), ("init_sigma_mps", "m/s")):
            positive(getattr(self, name), f"tracker.{name}", unit)
        for name in ("project", "planar"):
            if not isinstance(getattr(self, name), bool):
                raise StructureError(f"tracker.{name}: expected true or false, got {getattr(self, name)!r}")


@dataclasses.dataclass(frozen=True)
class Estimate:
    """The tracker's estimate at one frame.

    Attributes:
        t: the frame's time, s.
        N, Nd: (3, n) estimated node positions, m, and velocities, m/s (pins exact, bar lengths held).
        seen: (n,) bool: the node's marker was matched in both images this frame.
        raw: (3, n) the triangulated positions, m (NaN where unseen): the measurement before the filter.
        left, right: (n,) int the index of each node's detection in the left and right detections, or -1.
        bar_error: the largest relative bar-length error left by the projection, max | |b_i|/l_i - 1 | (NaN
            when the settings say not to project).
    """

    t: float
    N: np.ndarray
    Nd: np.ndarray
    seen: np.ndarray
    raw: np.ndarray
    left: np.ndarray
    right: np.ndarray
    bar_error: float


def _cv_predict(P: np.ndarray, dt: float, q: float) -> np.ndarray:
    """The joint covariance P (6m, 6m) of m nodes' positions (the first 3m entries) and velocities (the last
    3m) predicted dt s ahead by the continuous white-noise acceleration model (Bar-Shalom, Li & Kirubarajan
    2001, Sec. 6.2.2): F P F^T + Q with F = [[I, dt I], [0, I]], Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]
    (written out by blocks: F is never formed)."""
    k = P.shape[0] // 2
    pp, pv, vv = P[:k, :k], P[:k, k:], P[k:, k:]
    out = np.empty_like(P)
    out[:k, :k] = pp + dt * (pv + pv.T) + dt * dt * vv
    out[:k, k:] = pv + dt * vv
    out[k:, :k] = out[:k, k:].T
    out[k:, k:] = vv
    d = np.arange(k)
    out[d, d] += q * dt**3 / 3
    out[d, d + k] += q * dt**2 / 2
    out[d + k, d] += q * dt**2 / 2
    out[d + k, d + k] += q * dt
    return out


def _kalman(x: np.ndarray, P: np.ndarray, H: np.ndarray, r: np.ndarray,
            R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kalman update of mean x (k,) and covariance P (k, k) by measurements with Jacobian H (p, k),
    residual r (p,) (measured minus predicted) and noise covariance R (p, p) (Bar-Shalom et al. 2001,
    Sec. 5.2.3): S = H P H^T + R, K = P H^T S^-1, x + K r, P - K S K^T = P - K H P (kept symmetric)."""
    HP = H @ P  # (p, k) = (P H^T)^T, P symmetric
    S = H @ HP.T + R
    K = np.linalg.solve(S, HP).T
    P = P - K @ HP
    return x + K @ r, 0.5 * (P + P.T)


#: the bar-length constraints enter the filter as measurements this exact (Simon 2010, "perfect
#: measurements"): |b|^2 - l^2 to 2 l x 1e-7 m, b . b' to l x 1e-7 m/s — exact next to any camera's figures,
#: loose enough to keep S well conditioned; :func:`structures.integrate.project_state` then removes the
#: linearisation's second-order remainder.
_CONSTRAINT_SIGMA = 1e-7


class Tracker:
    """Tracks one structure's markers with one stereo rig (see the module docstring for the steps).

    Args:
        structure: what is tracked (its nodes carry the markers; its bar lengths and pins are the model).
        rig: the cameras as calibrated, in the structure's world frame (m).
        settings: :class:`TrackerSettings` (default: its defaults).

    The filter's state is every free node's position and velocity with one joint covariance (6m x 6m for m
    free nodes): the bars couple the nodes, so a measurement of one node informs its neighbours and a lost
    marker's uncertainty stays bounded by the bars it is on. Starts at the structure's reference
    configuration at rest at t = 0 (:meth:`reset` to start elsewhere).
    """

    def __init__(self, structure: Structure, rig: StereoRig, settings: TrackerSettings | None = None):
        if not isinstance(structure, Structure):
            raise StructureError("tracker: expected a Structure")
        if not isinstance(rig, StereoRig):
            raise StructureError("tracker: expected a StereoRig (the calibrated cameras)")
        free = np.flatnonzero(~structure.pinned_mask)
        if len(free) > MAX_TRACKED_NODES:
            raise StructureError(f"tracker: the structure has {len(free)} free nodes; at most {MAX_TRACKED_NODES} "
                                 f"are tracked (the filter's joint covariance grows as (6 n)^2)")
        self.structure = structure
        self.rig = rig
        self.settings = settings or TrackerSettings()
        if self.settings.planar and not structure.planar:
            i = int(np.argmax(np.abs(structure.N[2])))
            raise StructureError(f"tracker.planar: the structure is not planar ({structure.labels[i]} at "
                                 f"z = {structure.N[2, i]:.6g} m)")
        self._dyn = Dynamics(structure)
        self._free = ~structure.pinned_mask
        self._nodes = free  # state slot j holds node _nodes[j]
        self._slot = np.full(structure.n, -1)
        self._slot[self._nodes] = np.arange(len(self._nodes))
        b = structure.bars
        self._bars = np.flatnonzero(self._free[b[:, 0]] | self._free[b[:, 1]])  # bars the filter can move
        self.reset(structure.N, 0.0)

    # ------------------------------------------------------------------------------------------ state
    def reset(self, N0: np.ndarray, t0: float, Nd0: np.ndarray | None = None) -> None:
        """Start again from positions N0 (3, n) m (and velocities Nd0 (3, n) m/s, default 0) at t0 s, with
        the settings' initial uncertainty; the start is held to the pins and projected like any estimate."""
        n = self.structure.n
        N = np.asarray(N0, dtype=float)
        Nd = np.zeros((3, n)) if Nd0 is None else np.asarray(Nd0, dtype=float)
        for a, field in ((N, "N0"), (Nd, "Nd0")):
            if a.shape != (3, n):
                raise StructureError(f"tracker.reset: {field} must be (3, {n}), got shape {a.shape}")
            if not np.isfinite(a).all():
                raise StructureError(f"tracker.reset: {field} must be finite numbers")
        self._t = self._time(t0)
        self._N, self._Nd, self._bar_error = self._constrained(N, Nd)
        s, k = self.settings, 3 * len(self._nodes)
        self._P = np.diag(np.r_[np.full(k, s.init_sigma_m**2), np.full(k, s.init_sigma_mps**2)])

    @staticmethod
    def _time(t: float) -> float:
        if isinstance(t, bool) or not isinstance(t, (int, float, np.floating, np.integer)) or not math.isfinite(t):
            raise StructureError(f"tracker: time must be a finite number of seconds, got {t!r}")
        return float(t)

    def _constrained(self, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Copies of (N, Nd) with the pins held (exact positions, zero velocity) and, if the settings say so,
        projected onto the bar lengths (Eqs. 2.16-2.17, :func:`structures.integrate.project_state`)."""
        if self.settings.planar:  # the plane held exactly (the projection keeps a planar state planar)
            N, Nd = np.array(N, dtype=float), np.array(Nd, dtype=float)
            N[2], Nd[2] = 0.0, 0.0
        if self.settings.project:
            return project_state(self._dyn, N, Nd)
        N, Nd = np.array(N, dtype=float), np.array(Nd, dtype=float)
        pins = self.structure.pinned_mask
        N[:, pins] = self.structure.N[:, pins]
        Nd[:, pins] = 0.0
        return N, Nd, float("nan")

    def _pack(self, N: np.ndarray, Nd: np.ndarray) -> np.ndarray:
        """(6m,) the state vector: free nodes' positions (node-major), then their velocities."""
        return np.concatenate([N[:, self._nodes].T.ravel(), Nd[:, self._nodes].T.ravel()])

    def _unpack(self, x: np.ndarray, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Copies of N, Nd (3, n) with the free nodes' columns from the state vector x (6m,)."""
        N, Nd, k = N.copy(), Nd.copy(), 3 * len(self._nodes)
        N[:, self._nodes] = x[:k].reshape(-1, 3).T
        Nd[:, self._nodes] = x[k:].reshape(-1, 3).T
        return N, Nd

    def _position_blocks(self, P: np.ndarray) -> np.ndarray:
        """(n, 3, 3) each node's position covariance, m^2 (zeros for pins)."""
        m = len(self._nodes)
        out = np.zeros((self.structure.n, 3, 3))
        j = np.arange(m)
        out[self._nodes] = P[:3 * m, :3 * m].reshape(m, 3, m, 3)[j, :, j, :]
        return out

    @property
    def t(self) -> float:
        """The time of the last estimate, s."""
        return self._t

    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(N (3, n) m, Nd (3, n) m/s) predicted at t s from the last estimate: constant velocities
        (N + (t - t_k) Nd), pins held, projected onto the bar lengths. Changes nothing."""
        dt = self._time(t) - self._t
        N, Nd, _ = self._constrained(self._N + dt * self._Nd, self._Nd)
        return N, Nd

    # ------------------------------------------------------------------------------------------ frame
    def _gates(self, cam: Camera, N: np.ndarray, P: np.ndarray) -> np.ndarray:
        """(n,) each marker's gate in ``cam``'s image, px: gate_sigma standard deviations of its predicted
        pixel (the largest axis of f^2 J P_pos J^T + sigma_px^2 I, J from :func:`_ray_jacobian`), at most
        gate_px."""
        s = self.settings
        _, J = _ray_jacobian(cam, N)
        f = 0.5 * (cam.intrinsics.fx + cam.intrinsics.fy)
        C = f * f * (J @ self._position_blocks(P) @ J.transpose(0, 2, 1))  # (n, 2, 2) px^2
        half_tr = 0.5 * (C[:, 0, 0] + C[:, 1, 1])
        det = C[:, 0, 0] * C[:, 1, 1] - C[:, 0, 1] ** 2
        top = half_tr + np.sqrt(np.maximum(half_tr * half_tr - det, 0.0))
        with np.errstate(invalid="ignore"):
            g = s.gate_sigma * np.sqrt(top + s.sigma_px**2)
        return np.minimum(np.nan_to_num(g, nan=s.gate_px), s.gate_px)

    def _match(self, N: np.ndarray, P: np.ndarray, det_left: np.ndarray,
               det_right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(left, right) (n,) int: each node's detection in each image (-1: none), the prediction N (3, n)
        (covariance P) projected into each camera; a prediction outside an image is not matched."""
        out = []
        for cam, det in zip(self.rig.cameras, (det_left, det_right)):
            uv, _ = cam.project(N)
            uv[~cam.visible(uv)] = np.nan
            out.append(associate(uv, det, self._gates(cam, N, P)))
        return out[0], out[1]

    def update(self, t: float, det_left: np.ndarray, det_right: np.ndarray) -> Estimate:
        """Take one stereo frame exposed at t s (not before the last): detections (k, 2) px of the left and
        right images (:func:`structures.vision.detection.detect_markers`); returns the new :class:`Estimate`."""
        t = self._time(t)
        if t < self._t:
            raise StructureError(f"tracker: frame at t = {t:.6g} s is before the last one ({self._t:.6g} s)")
        L, R = _points(det_left, "det_left"), _points(det_right, "det_right")
        with _single_threaded_blas():  # small matrices: threaded BLAS only stalls (see structures.simulate)
            return self._frame(t, L, R)

    def _frame(self, t: float, L: np.ndarray, R: np.ndarray) -> Estimate:
        """:meth:`update`'s work on checked inputs."""
        N, Nd = self.predict(t)
        P = _cv_predict(self._P, t - self._t, self.settings.process_noise)
        left, right = self._match(N, P, L, R)
        seen = (left >= 0) & (right >= 0)
        raw = np.full((3, self.structure.n), np.nan)
        raw[:, seen] = triangulate(self.rig, L[left[seen]], R[right[seen]])
        rows = self._measurements(N, raw, seen, (left, right), (L, R))
        x = self._pack(N, Nd)
        if rows is not None:
            x, P = _kalman(x, P, *rows)
        if self.settings.planar:
            x, P = _kalman(x, P, *self._plane_rows(x))
        N, Nd = self._unpack(x, N, Nd)
        if self.settings.project and len(self._bars):
            x, P = _kalman(x, P, *self._constraints(N, Nd))
            N, Nd = self._unpack(x, N, Nd)
        self._N, self._Nd, self._bar_error = self._constrained(N, Nd)
        self._P, self._t = P, t
        return Estimate(t, self._N.copy(), self._Nd.copy(), seen, raw, left, right, self._bar_error)

    def _measurements(self, N: np.ndarray, raw: np.ndarray, seen: np.ndarray, matches: tuple[np.ndarray, ...],
                      detections: tuple[np.ndarray, ...]) -> tuple | None:
        """(H (p, 6m), r (p,), R (p, p)) of the frame's measurements of free nodes at the prediction N
        (3, n), or None: each node seen in both images gives its triangulated position raw (3, n) (H picks its
        coordinates; R from :func:`measurement_covariance`), each seen in one image only its undistorted
        normalised point in that camera (the extended Kalman filter's linearisation, H = the pinhole's
        Jacobian :func:`_ray_jacobian`, Bar-Shalom et al. 2001, Sec. 10.3; noise sigma_px / f): pulled onto
        its viewing ray, its depth left to the prediction and the bars."""
        s = self.settings
        with np.errstate(invalid="ignore"):  # NaN columns: not in front
            in_front = self.rig.left.to_camera(raw)[2] > 0
        stereo = np.flatnonzero(seen & self._free & np.isfinite(raw).all(axis=0) & in_front)
        blocks: list[tuple[np.ndarray, np.ndarray]] = []  # (nodes (u,), Jacobian blocks (u, d, 3))
        rs, Rs = [], []
        if len(stereo):
            blocks.append((stereo, np.tile(np.eye(3), (len(stereo), 1, 1))))
            rs.append((raw[:, stereo] - N[:, stereo]).T.ravel())
            Rs.append(measurement_covariance(self.rig, raw[:, stereo], s.sigma_px))
        for cam, idx, det in zip(self.rig.cameras, matches, detections):
            one = np.flatnonzero((idx >= 0) & ~seen & self._free)
            h, J = _ray_jacobian(cam, N[:, one])
            ok = np.isfinite(h).all(axis=1)
            if not ok.any():
                continue
            one, h, J = one[ok], h[ok], J[ok]
            blocks.append((one, J))
            rs.append((_normalised(cam, det[idx[one]]).T - h).ravel())
            intr = cam.intrinsics
            Rs.append(np.tile(np.diag([(s.sigma_px / intr.fx) ** 2, (s.sigma_px / intr.fy) ** 2]), (len(one), 1, 1)))
        if not blocks:
            return None
        return self._node_rows(blocks), np.concatenate(rs), _block_diagonal(Rs)

    def _node_rows(self, blocks: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """The (p, 6m) Jacobian whose rows are, per (nodes (u,), J (u, d, 3)) in ``blocks``, d rows per
        node with J's block on that node's position columns."""
        rows, cols, vals, at = [], [], [], 0
        for nodes, J in blocks:
            u, d = J.shape[0], J.shape[1]
            r = at + np.arange(u * d).reshape(u, d, 1)
            c = 3 * self._slot[nodes][:, None, None] + np.arange(3)[None, None, :]
            rows.append(np.broadcast_to(r, J.shape).ravel())
            cols.append(np.broadcast_to(c, J.shape).ravel())
            vals.append(J.ravel())
            at += u * d
        H = np.zeros((at, 6 * len(self._nodes)))
        H[np.concatenate(rows), np.concatenate(cols)] = np.concatenate(vals)
        return H

    def _plane_rows(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H (2m, 6m), r (2m,), R) of the plane z = 0 as exact measurements of every free node's z and z'
        (Simon 2010, perfect measurements, as :meth:`_constraints`), at the state x (6m,)."""
        k = 3 * len(self._nodes)
        cols = np.r_[3 * np.arange(len(self._nodes)) + 2, k + 3 * np.arange(len(self._nodes)) + 2]
        H = np.zeros((len(cols), 2 * k))
        H[np.arange(len(cols)), cols] = 1.0
        return H, -x[cols], np.eye(len(cols)) * _CONSTRAINT_SIGMA**2

    def _constraints(self, N: np.ndarray, Nd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(H (2c, 6m), r (2c,), R) of the bar constraints as measurements (Simon 2010, perfect
        measurements), linearised at (N, Nd): for each bar i joining a to b, b_i = n_b - n_a, the position
        row |b_i|^2 - l_i^2 = 0 (Eq. 2.16; d/dn_b = 2 b_i^T) and the velocity row b_i . b_i' = 0 (Eq. 2.17;
        d/dn_b = b_i'^T, d/dn_b' = b_i^T), the a end with the opposite signs; pinned ends have no columns."""
        s = self.structure
        bars = self._bars
        a, b = s.bars[bars, 0], s.bars[bars, 1]
        B, Bd = N[:, b] - N[:, a], Nd[:, b] - Nd[:, a]
        l2 = s.bar_lengths[bars] ** 2
        c, k = len(bars), 3 * len(self._nodes)
        rows, cols, vals = [], [], []
        for end, sign in ((b, 1.0), (a, -1.0)):
            j = self._slot[end]
            free = np.flatnonzero(j >= 0)
            col = 3 * j[free][:, None] + np.arange(3)  # (f, 3) position columns
            for r0, c0, v in ((0, 0, 2.0 * B), (c, 0, Bd), (c, k, B)):  # |b|^2 rows; b.b' rows by N, by N'
                rows.append(np.repeat(r0 + free, 3))
                cols.append((c0 + col).ravel())
                vals.append(sign * v[:, free].T.ravel())
        H = np.zeros((2 * c, 2 * k))
        H[np.concatenate(rows), np.concatenate(cols)] = np.concatenate(vals)
        resid = np.r_[l2 - (B * B).sum(axis=0), -(B * Bd).sum(axis=0)]
        length = np.sqrt(l2)
        sig = np.r_[2.0 * length * _CONSTRAINT_SIGMA, length * _CONSTRAINT_SIGMA]
        return H, resid, np.diag(sig**2)


def _block_diagonal(blocks: list[np.ndarray]) -> np.ndarray:
    """The block-diagonal matrix of a list of (m_i, d_i, d_i) stacks of square blocks."""
    sizes = [len(b) * b.shape[1] for b in blocks]
    out = np.zeros((sum(sizes), sum(sizes)))
    at = 0
    for stack in blocks:
        d = stack.shape[1]
        for blk in stack:
            out[at:at + d, at:at + d] = blk
            at += d
    return out


def _ray_jacobian(cam: Camera, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(h (m, 2), J (m, 2, 3)): the normalised image points h = (x_c / z_c, y_c / z_c) of world points X (3, m)
    m in ``cam`` (X_c = R X + t) and their Jacobians d h / d X = (1 / z_c) [[1, 0, -h_x], [0, 1, -h_y]] R,
    1/m (the pinhole model, Hartley & Zisserman 2004, Eq. 6.2; NaN for points not in front)."""
    Xc = cam.to_camera(X)
    with np.errstate(invalid="ignore", divide="ignore"):
        zc = np.where(Xc[2] > 1e-9, Xc[2], np.nan)
        h = (Xc[:2] / zc).T
    m = Xc.shape[1]
    A = np.zeros((m, 2, 3))
    A[:, 0, 0] = A[:, 1, 1] = 1.0
    A[:, :, 2] = -h
    return h, (A / zc[:, None, None]) @ cam.R
