"""Every compiled kernel of the package, in this one module: the string law (App. A), the accelerations
(Eqs. 2.37-2.41, merged nodes), the constraint projection, the RK4 loop, member clearance (segment
distance and the sort-and-sweep of ``structures.collisions``, one shape or every frame of a run in one call)
and the closed loop in batches (``structures.fastloop``: the controller's affine map, error dynamics and
Eq. 3.28 by semismooth Newton, between RK4 steps of the RK4 loop above).

Why one module: with ``cache=True`` numba keeps each kernel's machine code on disk and discards it only when
the source file of THAT kernel changes; a kernel that calls a kernel of another module keeps the callee's old
copy compiled into it. Here a kernel only ever calls kernels of this file, so editing any of them invalidates
the cached code of all of them (tests/test_kernel_cache.py edits the string law in a scratch copy and sees
the change in an RK4 run; it also checks no other module of the package compiles anything).

Compile time (a clean clone compiles everything on first use; ``structures.warmup`` does it ahead of use):
each kernel compiles once per distinct argument types, so every caller passes float64/int64 arrays,
C-contiguous and writable, and no kernel passes a literal to another (a literal is a type of its own:
``_project`` compiled twice for the 8 in the RK4 loop); numpy conveniences that drag in a lot of library
code are written out — the cluster solve (LAPACK's ``np.linalg.solve`` and its error messages, ~3 s) and
array slice assignment (broadcasting checks with their messages, ~2.5 s). That took the cold compile from
~11.8 s to ~5.4 s on two cores, and the RK4 loop with it 30-50 % faster on multi-bar clusters (the arm,
random Class-3), the same elsewhere (benchmarks/README.md, bench_coldstart.py).

Speed without changing a bit (issue 14): the RK4 kernel is also the Python path's, so the hot loops were
reorganised only in ways that keep each number's sequence of roundings: independent sums interleaved (four
Cholesky rows, four residual rows at a time), loops interchanged where each entry still sums in increasing
index (F M^-1, the bar-force updates on a gathered block), work arrays allocated once per cluster.
tests/test_fastloop.py checks the Cholesky, the substitutions and the residual against the plain sums, bit
for bit. Two changes of the answers within their tolerances came after: the projection ends at 1e-14 or at
the round-off floor (``_project``), and Eq. 3.28's Newton is regularised (``_projection_l2``, with
``control.projection_l2``), so that it converges at every step of the thesis's runs.

The numpy-facing forms live elsewhere: ``structures.strings`` (the string law and its inverse),
``structures.dynamics.Dynamics`` (accelerations) and ``structures.integrate`` (steppers).

Every kernel takes the model as the same positional arrays (see ``Dynamics``):
  e0, e1, lsq        bar ends and squared lengths (all bars; only clustered ones are used)
  s0, s1, k, z, rho  string ends, stiffness N/m, damping N s/m, rest length m (App. A)
  cnp, cn, cbp, cb, cmp, cm, cgp, cg, chp, ch    cluster tables (``dynamics._Clusters``)
"""

from __future__ import annotations

import numba as nb
import numpy as np

#: error_model "numpy": a float division by zero gives inf/NaN (caught by the integrators' finiteness check,
#: which ends the run "diverged") instead of raising ZeroDivisionError out of the compiled loop
_JIT = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")


# ---------------------------------------------------------------------------------------------- strings
@nb.njit(**_JIT)
def _string_terms(ss, sd, k, z, rho):
    """(||s|| - rho, m; the value of Eq. A.2, N/m) of one string from ss = ||s||^2 (m^2), sd = s.s' (m^2/s),
    stiffness k (N/m), damping z (N s/m) and rest length rho (m). A string of zero length: (-rho, 0)."""
    if ss <= 0.0:
        return -rho, 0.0
    L = np.sqrt(ss)
    return L - rho, k * (1.0 - rho / L) + z * sd / ss  # Eq. A.2: k (1 - rho/||s||) + z s.s'/||s||^2


@nb.njit(**_JIT)
def _pulls(gap, value):
    """App. A's rule: a string pulls only when taut (gap = ||s|| - rho >= 0; a slack string carries no force,
    however fast it lengthens) and Eq. A.2's value is positive (a string cannot push)."""
    return gap >= 0.0 and value > 0.0


@nb.njit(**_JIT)
def string_gamma(ss, sd, k, z, rho):
    """Force density of one elastic string, N/m (arguments as :func:`_string_terms`): the string law of
    App. A, Eq. A.2 where the string pulls (:func:`_pulls`), else 0. A string of zero length exerts no force;
    a NaN state gives 0 (the integrators' finiteness checks catch the state itself)."""
    gap, value = _string_terms(ss, sd, k, z, rho)
    return value if _pulls(gap, value) else 0.0


@nb.njit(**_JIT)
def _string_state(N, Nd, a, b):
    """(||s||^2 m^2, s.s' m^2/s) of the string from node a to node b."""
    sx = N[0, b] - N[0, a]
    sy = N[1, b] - N[1, a]
    sz = N[2, b] - N[2, a]
    sd = sx * (Nd[0, b] - Nd[0, a]) + sy * (Nd[1, b] - Nd[1, a]) + sz * (Nd[2, b] - Nd[2, a])
    return sx * sx + sy * sy + sz * sz, sd


@nb.njit(**_JIT)
def string_gammas(N, Nd, s0, s1, k, z, rho, gamma):
    """Force densities (alpha,) of the strings (s0[j], s1[j]) at node positions N (3, n) m and velocities
    Nd (3, n) m/s, by :func:`string_gamma`, written into gamma (alpha,) N/m."""
    for j in range(s0.shape[0]):
        ss, sd = _string_state(N, Nd, s0[j], s1[j])
        gamma[j] = string_gamma(ss, sd, k[j], z[j], rho[j])


@nb.njit(**_JIT)
def _string_gammas_held(N, Nd, s0, s1, k, z, rho, on, gamma):
    """The string law with each string's branch held: Eq. A.2's value where on[j] (pulling), 0 elsewhere —
    what the RK4 stages use between two switches, so that no stage straddles the law's jump or kink."""
    for j in range(s0.shape[0]):
        if on[j]:
            ss, sd = _string_state(N, Nd, s0[j], s1[j])
            gamma[j] = _string_terms(ss, sd, k[j], z[j], rho[j])[1]
        else:
            gamma[j] = 0.0


@nb.njit(**_JIT)
def _string_switches(N, Nd, s0, s1, k, z, rho, gap, value, on):
    """Every string's two switching functions, ||s|| - rho (gap, m) and Eq. A.2's value (N/m), and its
    branch: on when it pulls (:func:`_pulls`)."""
    for j in range(s0.shape[0]):
        ss, sd = _string_state(N, Nd, s0[j], s1[j])
        gap[j], value[j] = _string_terms(ss, sd, k[j], z[j], rho[j])
        on[j] = _pulls(gap[j], value[j])


# ---------------------------------------------------------------------------------------------- accelerations
@nb.njit(**_JIT)
def _cluster_matrix(N, e0, e1, bars, g_blk, B, A):
    """A = (B^T B) o G for one cluster, the bar-multiplier matrix, into A (beta_c, beta_c); the bar vectors
    into B (3, beta_c) on the way."""
    nb_c = bars.shape[0]
    for p in range(nb_c):
        i = bars[p]
        for d in range(3):
            B[d, p] = N[d, e1[i]] - N[d, e0[i]]
    for p in range(nb_c):
        bpx, bpy, bpz = B[0, p], B[1, p], B[2, p]
        for q in range(p, nb_c):
            A[p, q] = (bpx * B[0, q] + bpy * B[1, q] + bpz * B[2, q]) * g_blk[p * nb_c + q]
            A[q, p] = A[p, q]


@nb.njit(**_JIT)
def _solve_into(A, r, L, x):
    """Solve the cluster system A x = r, A = (B^T B) o G symmetric positive definite (a Schur product of
    positive semidefinite matrices, regular as ``Dynamics._check_regular`` checks): closed form for a single
    bar, else a Cholesky factorisation A = L L^T into L and two triangular solves, the answer into x (written
    out: numpy's LAPACK-backed solve costs ~3 s of compile on first use, and is slower at these sizes: up to 69
    bars).

    Never raises: a singular, indefinite or non-finite system (a run blowing up) gives NaN, which the
    integrators' finiteness check turns into the status "diverged".
    """
    n = A.shape[0]
    if n == 1:
        x[0] = r[0] / A[0, 0]
        return x
    if not _cholesky(A, L):  # not positive definite (or NaN): no solution to give
        for q in range(n):
            x[q] = np.nan
        return x
    for i in range(n):  # L y = r
        v = r[i]
        for p in range(i):
            v -= L[i, p] * x[p]
        x[i] = v / L[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        v = x[i]
        for p in range(i + 1, n):
            v -= L[p, i] * x[p]
        x[i] = v / L[i, i]
    return x


@nb.njit(**_JIT)
def _solve(A, r):
    """x with A x = r for one cluster system (:func:`_solve_into` with work arrays of its own)."""
    n = A.shape[0]
    return _solve_into(A, r, np.empty((n, n)), np.empty(n))


@nb.njit(**_JIT)
def _apply_bar_forces(N, e0, e1, bars, lam, h_blk, nodes, out, Y):
    """out[:, nodes] += (B_c diag(lam)) H_c: the motion the bar forces lam cause (Eqs. 2.39a, 2.39c). The
    cluster's columns are gathered into the contiguous block Y (3, n_c), updated bar by bar there and written
    back: each entry the same sum in the same order as in place (the same bits), without scattered stores."""
    nb_c, nn_c = bars.shape[0], nodes.shape[0]
    for q in range(nn_c):
        j = nodes[q]
        Y[0, q], Y[1, q], Y[2, q] = out[0, j], out[1, j], out[2, j]
    for p in range(nb_c):
        ip = bars[p]
        if lam[p] == 0.0:
            continue
        fx = (N[0, e1[ip]] - N[0, e0[ip]]) * lam[p]
        fy = (N[1, e1[ip]] - N[1, e0[ip]]) * lam[p]
        fz = (N[2, e1[ip]] - N[2, e0[ip]]) * lam[p]
        row = p * nn_c
        for q in range(nn_c):
            h = h_blk[row + q]
            if h != 0.0:
                Y[0, q] += fx * h
                Y[1, q] += fy * h
                Y[2, q] += fz * h
    for q in range(nn_c):
        j = nodes[q]
        out[0, j], out[1, j], out[2, j] = Y[0, q], Y[1, q], Y[2, q]


@nb.njit(**_JIT)
def _accel(N, Nd, gamma, W, e0, e1, s0, s1, cnp, cn, cbp, cb, cmp, cm, cgp, cg, chp, ch, Ndd, lam_out):
    """Node accelerations N'' (3, n) into Ndd and bar force densities lambda (beta,) into lam_out."""
    n = N.shape[1]
    F = W.copy()
    for j in range(s0.shape[0]):  # F = W - S diag(gamma) Cs  (Eq. 2.37)
        a, b = s0[j], s1[j]
        g = gamma[j]
        if g == 0.0:
            continue
        for d in range(3):
            t = g * (N[d, b] - N[d, a])
            F[d, a] += t
            F[d, b] -= t
    for j in range(n):
        Ndd[0, j] = 0.0
        Ndd[1, j] = 0.0
        Ndd[2, j] = 0.0
    for c in range(cnp.shape[0] - 1):
        n0, nn_c = cnp[c], cnp[c + 1] - cnp[c]
        b0, nb_c = cbp[c], cbp[c + 1] - cbp[c]
        nodes = cn[n0:n0 + nn_c]
        minv = cm[cmp[c]:cmp[c + 1]]
        # work arrays, once per call and cluster: bar vectors, the matrix and its factor, multipliers, node block
        B, A, L, lam, Y = np.empty((3, nb_c)), np.empty((nb_c, nb_c)), np.empty((nb_c, nb_c)), np.empty(nb_c), \
            np.empty((3, nn_c))
        # Y = F_f M_ff^-1 on this cluster (the motion without bar forces), row of M^-1 by row: contiguous
        # updates the compiler vectorises, each entry the sum over p in increasing order (the same bits as
        # the inner products)
        for d in range(3):
            for q in range(nn_c):
                Y[d, q] = 0.0
            for p in range(nn_c):
                f = F[d, nodes[p]]
                row = p * nn_c
                for q in range(nn_c):
                    Y[d, q] += f * minv[row + q]
        for q in range(nn_c):
            for d in range(3):
                Ndd[d, nodes[q]] = Y[d, q]
        if nb_c == 0:
            continue
        bars = cb[b0:b0 + nb_c]
        _cluster_matrix(N, e0, e1, bars, cg[cgp[c]:cgp[c + 1]], B, A)
        r = np.empty(nb_c)
        for p in range(nb_c):  # r_i = -|b_i'|^2 - b_i . (Y Cb^T)_i   (Eq. 2.17)
            i = bars[p]
            a, b = e0[i], e1[i]
            acc = 0.0
            for d in range(3):
                bd = Nd[d, b] - Nd[d, a]
                acc -= bd * bd + (N[d, b] - N[d, a]) * (Ndd[d, b] - Ndd[d, a])
            r[p] = acc
        _solve_into(A, r, L, lam)
        for p in range(nb_c):
            lam_out[bars[p]] = lam[p]
        _apply_bar_forces(N, e0, e1, bars, lam, ch[chp[c]:chp[c + 1]], nodes, Ndd, Y)


# ---------------------------------------------------------------------------------------------- integration
@nb.njit(**_JIT)
def _bar_error(N, e0, e1, lsq, bars, rhs):
    """Largest relative error | |b_i|^2 / l_i^2 - 1 | over the cluster's bars (inf when one is NaN: a state
    blowing up never passes for converged); rhs gets -(|b_i|^2 - l_i^2)/2."""
    err = 0.0
    for p in range(bars.shape[0]):
        i = bars[p]
        ss = 0.0
        for d in range(3):
            bd = N[d, e1[i]] - N[d, e0[i]]
            ss += bd * bd
        rhs[p] = -0.5 * (ss - lsq[i])
        e = abs(ss - lsq[i]) / lsq[i]
        if not e <= err:
            err = e if e == e else np.inf
    return err


#: relative bar-length error (|b|^2 / l^2 - 1) below which a projection step that does not halve it has met the
#: round-off floor (Newton would square it)
_PROJECT_FLOOR = 1e-12


@nb.njit(**_JIT)
def _project(N, Nd, e0, e1, lsq, cnp, cn, cbp, cb, cgp, cg, chp, ch, tol, max_iter):
    """Project positions onto |b_i| = l_i and velocities onto b_i . b_i' = 0, in the M metric.

    Newton steps dN = (B diag(mu)) Cb_f M^-1 with [(B^T B) o G] mu = -c, c_i = (|b_i|^2 - l_i^2)/2 (the
    constraint |b_i|^2 = l_i^2 linearised); then the velocity correction of the same form (b_i . b_i' = 0).
    The position steps end at tol or at the round-off floor: the floor of |b_i|^2 / l_i^2, a few eps, may lie
    above tol, and a step there changes N by an ulp or not at all. Below _PROJECT_FLOOR a Newton step squares
    the error (to 1e-24 and less), so a step that does not halve it has met the floor; a step that left N
    unchanged, bit for bit, is a fixed point at any error. Returns the largest relative bar-length error
    left, |b|/l - 1.
    """
    worst = 0.0
    Nold = np.empty_like(N)
    for c in range(cnp.shape[0] - 1):
        n0, nn_c = cnp[c], cnp[c + 1] - cnp[c]
        b0, nb_c = cbp[c], cbp[c + 1] - cbp[c]
        if nb_c == 0:
            continue
        nodes = cn[n0:n0 + nn_c]
        bars = cb[b0:b0 + nb_c]
        g_blk = cg[cgp[c]:cgp[c + 1]]
        h_blk = ch[chp[c]:chp[c + 1]]
        rhs = np.empty(nb_c)
        # work arrays, once per call and cluster: bar vectors, the matrix and its factor, multipliers, node block
        B, A, L, mu, Y = np.empty((3, nb_c)), np.empty((nb_c, nb_c)), np.empty((nb_c, nb_c)), np.empty(nb_c), \
            np.empty((3, nn_c))
        err_before = np.inf
        for it in range(max_iter):
            err = _bar_error(N, e0, e1, lsq, bars, rhs)
            if err <= tol or (err <= _PROJECT_FLOOR and err > 0.5 * err_before):
                break
            err_before = err
            _cluster_matrix(N, e0, e1, bars, g_blk, B, A)
            _solve_into(A, rhs, L, mu)
            _copy(N, Nold)
            _apply_bar_forces(Nold, e0, e1, bars, mu, h_blk, nodes, N, Y)
            moved = False  # a fixed point (N unchanged, bit for bit): the next steps would be this one again
            for j in nodes:
                for d in range(3):
                    moved = moved or N[d, j] != Nold[d, j]
            if not moved:
                break
        _cluster_matrix(N, e0, e1, bars, g_blk, B, A)
        for p in range(nb_c):
            i = bars[p]
            acc = 0.0
            for d in range(3):
                acc += (N[d, e1[i]] - N[d, e0[i]]) * (Nd[d, e1[i]] - Nd[d, e0[i]])
            rhs[p] = -acc
        _solve_into(A, rhs, L, mu)  # the velocity multipliers nu
        _apply_bar_forces(N, e0, e1, bars, mu, h_blk, nodes, Nd, Y)
        e = np.sqrt(1.0 + _bar_error(N, e0, e1, lsq, bars, rhs)) - 1.0  # | |b|/l - 1 | to first order
        if e > worst:
            worst = e
    return worst


@nb.njit(**_JIT)
def _copy(src, dst):
    """dst[:, :] = src for two (3, n) arrays, written out: numpy-style slice assignment compiles its
    broadcasting checks and their error messages (about 2.5 s on first use)."""
    for d in range(3):
        for i in range(src.shape[1]):
            dst[d, i] = src[d, i]


@nb.njit(**_JIT)
def _first_switch(on, on1, gap0, val0, gap1, val1):
    """(string, fraction of the step, switching function: 0 the gap, 1 the value) of the first branch change
    between the start (gap0, val0) and the end (gap1, val1) of a step, by linear interpolation of the
    function that changed sign; string -1 when no branch changed. A branch already out of date at the start
    (neither function changed sign) switches at fraction 0."""
    first, when, which = -1, 2.0, 0
    for j in range(on.shape[0]):
        if on1[j] == on[j]:
            continue
        th, q = 0.0, 0
        gap_flips = (gap0[j] >= 0.0) != (gap1[j] >= 0.0)
        if gap_flips:
            th = gap0[j] / (gap0[j] - gap1[j])
        if (val0[j] > 0.0) != (val1[j] > 0.0):
            tv = val0[j] / (val0[j] - val1[j])
            if not gap_flips or tv < th:
                th, q = tv, 1
        th = min(max(th, 0.0), 1.0)
        if th < when:
            first, when, which = j, th, q
    return first, when, which


#: branch switches of the string law located within one RK4 step at most (the step is then taken as is)
_MAX_SWITCHES = 64
#: Newton iterations of the projection after each RK4 step
_PROJECT_ITERATIONS = 8
#: regula falsi iterations locating one switch on the step's interpolant
_LOCATE_ITERATIONS = 40


@nb.njit(**_JIT)
def _locate_switch(N, Nd, N1, Nd1, h, th, a, b, k, z, rho, which, f0, f1):
    """Fraction of the step (from (N, Nd) over h, s, to (N1, Nd1)) at which switching function ``which``
    (0: ||s|| - rho, m; 1: Eq. A.2's value, N/m) of the string from node a to node b crosses zero, f0 at the
    start and f1 at the end: regula falsi (Illinois) from the linear estimate th, on the step's cubic Hermite
    interpolant of the two nodes' positions (its derivative for the velocities)."""
    lo, flo, hi, fhi = 0.0, f0, 1.0, f1
    side = 0
    for _ in range(_LOCATE_ITERATIONS):
        if not (lo < th < hi) or hi - lo <= 1e-15:
            break
        h00 = (1.0 + 2.0 * th) * (1.0 - th) ** 2  # the Hermite basis at th, and its derivatives d/dth
        h10 = th * (1.0 - th) ** 2
        h01 = th * th * (3.0 - 2.0 * th)
        h11 = th * th * (th - 1.0)
        d00 = 6.0 * th * (th - 1.0)
        d10 = (1.0 - th) * (1.0 - 3.0 * th)
        d11 = th * (3.0 * th - 2.0)
        ss, sd = 0.0, 0.0
        for d in range(3):
            p0, p1 = N[d, b] - N[d, a], N1[d, b] - N1[d, a]
            v0, v1 = Nd[d, b] - Nd[d, a], Nd1[d, b] - Nd1[d, a]
            p = h00 * p0 + h10 * h * v0 + h01 * p1 + h11 * h * v1
            ss += p * p
            sd += p * (d00 * (p0 - p1) / h + d10 * v0 + d11 * v1)
        gap, val = _string_terms(ss, sd, k, z, rho)
        f = gap if which == 0 else val
        if f == 0.0 or not np.isfinite(f):
            break
        if (f > 0.0) == (flo > 0.0):  # the switch is later than th
            lo, flo = th, f
            if side == -1:
                fhi *= 0.5
            side = -1
        else:
            hi, fhi = th, f
            if side == 1:
                flo *= 0.5
            side = 1
        th = lo + (hi - lo) * flo / (flo - fhi)
    return min(max(th, 0.0), 1.0)


@nb.njit(**_JIT)
def _rk4_steps(N, Nd, gamma_in, use_strings, W, dt, nsteps, project, tol,
               e0, e1, lsq, s0, s1, k, z, rho, cnp, cn, cbp, cb, cmp, cm, cgp, cg, chp, ch,
               out_every, N_out, Nd_out, gamma_out, lam_scratch, bar_error_limit):
    """Take nsteps classical RK4 steps of (N, N') in place, projecting onto the constraints after each.

    gamma_in holds gamma for the control mode (use_strings False: zero-order hold over the steps); with
    use_strings True the strings' elastic law (Eq. A.2) gives gamma at every stage. That law has a jump (a
    slack string turning taut while it lengthens takes its damping term at once) and a kink (the clamp at 0),
    and a fixed step straddling either is only first-order accurate; so each string's branch (pulling or not)
    is held over the stages, and a step that ends with a branch changed is cut at the switch (located by
    regula falsi on ||s|| - rho or on Eq. A.2's value) and continued with the branch flipped.
    Every out_every steps the state is written to N_out/Nd_out/gamma_out (row m for the m-th sample).
    Returns (steps taken, samples written, status): status 0 ok, 1 non-finite state, 2 constraint blow-up.
    """
    n = N.shape[1]
    alpha = s0.shape[0]
    g = gamma_in.copy()
    kx = np.empty((4, 3, n))  # stage slopes of N (velocities) and of N' (accelerations)
    kv = np.empty((4, 3, n))
    Nt, Ndt, N1, Nd1 = np.empty((3, n)), np.empty((3, n)), np.empty((3, n)), np.empty((3, n))
    advance = (0.5, 0.5, 1.0)  # classical RK4: stages at t + h/2, t + h/2, t + h
    on = np.zeros(alpha, dtype=np.bool_)  # each string's branch, held over the stages
    on1 = np.zeros(alpha, dtype=np.bool_)
    spare = np.zeros(alpha, dtype=np.bool_)
    gap0, val0, gap1, val1 = np.empty(alpha), np.empty(alpha), np.empty(alpha), np.empty(alpha)
    if use_strings:
        _string_switches(N, Nd, s0, s1, k, z, rho, gap0, val0, on)
    pinned = np.ones(n, dtype=np.bool_)
    for j in cn:
        pinned[j] = False
    written = 0
    project_iterations = np.int64(_PROJECT_ITERATIONS)  # a typed int, not a literal: one _project compiled
    for step in range(nsteps):
        left = dt
        h = dt
        target = -1  # the string whose located switch the trial step ends at
        for _ in range(2 * _MAX_SWITCHES + 2):
            # one classical RK4 step of h from (N, Nd) into (N1, Nd1), pinned nodes held; the strings' branches
            # held over the stages (with use_strings), else g held (written inline: compiled once)
            _copy(N, Nt)
            _copy(Nd, Ndt)
            for stage in range(4):
                if use_strings:
                    _string_gammas_held(Nt, Ndt, s0, s1, k, z, rho, on, g)
                _accel(Nt, Ndt, g, W, e0, e1, s0, s1, cnp, cn, cbp, cb, cmp, cm, cgp, cg, chp, ch, kv[stage],
                       lam_scratch)
                _copy(Ndt, kx[stage])
                if stage < 3:
                    c = advance[stage] * h
                    for d in range(3):
                        for i in range(n):
                            Nt[d, i] = N[d, i] + c * kx[stage, d, i]
                            Ndt[d, i] = Nd[d, i] + c * kv[stage, d, i]
            finite = True
            for d in range(3):
                for i in range(n):
                    if pinned[i]:
                        N1[d, i] = N[d, i]
                        Nd1[d, i] = Nd[d, i]
                        continue
                    N1[d, i] = N[d, i] + h / 6.0 * (kx[0, d, i] + 2.0 * kx[1, d, i] + 2.0 * kx[2, d, i] + kx[3, d, i])
                    Nd1[d, i] = Nd[d, i] + h / 6.0 * (kv[0, d, i] + 2.0 * kv[1, d, i] + 2.0 * kv[2, d, i]
                                                      + kv[3, d, i])
                    if not (np.isfinite(N1[d, i]) and np.isfinite(Nd1[d, i])):
                        finite = False
            if not finite:
                return step, written, 1
            if not use_strings:
                break
            if target >= 0:  # up to the switch: take it, flip the branch, go on with the rest of the step
                _copy(N1, N)
                _copy(Nd1, Nd)
                on[target] = not on[target]
                target = -1
                left -= h
                h = left
                if left <= 0.0:
                    break
                continue
            _string_switches(N1, Nd1, s0, s1, k, z, rho, gap1, val1, on1)
            same = True
            for j in range(alpha):
                if on1[j] != on[j]:
                    same = False
                    break
            if same:
                break
            _string_switches(N, Nd, s0, s1, k, z, rho, gap0, val0, spare)
            j, th, which = _first_switch(on, on1, gap0, val0, gap1, val1)
            if th <= 0.0:  # out of date at the start: flip it and try again
                on[j] = not on[j]
                continue
            f0, f1 = (gap0[j], gap1[j]) if which == 0 else (val0[j], val1[j])
            th = _locate_switch(N, Nd, N1, Nd1, h, th, s0[j], s1[j], k[j], z[j], rho[j], which, f0, f1)
            h = th * h
            target = j
        else:  # too many switches in one step: the last trial stands, branches as they are at its end
            _string_switches(N1, Nd1, s0, s1, k, z, rho, gap1, val1, on)
        _copy(N1, N)
        _copy(Nd1, Nd)
        if project:
            err = _project(N, Nd, e0, e1, lsq, cnp, cn, cbp, cb, cgp, cg, chp, ch, tol, project_iterations)
            if not err < bar_error_limit:
                return step + 1, written, 2
        if out_every > 0 and (step + 1) % out_every == 0:
            if use_strings:  # the sample's gamma: the law's, not the branch held over the last stage
                string_gammas(N, Nd, s0, s1, k, z, rho, g)
            finite = True
            for d in range(3):
                for j in range(n):
                    N_out[written, d, j] = N[d, j]
                    Nd_out[written, d, j] = Nd[d, j]
                    if not (np.isfinite(N[d, j]) and np.isfinite(Nd[d, j])):
                        finite = False
            for j in range(alpha):
                gamma_out[written, j] = g[j]
                if not np.isfinite(g[j]):
                    finite = False
            if not finite:  # a sample is kept only when all of it is finite
                return step + 1, written, 1
            written += 1
    return nsteps, written, 0


# ---------------------------------------------------------------------------------------------- clearance
#: m^2: a segment whose squared length is at most this is a point (structures.collisions)
_POINT_SQ = 1e-30
#: member count up to which a run's clearance keeps each pair's last measurement (2 (m, m) arrays: 36 MB here)
_CLEARANCE_MEMORY = 1500


@nb.njit(**_JIT)
def _clamp01(x):
    return 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)


@nb.njit(**_JIT)
def _segment_params(px, py, pz, ux, uy, uz, qx, qy, qz, vx, vy, vz):
    """(s, t, squared distance, m^2) of the closest points P0 + s u and Q0 + t v (s, t in [0, 1]) of the
    segments from P0 = (px, py, pz) along u and from Q0 along v (m): Ericson, *Real-Time Collision
    Detection* (2005), Sec. 5.1.9, ClosestPtSegmentSegment, with its two products written as cross products,
    a e - b^2 = |u x v|^2 and b f - c e = (u x v).(v x r), which keep their precision for nearly parallel
    segments (the differences cancel). Parallel (u x v = 0): s = 0 and Ericson's clamping picks a closest
    pair; zero-length segments (<= _POINT_SQ) are points."""
    rx, ry, rz = px - qx, py - qy, pz - qz
    a = ux * ux + uy * uy + uz * uz
    e = vx * vx + vy * vy + vz * vz
    f = vx * rx + vy * ry + vz * rz
    s = 0.0
    t = 0.0
    if a <= _POINT_SQ:
        if e > _POINT_SQ:
            t = _clamp01(f / e)
    else:
        c = ux * rx + uy * ry + uz * rz
        if e <= _POINT_SQ:
            s = _clamp01(-c / a)
        else:
            b = ux * vx + uy * vy + uz * vz
            nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx  # u x v
            denom = nx * nx + ny * ny + nz * nz
            if denom > 0.0:
                wx, wy, wz = vy * rz - vz * ry, vz * rx - vx * rz, vx * ry - vy * rx  # v x r
                s = _clamp01((nx * wx + ny * wy + nz * wz) / denom)
            t = (b * s + f) / e
            if t < 0.0:
                t = 0.0
                s = _clamp01(-c / a)
            elif t > 1.0:
                t = 1.0
                s = _clamp01((b - c) / a)
    dx = rx + s * ux - t * vx
    dy = ry + s * uy - t * vy
    dz = rz + s * uz - t * vz
    return s, t, dx * dx + dy * dy + dz * dz


@nb.njit(**_JIT)
def segment_distances(P0, P1, Q0, Q1, out):
    """Closest points of k segment pairs P0P1, Q0Q1 ((k, 3) arrays, m): out (k, 3) gets s, t (the closest
    points P0 + s (P1 - P0), Q0 + t (Q1 - Q0)) and the distance, m (:func:`_segment_params`)."""
    for i in range(P0.shape[0]):
        s, t, dsq = _segment_params(P0[i, 0], P0[i, 1], P0[i, 2], P1[i, 0] - P0[i, 0], P1[i, 1] - P0[i, 1],
                                    P1[i, 2] - P0[i, 2], Q0[i, 0], Q0[i, 1], Q0[i, 2], Q1[i, 0] - Q0[i, 0],
                                    Q1[i, 1] - Q0[i, 1], Q1[i, 2] - Q0[i, 2])
        out[i, 0] = s
        out[i, 1] = t
        out[i, 2] = np.sqrt(dsq)


@nb.njit(**_JIT)
def _member_pair_clearance(N, ends, radius, i, j):
    """(s, t, clearance, m) of members i, j of ``ends`` as capsules of ``radius``: centre-line distance minus
    both radii (negative: they overlap)."""
    a, b, c, d = ends[i, 0], ends[i, 1], ends[j, 0], ends[j, 1]
    s, t, dsq = _segment_params(N[0, a], N[1, a], N[2, a], N[0, b] - N[0, a], N[1, b] - N[1, a],
                                N[2, b] - N[2, a], N[0, c], N[1, c], N[2, c], N[0, d] - N[0, c],
                                N[1, d] - N[1, c], N[2, d] - N[2, c])
    return s, t, np.sqrt(dsq) - radius[i] - radius[j]


@nb.njit(**_JIT)
def _line_gap(N, ends, i, j):
    """Distance between the lines through members i and j, m: |r.(u x v)| / |u x v|, a lower bound of the
    distance of the segments (0 for parallel lines, which it cannot bound)."""
    a, b, c, d = ends[i, 0], ends[i, 1], ends[j, 0], ends[j, 1]
    ux, uy, uz = N[0, b] - N[0, a], N[1, b] - N[1, a], N[2, b] - N[2, a]
    vx, vy, vz = N[0, d] - N[0, c], N[1, d] - N[1, c], N[2, d] - N[2, c]
    nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
    nn = nx * nx + ny * ny + nz * nz
    if not nn > 0.0:
        return 0.0
    g = abs((N[0, a] - N[0, c]) * nx + (N[1, a] - N[1, c]) * ny + (N[2, a] - N[2, c]) * nz) / np.sqrt(nn)
    return g * (1.0 - 1e-12)  # rounding: never above the segments' distance


@nb.njit(**_JIT)
def _order_by(order, key, budget):
    """Insertion sort of ``order`` (m,) int64 by (key[i], i) in place, giving up after ``budget`` moves
    (negative: none); returns the moves made (past the budget: the order is left part-sorted)."""
    moves = 0
    for oi in range(1, order.shape[0]):
        i = order[oi]
        k = key[i]
        q = oi - 1
        while q >= 0 and (key[order[q]] > k or (key[order[q]] == k and order[q] > i)):
            order[q + 1] = order[q]
            q -= 1
            moves += 1
        order[q + 1] = i
        if 0 <= budget < moves:
            return moves
    return moves


@nb.njit(**_JIT)
def _member_boxes(N, ends, radius, lo, hi, order, rank, resort):
    """The members' axis-aligned boxes, each inflated by its radius, into lo, hi (m, 3), m; ``order`` (m,) the
    members by lo x, ties by index (the sweep's order: one order whatever sorts it), rank (m,) each member's
    place in it. resort: ``order`` holds the last frame's, which an insertion sort mends in about m moves
    when the members moved little (past 8 m it gives up); otherwise numpy's sort, whose ties the insertion
    sort then puts in index order."""
    m = ends.shape[0]
    for i in range(m):
        for d in range(3):
            x0 = N[d, ends[i, 0]]
            x1 = N[d, ends[i, 1]]
            lo[i, d] = min(x0, x1) - radius[i]
            hi[i, d] = max(x0, x1) + radius[i]
    key = lo[:, 0]
    if not resort or _order_by(order, key, 8 * m) > 8 * m:
        sorted_x = np.argsort(key)
        for oi in range(m):  # written out: slice assignment compiles its broadcasting checks (module doc)
            order[oi] = sorted_x[oi]
        _order_by(order, key, np.int64(-1))  # typed, not a literal: one _order_by compiled
    for oi in range(m):
        rank[order[oi]] = oi


@nb.njit(**_JIT)
def _remember(seen, seen_at, travel, i, j, c):
    """Pair i < j measured at clearance c, m: kept with the members' travel so far (:func:`_sweep`'s memory;
    nothing when it keeps none)."""
    if seen.shape[0]:
        seen[i, j] = c
        seen_at[i, j] = travel[i] + travel[j]


@nb.njit(**_JIT)
def _sweep(N, ends, radius, exempt, threshold, lo, hi, order, rank, seed, best_pair, best_val, hit_pair, hit_val,
           offset, seen, seen_at, travel, slack):
    """The sort-and-sweep of :func:`member_clearance` on boxes from :func:`_member_boxes`, hits written from
    row ``offset`` of hit_pair, hit_val (as far as they hold); returns this shape's hit count.

    seed (2,): a pair (i < j; -1, -1 for none) whose clearance bounds the sweep from the start (the previous
    frame's least, :func:`member_clearance_frames`). The answer is the seedless one bit for bit: the least
    clearance, on a tie the pair first in sweep order (what a sweep without seed keeps, its update being
    strict), each pair measured in the same orientation (the member first in sweep order first); boxes are
    pruned only when strictly farther than the bound, so a pair tying with the seed is still measured. The
    hits (clearance < threshold <= the bound) are measured either way, in sweep order.

    seen, seen_at (m, m), travel (m,): what earlier frames measured ((0, 0) and (0,): nothing kept). seen[i, j]
    (i < j) the clearance of pair i, j when last measured (-inf: never), seen_at[i, j] travel[i] + travel[j]
    then; travel the members' motion so far (m: per frame the larger displacement of its two end nodes).
    A segment whose end nodes move by at most d has every point moved by at most d, so the clearance of a
    pair has fallen since by at most the travel since: seen - (travel[i] + travel[j] - seen_at) bounds it
    from below, and a pair whose bound less ``slack`` (m: the round-off of two measurements and of the travel
    sums, far below it) lies strictly beyond the reach is left out like a box that far; the answers are
    those without the memory, bit for bit."""
    m = ends.shape[0]
    best = np.inf
    best_pair[0] = -1
    best_pair[1] = -1
    best_val[0] = 0.0
    best_val[1] = 0.0
    best_val[2] = np.inf
    at_i, at_j = -1, -1  # the sweep position (ranks) of the best pair; -1: none before every pair
    if seed[0] >= 0:
        i, j = (seed[0], seed[1]) if rank[seed[0]] < rank[seed[1]] else (seed[1], seed[0])
        s, t, c = _member_pair_clearance(N, ends, radius, i, j)
        if i > j:
            s, t = t, s
        _remember(seen, seen_at, travel, seed[0], seed[1], c)
        best = c
        best_pair[0], best_pair[1] = seed[0], seed[1]
        best_val[0], best_val[1], best_val[2] = s, t, c
        at_i, at_j = rank[i], rank[j]
    count = 0
    cap = hit_pair.shape[0]
    for oi in range(m):
        i = order[oi]
        for oj in range(oi + 1, m):
            j = order[oj]
            reach = max(threshold, best)
            if lo[j, 0] - hi[i, 0] > reach:
                break  # sorted by lo x: every later box is at least as far along x
            if (ends[i, 0] == ends[j, 0] or ends[i, 0] == ends[j, 1] or ends[i, 1] == ends[j, 0]
                    or ends[i, 1] == ends[j, 1]):
                continue  # members sharing a node touch by construction
            if (lo[j, 1] - hi[i, 1] > reach or lo[i, 1] - hi[j, 1] > reach or lo[j, 2] - hi[i, 2] > reach
                    or lo[i, 2] - hi[j, 2] > reach):
                continue
            i2, j2 = (j, i) if i > j else (i, j)
            if seen.shape[0]:
                if seen[i2, j2] - (travel[i2] + travel[j2] - seen_at[i2, j2]) - slack > reach:
                    continue  # that far when last measured, and not moved enough since to come nearer
            if _line_gap(N, ends, i, j) - radius[i] - radius[j] > reach:
                continue  # the lines that carry them are that far apart already
            if len(exempt):
                key = i2 * m + j2
                k = np.searchsorted(exempt, key)
                if k < len(exempt) and exempt[k] == key:
                    continue
            s, t, c = _member_pair_clearance(N, ends, radius, i, j)
            if i > j:
                s, t = t, s
            _remember(seen, seen_at, travel, i2, j2, c)
            if c < threshold:
                if offset + count < cap:
                    hit_pair[offset + count, 0] = i2
                    hit_pair[offset + count, 1] = j2
                    hit_val[offset + count, 0] = s
                    hit_val[offset + count, 1] = t
                    hit_val[offset + count, 2] = c
                count += 1
            if c < best or (c == best and (oi < at_i or (oi == at_i and oj < at_j))):
                best = c
                best_pair[0] = i2
                best_pair[1] = j2
                best_val[0] = s
                best_val[1] = t
                best_val[2] = c
                at_i, at_j = oi, oj
    return count


@nb.njit(**_JIT)
def member_clearance(N, ends, radius, exempt, threshold, best_pair, best_val, hit_pair, hit_val):
    """Clearance of every pair of members that share no node, by sort-and-sweep on their axis-aligned boxes
    (each inflated by its radius) along x: a pair is measured exactly only when its boxes are not farther
    apart than max(threshold, the least clearance found so far) on all three axes (the box gap is a lower
    bound of the clearance), so the cost grows about linearly with the member count for a spread-out
    structure.

    N (3, n) m; ends (m, 2) int64 node indices; radius (m,) m; exempt (e,) int64 sorted keys i * m + j (i < j)
    of pairs not to measure (the design's own crossings); threshold m. Writes the least clearance's
    pair (i < j) into best_pair (2,) (-1, -1 when no pair exists) and (s, t, clearance) into best_val (3,);
    every pair with clearance < threshold into hit_pair (cap, 2), hit_val (cap, 3) as far as they hold.
    Returns how many pairs are below the threshold (more than cap: call again with room for them)."""
    m = ends.shape[0]
    lo, hi = np.empty((m, 3)), np.empty((m, 3))
    order, rank = np.empty(m, np.int64), np.empty(m, np.int64)
    _member_boxes(N, ends, radius, lo, hi, order, rank, m < 0)  # no resort: a bool value, not a literal
    no_seed = np.full(2, -1, np.int64)
    return _sweep(N, ends, radius, exempt, threshold, lo, hi, order, rank, no_seed, best_pair, best_val,
                  hit_pair, hit_val, np.int64(0),  # a typed 0, not a literal: one _sweep compiled
                  np.empty((0, 0)), np.empty((0, 0)), np.empty(0), 0.0)


@nb.njit(**_JIT)
def member_clearance_frames(Ns, ends, radius, exempt, threshold, best_pair, best_val, hit_frame, hit_pair,
                            hit_val):
    """:func:`member_clearance` of every frame of Ns (T, 3, n), m, in one call: best_pair (T, 2) and best_val
    (T, 3) per frame; the hits of all frames in frame order (each frame's in its sweep order) into hit_frame
    (cap,), hit_pair (cap, 2), hit_val (cap, 3) as far as they hold. Each frame's sweep starts bounded by the
    previous frame's least pair (:func:`_sweep`'s seed: the same answers, found with fewer pairs measured).
    Returns the hit count of all frames (more than cap: call again with room for them).

    Up to _CLEARANCE_MEMORY members, each pair's clearance when last measured is kept with the members'
    travel since (:func:`_sweep`'s seen, seen_at, travel): a pair is measured again only once the members
    have moved enough to come within reach (the arm's 5 s: 67 pairs a frame where the boxes let 510 by)."""
    T, m, n = Ns.shape[0], ends.shape[0], Ns.shape[2]
    lo, hi = np.empty((m, 3)), np.empty((m, 3))
    order, rank = np.empty(m, np.int64), np.empty(m, np.int64)
    seed = np.full(2, -1, np.int64)
    cap = hit_frame.shape[0]
    count = np.int64(0)  # typed, not a literal: one _sweep compiled
    keep = m if m <= _CLEARANCE_MEMORY else 0
    seen, seen_at, travel = np.full((keep, keep), -np.inf), np.zeros((keep, keep)), np.zeros(keep)
    step = np.empty(n)
    for f in range(T):
        N = Ns[f]
        slack = 0.0
        if keep:
            size = 0.0
            for j in range(n):  # how far each node moved since the last frame, m; the coordinates' size
                if f:
                    dx, dy, dz = N[0, j] - Ns[f - 1, 0, j], N[1, j] - Ns[f - 1, 1, j], N[2, j] - Ns[f - 1, 2, j]
                    step[j] = np.sqrt(dx * dx + dy * dy + dz * dz)
                size = max(size, abs(N[0, j]), abs(N[1, j]), abs(N[2, j]))
            far = 0.0
            for i in range(m):
                if f:
                    travel[i] += max(step[ends[i, 0]], step[ends[i, 1]])
                far = max(far, travel[i])
            slack = 1e-10 * (size + far + radius.max())
        _member_boxes(N, ends, radius, lo, hi, order, rank, f > 0)
        got = _sweep(N, ends, radius, exempt, threshold, lo, hi, order, rank, seed, best_pair[f], best_val[f],
                     hit_pair, hit_val, count, seen, seen_at, travel, slack)
        for h in range(count, min(count + got, cap)):
            hit_frame[h] = f
        count += got
        seed[0], seed[1] = best_pair[f, 0], best_pair[f, 1]
    return count


@nb.njit(**_JIT)
def pair_motion(N, Nd, ends, pairs, st, out):
    """How the clearance of member pairs moves (``structures.avoidance``): for pair k (members pairs[k]
    of ``ends``, closest points at parameters st[k] = (s, t)), with w = P(s) - Q(t), D = |w|, n = w / D,
    writes out[k] = (D, n_x, n_y, n_z, d' = n . w', c) where c is the part of d'' that does not depend on
    the accelerations: (|w'|^2 - (n . w')^2) / D less the closest points' own motion f_tauF^T (f_FF)^-1
    f_Ftau over the parameters strictly inside (0, 1) (the module doc of ``structures.avoidance``).
    D = 0 (crossing centre lines) writes n = 0, d' = 0, c = 0."""
    for k in range(pairs.shape[0]):
        a0, a1 = ends[pairs[k, 0], 0], ends[pairs[k, 0], 1]
        b0, b1 = ends[pairs[k, 1], 0], ends[pairs[k, 1], 1]
        s, t = st[k, 0], st[k, 1]
        u = np.empty(3)
        v = np.empty(3)
        ud = np.empty(3)
        vd = np.empty(3)
        w = np.empty(3)
        wd = np.empty(3)
        for d in range(3):
            u[d] = N[d, a1] - N[d, a0]
            v[d] = N[d, b1] - N[d, b0]
            ud[d] = Nd[d, a1] - Nd[d, a0]
            vd[d] = Nd[d, b1] - Nd[d, b0]
            w[d] = N[d, a0] + s * u[d] - N[d, b0] - t * v[d]
            wd[d] = Nd[d, a0] + s * ud[d] - Nd[d, b0] - t * vd[d]
        D = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        out[k, 0] = D
        if not D > 0.0:
            for c in range(1, 6):
                out[k, c] = 0.0
            continue
        nu = nv = nw = uu = vv = uv = uw = vw = ww = nud = nvd = 0.0
        for d in range(3):
            n = w[d] / D
            out[k, 1 + d] = n
            nu += n * u[d]
            nv += n * v[d]
            nw += n * wd[d]
            nud += n * ud[d]
            nvd += n * vd[d]
            uu += u[d] * u[d]
            vv += v[d] * v[d]
            uv += u[d] * v[d]
            uw += u[d] * wd[d]
            vw += v[d] * wd[d]
            ww += wd[d] * wd[d]
        out[k, 4] = nw
        Hss = (uu - nu * nu) / D
        Htt = (vv - nv * nv) / D
        Hst = (-uv + nu * nv) / D
        fs = nud + (uw - nu * nw) / D
        ft = -nvd - (vw - nv * nw) / D
        free_s = s > 1e-9 and s < 1.0 - 1e-9 and uu > 0.0
        free_t = t > 1e-9 and t < 1.0 - 1e-9 and vv > 0.0
        corr = 0.0
        if free_s and free_t:
            det = Hss * Htt - Hst * Hst
            if det > 1e-10 * max(Hss * Htt, 1e-300):
                corr = (Htt * fs * fs - 2.0 * Hst * fs * ft + Hss * ft * ft) / det
            else:  # parallel: the pseudo-inverse of the (rank <= 1) 2 x 2 system
                tr = Hss + Htt
                if tr > 0.0:
                    proj = (Hss * fs + Hst * ft) * fs + (Hst * fs + Htt * ft) * ft  # f^T H f
                    corr = proj / (tr * tr)  # H = tr e e^T: f^T H^+ f = (e.f)^2 / tr = f^T H f / tr^2
        elif free_s and Hss > 0.0:
            corr = fs * fs / Hss
        elif free_t and Htt > 0.0:
            corr = ft * ft / Htt
        out[k, 5] = (ww - nw * nw) / D - corr


# ---------------------------------------------------------------------------------------------- closed loop
# The force-density controller of ``structures.control`` (Ch. 3) and the RK4 step of the loop, compiled for
# the runs ``structures.fastloop`` covers: exact mode, cost "l2", gamma actuation, x/y/z rows, references
# tabulated on the run's grid, no avoidance. The same algorithm as ``control.affine_map`` (Eq. 3.10 exact),
# ``Controller.desired`` (Eqs. 3.8, 3.20, 3.24) and ``control.projection_l2`` (Eq. 3.28's dual); a step the
# compiled path cannot certify goes back to Python.

#: loop codes: 0 every step taken; 1 the controller's answer at the last state is left to Python (Newton did
#: not converge, a singular cluster, a non-finite answer); 2 the RK4 step failed (its status in last[1])
LOOP_DONE, LOOP_HANDBACK, LOOP_RK4_FAILED = 0, 1, 2
#: what :func:`_projection_l2` ended with
NEWTON_CONVERGED, NEWTON_EXHAUSTED, NEWTON_SINGULAR = 0, 1, 2
#: semismooth Newton iterations and backtracking halvings (``control.projection_l2``'s defaults)
_NEWTON_ITERATIONS = 30
_NEWTON_BACKTRACKS = 40
#: Levenberg-Marquardt weight of Newton's matrix: J + (1e-13 + NEWTON_LM min(1, ||F|| / scale)) (tr J / m) I
NEWTON_LM = 1e-6
#: a Newton step is taken whole when it cuts ||F|| by this factor; otherwise Armijo on the dual objective
NEWTON_FAST = 0.5


#: rows of the Cholesky factor computed together (their inner products are independent chains)
_CHOLESKY_BLOCK = 4
#: below this order the plain row-by-row form is the faster
_CHOLESKY_BLOCKED_FROM = 12


@nb.njit(**_JIT)
def _cholesky(A, L):
    """A = L L^T for a symmetric (n, n) A into the lower triangle of L, row by row (column-oriented inner
    products over contiguous rows; :func:`_solve` and the compiled closed loop); False when A is not
    positive definite (or NaN). From order _CHOLESKY_BLOCKED_FROM on, four rows go together: their entries
    left of the block are four independent inner products (the processor overlaps them; a single one waits
    on each addition), each summed in the same order as alone — the same bits as row by row."""
    n = A.shape[0]
    j = 0
    while j < n:
        rows = _CHOLESKY_BLOCK if n >= _CHOLESKY_BLOCKED_FROM and j + _CHOLESKY_BLOCK <= n else 1
        start = j * (rows > 1)  # the row's entries the block has not computed (a product: no literal 0)
        if rows > 1:
            for i in range(j):
                v0, v1, v2, v3 = A[j, i], A[j + 1, i], A[j + 2, i], A[j + 3, i]
                for p in range(i):
                    f = L[i, p]
                    v0 -= L[j, p] * f
                    v1 -= L[j + 1, p] * f
                    v2 -= L[j + 2, p] * f
                    v3 -= L[j + 3, p] * f
                d = L[i, i]
                L[j, i], L[j + 1, i], L[j + 2, i], L[j + 3, i] = v0 / d, v1 / d, v2 / d, v3 / d
        for jj in range(j, j + rows):  # the rest row by row (the block's own triangle), inner products
            for i in range(start, jj + 1):
                v = A[jj, i]
                for p in range(i):
                    v -= L[jj, p] * L[i, p]
                if i < jj:
                    L[jj, i] = v / L[i, i]
                elif v > 0.0:
                    L[jj, jj] = np.sqrt(v)
                else:
                    return False
        j += rows
    return True


@nb.njit(**_JIT)
def _cholesky_solve(L, X):
    """X <- (L L^T)^-1 X in place, X (n, k): forward then back substitution, all k columns at once."""
    n, k = X.shape
    for i in range(n):
        for p in range(i):
            f = L[i, p]
            for c in range(k):
                X[i, c] -= f * X[p, c]
        f = L[i, i]
        for c in range(k):
            X[i, c] /= f
    for i in range(n - 1, -1, -1):
        for p in range(i + 1, n):
            f = L[p, i]
            for c in range(k):
                X[i, c] -= f * X[p, c]
        f = L[i, i]
        for c in range(k):
            X[i, c] /= f


@nb.njit(**_JIT)
def _affine_rows(N, Nd, bars, s0, s1, H, DsT, Y0, G, Q, Y0b, rows, Gamma, a0):
    """The objective rows of the exact affine map N'' = a0 + sum_j gamma_j a_j at (N, N') (``control.
    affine_map``): Gamma (m, alpha) m/s^2 per N/m and a0 (m,) m/s^2, row r the coordinate rows[1, r] of
    column rows[2, r] of the restricted operators H (beta_a, h), Ds (given transposed: DsT (h, alpha)) and
    Y0 (3, h); bars (2, beta_a) the active bars' ends. False when the bar system is not positive definite
    (Python's least squares takes over).

    a_j = s_j (x) Ds_j + B diag(Lambda_j) H with lambda = A^-1 (r0 + Rg gamma), A = (B^T B) o G,
    r0 = -|b'|^2 - b . Y0b, Rg = (B^T S) o Q (Eqs. 2.17, 2.37, 3.10 exact); the bar part of row r is
    sum_i Rg[i, j] (A^-1 (B[d] o H[:, p]))_i (A symmetric), so the solve takes m + 1 right-hand sides."""
    m, alpha, nb_a = Gamma.shape[0], Gamma.shape[1], bars.shape[1]
    S = np.empty((3, alpha))
    for j in range(alpha):
        for d in range(3):
            S[d, j] = N[d, s1[j]] - N[d, s0[j]]
    for r in range(m):  # the strings' own pull: S[d, j] Ds[j, p]  (Eq. 2.37)
        d, p = rows[1, r], rows[2, r]
        for j in range(alpha):
            Gamma[r, j] = S[d, j] * DsT[p, j]
        a0[r] = Y0[d, p]
    if nb_a == 0:
        return True
    B = np.empty((3, nb_a))
    Bd = np.empty((3, nb_a))
    for i in range(nb_a):
        for d in range(3):
            B[d, i] = N[d, bars[1, i]] - N[d, bars[0, i]]
            Bd[d, i] = Nd[d, bars[1, i]] - Nd[d, bars[0, i]]
    A = np.empty((nb_a, nb_a))
    for i in range(nb_a):
        for q in range(nb_a):
            A[i, q] = (B[0, i] * B[0, q] + B[1, i] * B[1, q] + B[2, i] * B[2, q]) * G[i, q]
    L = np.empty((nb_a, nb_a))
    if not _cholesky(A, L):
        return False
    X = np.empty((nb_a, m + 1))  # [r0, B[d_r] o H[:, p_r] for every row]
    for i in range(nb_a):
        X[i, 0] = -(Bd[0, i] * Bd[0, i] + Bd[1, i] * Bd[1, i] + Bd[2, i] * Bd[2, i]) \
            - (B[0, i] * Y0b[0, i] + B[1, i] * Y0b[1, i] + B[2, i] * Y0b[2, i])
        for r in range(m):
            X[i, 1 + r] = B[rows[1, r], i] * H[i, rows[2, r]]
    _cholesky_solve(L, X)
    Rg = np.empty((nb_a, alpha))
    for i in range(nb_a):
        b0, b1, b2 = B[0, i], B[1, i], B[2, i]
        for j in range(alpha):
            Rg[i, j] = (b0 * S[0, j] + b1 * S[1, j] + b2 * S[2, j]) * Q[i, j]
    for r in range(m):
        d, p = rows[1, r], rows[2, r]
        acc = 0.0
        for i in range(nb_a):  # a0 = Y0 + B (lam0 o H)  (Eq. 2.39a at gamma = 0)
            acc += B[d, i] * (X[i, 0] * H[i, p])
        a0[r] += acc
        for i in range(nb_a):
            x = X[i, 1 + r]
            for j in range(alpha):
                Gamma[r, j] += Rg[i, j] * x
    return True


@nb.njit(**_JIT)
def _desired_rows(N, Nd, k, rows, refs, gains, feedforward, out):
    """(m,) the L N'' R the objectives ask for at step k (``Controller.desired``), row r of kind rows[0, r]
    (0 position: Eq. 3.8, Ybar'' - E' Psi - E Theta; 1 velocity: Eq. 3.20, Ybar' - E_v Psi; 2 acceleration:
    Eq. 3.24, Ybar'') on coordinate rows[1, r] of node rows[3, r]; refs (3, steps, m) Ybar, Ybar', Ybar''
    tabulated on the run's grid; gains (2, m, m) Psi and Theta acting on the row vector (block diagonal)."""
    m = out.shape[0]
    E = np.empty(m)
    Ed = np.empty(m)
    for r in range(m):
        pos, vel = N[rows[1, r], rows[3, r]], Nd[rows[1, r], rows[3, r]]
        if rows[0, r] == 0:
            E[r] = pos - refs[0, k, r]
            Ed[r] = vel - (refs[1, k, r] if feedforward else 0.0)
        else:
            E[r] = 0.0
            Ed[r] = vel - refs[0, k, r]
    for r in range(m):
        a, b = 0.0, 0.0
        for q in range(m):
            a += Ed[q] * gains[0, q, r]
            b += E[q] * gains[1, q, r]
        if rows[0, r] == 0:
            out[r] = (refs[2, k, r] if feedforward else 0.0) - a - b
        elif rows[0, r] == 1:
            out[r] = (refs[1, k, r] if feedforward else 0.0) - a
        else:
            out[r] = refs[0, k, r]


@nb.njit(**_JIT)
def _newton_primal(C, y, bounds, v, x):
    """v = C^T y and x = clip(v, bounds[0], bounds[1]): the minimiser of Eq. 3.28's Lagrangian for the
    multiplier y."""
    m, n = C.shape
    for j in range(n):
        v[j] = 0.0
    for r in range(m):
        f = y[r]
        for j in range(n):
            v[j] += C[r, j] * f
    for j in range(n):
        x[j] = min(max(v[j], bounds[0, j]), bounds[1, j])


@nb.njit(**_JIT)
def _newton_residual(C, x, d, F):
    """F = C x - d; returns ||F||_2. Four rows at a time (independent sums the processor overlaps; one alone
    waits on every addition), each row's sum and then ||F||^2 in the same order as row by row (the same
    bits)."""
    m, n = C.shape
    r = 0
    while r < m:
        if r + 4 <= m:
            a0, a1, a2, a3 = 0.0, 0.0, 0.0, 0.0
            for j in range(n):
                xj = x[j]
                a0 += C[r, j] * xj
                a1 += C[r + 1, j] * xj
                a2 += C[r + 2, j] * xj
                a3 += C[r + 3, j] * xj
            F[r], F[r + 1], F[r + 2], F[r + 3] = a0 - d[r], a1 - d[r + 1], a2 - d[r + 2], a3 - d[r + 3]
            r += 4
        else:
            acc = 0.0
            for j in range(n):
                acc += C[r, j] * x[j]
            F[r] = acc - d[r]
            r += 1
    nF = 0.0
    for r in range(m):
        nF += F[r] * F[r]
    return np.sqrt(nF)


@nb.njit(**_JIT)
def _dual_objective(v, x, d, y):
    """theta(y) = v.x - 1/2 ||x||^2 - d.y: Eq. 3.28's dual objective at the multiplier y (v = C^T y,
    x = clip(v)), whose gradient is F = C x - d."""
    theta = 0.0
    for j in range(v.shape[0]):
        theta += v[j] * x[j] - 0.5 * x[j] * x[j]
    for r in range(d.shape[0]):
        theta -= d[r] * y[r]
    return theta


@nb.njit(**_JIT)
def _projection_l2(C, d, bounds, y, x, tol, max_iter, backtracks):
    """min 1/2 ||x||^2 s.t. C x = d, lo <= x <= hi (Eq. 3.28) by regularised semismooth Newton on its dual,
    y (m,) the warm start updated in place, x (n,) the answer: ``control.projection_l2`` (bounds (2, n): lo,
    and hi +inf for no upper bound). Newton matrix J = C_F C_F^T + (1e-13 + NEWTON_LM min(1, ||F|| / scale))
    max(1, tr J / m) I over the strings strictly inside their bounds; a step is taken whole when it cuts
    ||F|| by NEWTON_FAST, else it backtracks to Armijo's decrease of the dual objective. Returns
    NEWTON_CONVERGED when ||C x - d|| <= tol scale (scale = max(1, max |d|)), NEWTON_EXHAUSTED when max_iter
    steps did not get there, NEWTON_SINGULAR when J was not positive definite to a Cholesky (numpy's LU may
    still solve it: the Python path's to try)."""
    m, n = C.shape
    scale = 1.0
    for r in range(m):
        scale = max(scale, abs(d[r]))
    v, vn, xn = np.empty(n), np.empty(n), np.empty(n)
    F, Fn, yn, step = np.empty(m), np.empty(m), np.empty(m), np.empty((m, 1))
    J, L, CT = np.empty((m, m)), np.empty((m, m)), np.empty((n, m))
    for r in range(m):
        for j in range(n):
            CT[j, r] = C[r, j]
    _newton_primal(C, y, bounds, v, x)
    nF = _newton_residual(C, x, d, F)
    theta = _dual_objective(v, x, d, y)
    for _ in range(max_iter):
        if nF <= tol * scale:
            return NEWTON_CONVERGED
        for r in range(m):  # J = C_F C_F^T, string by string (outer products: contiguous rows of C^T)
            for q in range(m):
                J[r, q] = 0.0
        for j in range(n):
            if v[j] > bounds[0, j] and v[j] < bounds[1, j]:
                for r in range(m):
                    c = CT[j, r]
                    for q in range(m):
                        J[r, q] += c * CT[j, q]
        trace = 0.0
        for r in range(m):
            trace += J[r, r]
        reg = (1e-13 + NEWTON_LM * min(1.0, nF / scale)) * max(1.0, trace / m)
        for r in range(m):
            J[r, r] += reg
            step[r, 0] = -F[r]
        if not _cholesky(J, L):
            return NEWTON_SINGULAR
        _cholesky_solve(L, step)
        slope = 0.0
        for r in range(m):
            slope += F[r] * step[r, 0]
        t = 1.0
        nFn, theta_n = nF, theta
        for _ in range(backtracks):
            for r in range(m):
                yn[r] = y[r] + t * step[r, 0]
            _newton_primal(C, yn, bounds, vn, xn)
            nFn = _newton_residual(C, xn, d, Fn)
            theta_n = _dual_objective(vn, xn, d, yn)
            if (t == 1.0 and nFn <= NEWTON_FAST * nF) or theta_n <= theta + 1e-4 * t * slope:
                break
            t *= 0.5
        for r in range(m):
            y[r] = y[r] + t * step[r, 0]
            F[r] = Fn[r]
        for j in range(n):
            v[j] = vn[j]
            x[j] = xn[j]
        nF, theta = nFn, theta_n
    return NEWTON_CONVERGED if nF <= tol * scale else NEWTON_EXHAUSTED


@nb.njit(**_JIT)
def closed_loop_steps(N, Nd, gamma, step0, nsteps, keep_every, W, dt, project, proj_tol, bar_error_limit,
                      e0, e1, lsq, s0, s1, k, z, rho, cnp, cn, cbp, cb, cmp, cm, cgp, cg, chp, ch,
                      bars, H, DsT, Y0, G, Q, Y0b, rows, refs, gains, feedforward, bounds, y, newton_tol,
                      N_out, Nd_out, gamma_out, residual_out, last):
    """The closed loop of ``structures.simulate.LiveRun`` for nsteps steps from step step0: each step one RK4
    step (:func:`_rk4_steps`, projected) with gamma held, then the controller's answer at the new state
    (``Controller.step``, exact mode, cost l2): Gamma and mu (Eq. 3.27; :func:`_affine_rows`,
    :func:`_desired_rows`), gamma by Eq. 3.28 (:func:`_projection_l2`) warm-started from y, its residual
    ||Gamma gamma - mu||_2 (m/s^2). The controller's arrays as :func:`_affine_rows` and :func:`_desired_rows`
    take them; bounds (2, alpha) lo, hi.

    (N, N') and gamma (the answer at the current state) advance in place, and y with them; a step whose count
    is a multiple of keep_every writes its state, gamma and residual into row w of N_out, Nd_out, gamma_out,
    residual_out. Returns (steps taken, samples written, loop code): LOOP_DONE; LOOP_HANDBACK, the state
    advanced but its answer left to Python (last[2] the Newton outcome there, y its last iterate when it ran
    out of iterations, else as before); LOOP_RK4_FAILED, the state as before the failed step, last[1] the RK4
    loop's status. last[0]: the residual of the last answer."""
    n, alpha, m = N.shape[1], gamma.shape[0], rows.shape[1]
    N1, Nd1 = np.empty((3, n)), np.empty((3, n))
    no_N, no_g = np.empty((0, 3, n)), np.empty((0, alpha))
    lam = np.zeros(e0.shape[0])
    Gamma, a0, mu, g1, F = np.empty((m, alpha)), np.empty(m), np.empty(m), np.empty(alpha), np.empty(m)
    # typed values, not literals (a literal is a type of its own): _rk4_steps compiled once
    one, no_out = np.int64(1), np.int64(0)
    iterations, backtracks = np.int64(_NEWTON_ITERATIONS), np.int64(_NEWTON_BACKTRACKS)
    use_strings = project != project  # False: gamma held over the stages
    written = 0
    for i in range(nsteps):
        _copy(N, N1)
        _copy(Nd, Nd1)
        _, _, st = _rk4_steps(N1, Nd1, gamma, use_strings, W, dt, one, project, proj_tol,
                              e0, e1, lsq, s0, s1, k, z, rho, cnp, cn, cbp, cb, cmp, cm, cgp, cg, chp, ch,
                              no_out, no_N, no_N, no_g, lam, bar_error_limit)
        if st != 0:
            last[1] = st
            return i, written, LOOP_RK4_FAILED
        _copy(N1, N)
        _copy(Nd1, Nd)
        if not _affine_rows(N, Nd, bars, s0, s1, H, DsT, Y0, G, Q, Y0b, rows, Gamma, a0):
            return i + 1, written, LOOP_HANDBACK
        _desired_rows(N, Nd, step0 + i + 1, rows, refs, gains, feedforward, mu)
        for r in range(m):
            mu[r] = mu[r] - a0[r]
        yk = y.copy()
        newton = _projection_l2(Gamma, mu, bounds, yk, g1, newton_tol, iterations, backtracks)
        if newton != NEWTON_CONVERGED:
            last[2] = newton
            if newton == NEWTON_EXHAUSTED:  # as the Python path leaves it: its warm start the last iterate
                for r in range(m):
                    y[r] = yk[r]
            return i + 1, written, LOOP_HANDBACK
        res = _newton_residual(Gamma, g1, mu, F)  # ||Gamma gamma - mu||, the same sums
        if not np.isfinite(res):  # Python's finiteness check says what became of the run
            return i + 1, written, LOOP_HANDBACK
        for r in range(m):
            y[r] = yk[r]
        for j in range(alpha):
            gamma[j] = g1[j]
        last[0] = res
        if (step0 + i + 1) % keep_every == 0:
            for d in range(3):
                for j in range(n):
                    N_out[written, d, j] = N[d, j]
                    Nd_out[written, d, j] = Nd[d, j]
            for j in range(alpha):
                gamma_out[written, j] = gamma[j]
            residual_out[written] = res
            written += 1
    return nsteps, written, LOOP_DONE
