"""The elastic string law of Appendix A, once: force densities from the state, and rest lengths from force
densities (the same law solved for rho).

Eq. A.2: gamma = k (1 - rho/||s||) + z s.s'/||s||^2 for a taut string (rho <= ||s||); a slack string
(rho > ||s||) carries no force, whatever its rate of lengthening, and a string never pushes (gamma >= 0).
The law itself is compiled, in ``structures.kernels``: Eq. A.2 (``_string_terms``), the rule of when a
string pulls (``_pulls``) and the two together (``string_gamma``), which the RK4 loop, the DOP853 right-hand
side and :func:`force_densities` here use (so ``Dynamics.string_force_densities`` and
``statics.force_densities`` too). Every inversion (``statics``, the controller's rest-length actuation) goes
through :func:`rest_lengths`.
"""

from __future__ import annotations

import numpy as np

from .kernels import string_gammas
from .model import Structure, StructureError, column_norms

__all__ = ["string_arrays", "force_densities", "rest_lengths", "tensions", "static_tensions"]


def _c(a: np.ndarray, dtype: type) -> np.ndarray:
    """C-contiguous, writable array of dtype (one type for the compiled kernels: no extra specialisations)."""
    return np.require(a, dtype=dtype, requirements=["C", "W"])


def string_arrays(structure: Structure) -> tuple[np.ndarray, ...]:
    """(s0, s1, k, z, rho): the strings' end nodes (alpha,) and stiffness N/m, damping N s/m and rest length m
    (alpha,) as the kernels take them."""
    s = structure
    return (_c(s.strings[:, 0], np.int64), _c(s.strings[:, 1], np.int64), _c(s.stiffness, float),
            _c(s.damping, float), _c(s.rest_length, float))


def force_densities(N: np.ndarray, Nd: np.ndarray | None, s0: np.ndarray, s1: np.ndarray, k: np.ndarray,
                    z: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """(alpha,) string force densities gamma, N/m, at node positions N (3, n) m and velocities Nd (3, n) m/s
    (None: at rest), for the strings of :func:`string_arrays` (Eq. A.2; slack strings 0)."""
    N = _c(N, float)
    Nd = np.zeros_like(N) if Nd is None else _c(Nd, float)
    gamma = np.empty(len(s0))
    string_gammas(N, Nd, s0, s1, k, z, rho, gamma)
    return gamma


def tensions(structure: Structure, N: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """String tensions ||t_j|| = gamma_j ||s_j||, N (Eq. 2.5): N (3, n) m with gamma (alpha,) N/m, or a block
    of samples N (T, 3, n) with gamma (T, alpha)."""
    a, b = structure.strings[:, 0], structure.strings[:, 1]
    S = np.asarray(N)[..., b] - np.asarray(N)[..., a]  # (..., 3, alpha)
    return np.asarray(gamma) * column_norms(S)


def static_tensions(structure: Structure, N: np.ndarray | None = None) -> np.ndarray:
    """(alpha,) tensions of the strings at rest in N (3, n) m (default the structure's nodes), N: the string
    law at zero velocity, k max(||s|| - rho, 0) (Eq. A.1)."""
    N = structure.N if N is None else N
    return tensions(structure, N, force_densities(N, None, *string_arrays(structure)))


def rest_lengths(gamma: np.ndarray, length: np.ndarray, stiffness: np.ndarray, damping: np.ndarray | None = None,
                 rate: np.ndarray | None = None, over: float = 0.0, *, check: bool = False) -> np.ndarray:
    """(alpha,) rest lengths rho, m, with which strings deliver the force densities ``gamma`` (alpha,) N/m:
    the string law (Eq. A.2 with its slack rule) solved for rho.

    Args:
        gamma: the force densities wanted, N/m (negative ones are taken as 0: a string cannot push).
        length: the strings' lengths ||s|| (alpha,), m; ``rate``: their rates of lengthening s.s'/||s||
            (alpha,), m/s (default 0), which with ``damping`` z (N s/m) gives Eq. A.2's damping term.
        stiffness: k (alpha,), N/m; a string without stiffness keeps its length as rest length.
        over: 0 (default): gamma at this instant, rho = L (1 - gamma/k) + z rate/k. A step of ``over``
            seconds that holds rho while the length changes at ``rate`` (L(t) = L + rate t): gamma is the
            force density averaged over the step, slack parts included (the controller's rest-length
            actuation, rho held over each RK4 step).
        check: refuse what no rest length can deliver at rest (a StructureError naming ``strings[j]``): a
            non-finite or negative gamma, gamma > 0 on a string without stiffness, gamma >= k (rho <= 0).
            Without it, such commands are clamped (rho >= 0).

    The damping term is a shift of the rest length: k (1 - rho/L) + z rate/L = k (1 - r/L) with
    r = rho - z rate/k, and the string pulls while L >= max(rho, r). At an instant, a string lengthening at
    ``rate`` delivers either 0 (slack) or at least z rate/L (taut): a smaller command gets the nearer of the
    two. Over a step, the average of k (1 - r/L(t)) over the time the string pulls is solved for rho in closed
    form when it pulls throughout (L replaced by the logarithmic mean of the step's end lengths), by Newton's
    method on x = (rho or r) / max length otherwise: a phi(x) - b ln x = gamma, phi(x) = 1 - x + x ln x, which
    is convex and decreasing, so the iteration from the left converges monotonically.
    """
    gamma = np.asarray(gamma, dtype=float)
    L = np.asarray(length, dtype=float)
    k = np.asarray(stiffness, dtype=float)
    if check:
        _check_deliverable(gamma, k)
    stiff = k > 0
    kk = np.where(stiff, k, 1.0)
    z = np.zeros_like(L) if damping is None else np.asarray(damping, dtype=float)
    v = np.zeros_like(L) if rate is None else np.asarray(rate, dtype=float)
    g = np.maximum(gamma, 0.0)
    shift = z * v / kk  # m: rho - r, the damping term as a rest-length shift
    if over <= 0.0:
        rho = L * (1.0 - g / kk) + shift  # Eq. A.2 solved for rho
        damp = np.divide(z * v, L, out=np.zeros_like(L), where=L > 0)  # N/m: gamma of a taut string at rho = L
        rho = np.where((rho > L) & (g >= 0.5 * damp), L, rho)  # lengthening fast: the nearer of taut and slack
    else:
        rho = _rest_lengths_over_step(g, L, kk, z, v, shift, float(over))
    return np.maximum(np.where(stiff, rho, L), 0.0)


def _rest_lengths_over_step(g: np.ndarray, L: np.ndarray, k: np.ndarray, z: np.ndarray, v: np.ndarray,
                            shift: np.ndarray, over: float) -> np.ndarray:
    """Rest lengths, m, whose force density averaged over a step of ``over`` s (length L + v t) is g, N/m
    (see :func:`rest_lengths`)."""
    L1 = np.maximum(L + v * over, 1e-9 * L)  # a string does not pass through zero length within a step
    lo, hi = np.minimum(L, L1), np.maximum(L, L1)
    moving = hi - lo > 1e-12 * hi
    with np.errstate(divide="ignore", invalid="ignore"):
        mean = np.where(moving, (hi - lo) / np.log(hi / lo), L)  # logarithmic mean: the average of 1/L is 1/mean
    r = mean * (1.0 - g / k)  # pulling throughout the step
    rho = r + shift
    part = moving & (np.maximum(rho, r) > lo)  # slack for part of the step
    if part.any():
        lengthening = v[part] > 0  # the string pulls once L >= rho (jump), else while L >= r (continuous)
        a = k[part] * hi[part] / (hi[part] - lo[part])
        b = np.where(lengthening, z[part] / over, 0.0)
        gp = g[part]
        xmin = lo[part] / hi[part]
        x = np.maximum(1.0 - np.sqrt(2.0 * gp / a), xmin)  # phi(x) > (1 - x)^2 / 2: left of the root
        x = _newton_fraction(x, a, b, gp, xmin)
        rho[part] = np.where(lengthening, x * hi[part], x * hi[part] + shift[part])
    return rho


#: Newton iterations of the step-averaged inversion (monotone convergence; 8 reach round-off)
_NEWTON_ITERATIONS = 8


def _newton_fraction(x: np.ndarray, a: np.ndarray, b: np.ndarray, g: np.ndarray, xmin: np.ndarray) -> np.ndarray:
    """:data:`_NEWTON_ITERATIONS` Newton steps on a phi(x) - b ln x = g (Eq. A.2 averaged over the step, see
    :func:`rest_lengths`), x clipped to [xmin, 1], from x (updated in place and returned; all arrays alike
    shaped, element by element). An element whose step left it unchanged is at a fixed point (the next steps
    would repeat this one), so only the others go on: the same bits as every element taking every step, at a
    fraction of the work (the arm's 5 s schedule: of 8082 elements 556 move at all, 200 alternate by an ulp
    to the end)."""
    live = np.arange(len(x))
    for _ in range(_NEWTON_ITERATIONS):
        xl, al, bl = x[live], a[live], b[live]
        lx = np.log(xl)
        slope = al * lx - bl / xl
        step = np.divide(al * (1.0 - xl + xl * lx) - bl * lx - g[live], slope, out=np.zeros_like(xl),
                         where=slope < 0)
        xn = np.clip(xl - step, xmin[live], 1.0)
        x[live] = xn
        live = live[xn != xl]
        if not len(live):
            break
    return x


def _check_deliverable(gamma: np.ndarray, k: np.ndarray) -> None:
    """StructureError naming the first string whose force density no positive rest length gives at rest."""
    for j in range(len(gamma)):
        g, kj = gamma[j], k[j]
        if not np.isfinite(g):
            raise StructureError(f"strings[{j}]: force density must be finite, got {g}")
        if g < 0:
            raise StructureError(f"strings[{j}]: force density must not be negative, got {g:.6g} N/m")
        if kj == 0 and g > 0:
            raise StructureError(f"strings[{j}]: zero stiffness cannot carry a force density of {g:.6g} N/m")
        if kj > 0 and g >= kj:
            raise StructureError(
                f"strings[{j}]: force density {g:.6g} N/m >= stiffness {kj:.6g} N/m needs a rest length <= 0")
