"""Compiled kernels of the learned model (numba, the optional ``fast`` extra): the residual
memory's lookup and the refinement of one start, row by row. Imported only when numba is
installed; :mod:`tendonlab.control.learned.memory` and :mod:`tendonlab.control.learned.refine`
hold what they compute in numpy terms, and the tests check that both give the same results.

Every function works on one row at a time in the same order of operations as the numpy code,
so the results differ only in the last bits of sums (the order of a matrix product's terms, the
last bit of a ``tanh``), far below the 1e-9 mm the tests ask for.
"""

from __future__ import annotations

import math

import numba
import numpy as np

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
# tanh's polynomial: its terms may be reordered and fused (it vectorises); no assumption about
# infinities or NaN. The network's sums stay in order: reordered (vectorised) sums moved the
# commands of 10 of 32,225 targets by up to 8e-3 mm from the numpy path's (a step that barely
# improves the predicted error kept by one and refused by the other), sums in order of none.
_JIT_SUMS = dict(_JIT, fastmath={"reassoc", "contract"})
_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e00


@numba.njit(**_JIT)
def _lookup(x, low, cell, counts, starts, order, actions, residuals, scale, bound, k, best_d, best_i, base, offset, out):
    """The memory term at one command ``x`` ``(n,)`` into ``out`` ``(3,)``; False where the
    ``k``-th and ``k+1``-th nearest within the radius (``bound`` its square) tie (``out`` unset)."""
    n = x.size
    for j in range(n):
        base[j] = np.int64(math.floor((x[j] - low[j]) / cell))
    found = 0
    for c in range(3**n):
        rest = c  # the neighbouring cell c: offsets -1, 0, +1 per coordinate (base-3 digits of c)
        for j in range(n - 1, -1, -1):
            offset[j] = rest % 3 - 1
            rest //= 3
        inside = True
        cid = np.int64(0)
        for j in range(n):
            coord = base[j] + offset[j]
            if coord < 0 or coord >= counts[j]:
                inside = False
                break
            cid = cid * counts[j] + coord
        if not inside:
            continue
        for s in range(starts[cid], starts[cid + 1]):
            i = order[s]
            dist2 = 0.0  # as the k-d tree: squared differences summed in coordinate order
            for j in range(n):
                diff = actions[i, j] - x[j]
                dist2 += diff * diff
            if not dist2 < bound:
                continue
            if found == k + 1:  # keep the k + 1 nearest, sorted
                if not dist2 < best_d[k]:
                    continue
                at = k
            else:
                at = found
                found += 1
            while at > 0 and best_d[at - 1] > dist2:
                best_d[at] = best_d[at - 1]
                best_i[at] = best_i[at - 1]
                at -= 1
            best_d[at] = dist2
            best_i[at] = i
    if found == k + 1 and best_d[k - 1] == best_d[k]:
        return False
    wsum = 0.0
    acc0 = 0.0
    acc1 = 0.0
    acc2 = 0.0
    for s in range(min(found, k)):
        q = math.sqrt(best_d[s]) / scale
        w = math.exp(-(q * q))
        wsum += w
        i = best_i[s]
        acc0 += w * residuals[i, 0]
        acc1 += w * residuals[i, 1]
        acc2 += w * residuals[i, 2]
    den = wsum + 0.05
    out[0] = acc0 / den
    out[1] = acc1 / den
    out[2] = acc2 / den
    return True


@numba.njit(**_JIT)
def memory_term(d, low, cell, counts, starts, order, actions, residuals, scale, radius, k):
    """``(out (N, 3), ambiguous (N,) bool)``: the memory term at commands ``d`` ``(N, n)`` mm as
    the k-d tree gives it, except the rows marked ambiguous (left zero, for the tree to fill in).
    Cell ``c`` (its id, mixed radix over ``counts``) holds the rows ``order[starts[c]:starts[c + 1]]``."""
    N, n = d.shape
    out = np.zeros((N, 3))
    ambiguous = np.zeros(N, dtype=np.bool_)
    best_d = np.empty(k + 1)
    best_i = np.empty(k + 1, dtype=np.int64)
    base = np.empty(n, dtype=np.int64)
    offset = np.empty(n, dtype=np.int64)
    for row in range(N):
        if not _lookup(d[row], low, cell, counts, starts, order, actions, residuals, scale, radius * radius, k, best_d, best_i, base, offset, out[row]):
            ambiguous[row] = True
    return out, ambiguous


@numba.njit(**_JIT_SUMS)
def _tanh_into(z, out, bits):
    """``out = tanh(z)`` to 2e-16 absolute (``sign(z) (1 - t) / (1 + t)``, ``t = exp(-2|z|)``
    from a degree-13 polynomial), in loops the compiler vectorises; ``bits`` ``int64`` scratch."""
    n = z.size
    for i in range(n):
        a = min(2.0 * abs(z[i]), 40.0)
        kk = math.floor(a * _INV_LN2 + 0.5)
        r = (kk * _LN2_HI - a) + kk * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        out[i] = p
        bits[i] = (1023 - np.int64(kk)) << 52  # 2**-kk
    two = bits.view(np.float64)
    for i in range(n):
        t = out[i] * two[i]
        out[i] = math.copysign((1.0 - t) / (1.0 + t), z[i])


@numba.njit(**_JIT)
def descend(x0, targets, net, mem, steps_max, tol, limit, damping, first, inv):
    """The refinement of one start per row (:func:`tendonlab.kinematics.solver.solve` with
    ``project=to_canonical``, the canonical step and ``tries=2``, for three cables and a forward
    network of one tanh layer): starts ``x0`` ``(M, 3)`` mm, targets ``(M, 3)`` mm.

    ``net``: ``(cin, W1 transposed (3, H), b1, W2 (3, H), b2, K (H, 9), jscale (3,), mean, std)``; ``mem``:
    ``(on, low, cell, counts, starts, order, actions, residuals, scale, bound, k)``; ``first``
    ``(M, 3)``: the memory term at each start, or ``(0, 3)``: look them up. Returns ``x``, the
    residual ``r`` ``(M, 3)``, its norm ``(M,)``, the steps kept ``(M,)`` and ``ambiguous``
    ``(M,)`` (a memory lookup the tree must decide: that row's result is not valid).

    ``inv``: ``(on, flat, shapes (L, 2), mean, std)``, the inverse network (tanh layers, weights
    ``flat``, layer ``l`` an ``(out, in)`` matrix then its bias): with ``on``, the starts are its
    commands for the targets (``x0`` unused) and are returned as the sixth value.
    """
    cin, W1, b1, W2, b2, K, jscale, mean, std = net
    on, low, cell, counts, starts, order, actions, residuals, scale, bound, k = mem
    M = x0.shape[0]
    H = W1.shape[1]
    X = np.empty((M, 3))
    R = np.empty((M, 3))
    E = np.empty(M)
    S = np.zeros(M, dtype=np.int64)
    A = np.zeros(M, dtype=np.bool_)
    z = np.empty(H)
    h = np.empty(H)
    ht = np.empty(H)
    bits = np.empty(H, dtype=np.int64)
    best_d = np.empty(k + 1)
    best_i = np.empty(k + 1, dtype=np.int64)
    base = np.empty(3, dtype=np.int64)
    offset = np.empty(3, dtype=np.int64)
    term = np.empty(3)
    x = np.empty(3)
    r = np.empty(3)
    J = np.empty(9)
    trial = np.empty(3)
    rt = np.empty(3)
    full = np.empty(3)
    step = np.empty(3)
    inv_on, inv_flat, inv_shapes, inv_mean, inv_std = inv
    D = np.empty((M, 3))
    width = 3
    for layer in range(inv_shapes.shape[0]):
        width = max(width, inv_shapes[layer, 0])
    u = np.empty(width)
    v = np.empty(width)
    ubits = np.empty(width, dtype=np.int64)
    for row in range(M):
        p = targets[row]
        if inv_on:
            _inverse_row(p, inv_flat, inv_shapes, inv_mean, inv_std, limit, u, v, ubits, D[row])
        else:
            for j in range(3):
                D[row, j] = x0[row, j]
        # project the start
        lo = min(D[row, 0], min(D[row, 1], D[row, 2]))
        for j in range(3):
            x[j] = D[row, j] - lo
        use_first = first.shape[0] > 0
        given = first[row] if use_first else term
        ok, err = _evaluate(x, p, cin, W1, b1, W2, b2, mean, std, on, low, cell, counts, starts, order, actions,
                            residuals, scale, bound, k, best_d, best_i, base, offset, term, z, h, bits, r, given, use_first)
        if not ok:
            A[row] = True
            continue
        steps = 0
        live = err > tol
        for _ in range(steps_max):
            if not live:
                break
            _jacobian(h, K, jscale, J)  # at the current point, from its hidden values
            _canonical_step(x, J, r, limit, damping, full, step)
            for attempt in range(2):  # the full step, then the half step
                if attempt == 0:
                    for j in range(3):
                        trial[j] = full[j]
                else:
                    for j in range(3):
                        trial[j] = x[j] + 0.5 * (full[j] - x[j])
                lo = min(trial[0], min(trial[1], trial[2]))
                for j in range(3):
                    trial[j] = trial[j] - lo
                ok, et = _evaluate(trial, p, cin, W1, b1, W2, b2, mean, std, on, low, cell, counts, starts, order,
                                   actions, residuals, scale, bound, k, best_d, best_i, base, offset, term, z, ht, bits, rt,
                                   given, False)
                if not ok:
                    break
                if et < err:
                    break
            if not ok:
                A[row] = True
                break
            if not et < err:  # no trial kept: a minimum to working precision
                live = False
                break
            for j in range(3):
                x[j] = trial[j]
                r[j] = rt[j]
            h, ht = ht, h
            err = et
            steps += 1
            live = err > tol
        for j in range(3):
            X[row, j] = x[j]
            R[row, j] = r[j]
        E[row] = err
        S[row] = steps
    return X, R, E, S, A, D


@numba.njit(**_JIT)
def _inverse_row(p, flat, shapes, mean, std, rail, u, v, bits, out):
    """The inverse network's commands ``out`` ``(3,)`` mm for one target ``p`` (as
    ``SupervisedModel.inverse_raw``: tanh layers, ``d = rail * (s - min s)``, ``s`` the outputs'
    sigmoid); ``u``, ``v``, ``bits`` scratch of the widest layer."""
    n_in = 3
    for j in range(3):
        u[j] = (p[j] - mean[j]) / std[j]
    at = 0
    L = shapes.shape[0]
    for layer in range(L):
        n_out = shapes[layer, 0]
        W = flat[at : at + n_out * n_in].reshape((n_out, n_in))
        b = flat[at + n_out * n_in : at + n_out * n_in + n_out]
        at += n_out * n_in + n_out
        for i in range(n_out):
            acc = 0.0
            for j in range(n_in):
                acc += W[i, j] * u[j]
            v[i] = acc + b[i]
        if layer < L - 1:
            _tanh_into(v[:n_out], u[:n_out], bits[:n_out])
        else:
            for i in range(n_out):
                u[i] = v[i]
        n_in = n_out
    smin = np.inf
    for j in range(3):
        u[j] = 1.0 / (1.0 + math.exp(-u[j]))
        smin = min(smin, u[j])
    for j in range(3):
        out[j] = rail * (u[j] - smin)


@numba.njit(**_JIT)
def _evaluate(x, p, cin, W1T, b1, W2, b2, mean, std, on, low, cell, counts, starts, order, actions, residuals, scale,
              bound, k, best_d, best_i, base, offset, term, z, h, bits, r, given, use_given):
    """Residual ``r`` (tip minus target ``p``, mm) at ``x``, the hidden layer's values in ``h``;
    returns ``(ok, |r|)`` (ok False: the memory lookup is the tree's to decide)."""
    if on:
        if use_given:
            for j in range(3):
                term[j] = given[j]
        elif not _lookup(x, low, cell, counts, starts, order, actions, residuals, scale, bound, k, best_d, best_i, base, offset, term):
            return False, 0.0
    else:
        for j in range(3):
            term[j] = 0.0
    u0 = x[0] * cin - 1.0
    u1 = x[1] * cin - 1.0
    u2 = x[2] * cin - 1.0
    H = W1T.shape[1]
    for i in range(H):
        z[i] = ((u0 * W1T[0, i] + u1 * W1T[1, i]) + u2 * W1T[2, i]) + b1[i]
    _tanh_into(z, h, bits)
    y0 = 0.0
    y1 = 0.0
    y2 = 0.0
    for i in range(H):
        t = h[i]
        y0 += t * W2[0, i]
        y1 += t * W2[1, i]
        y2 += t * W2[2, i]
    r[0] = (((y0 + b2[0]) * std[0] + mean[0]) + term[0]) - p[0]
    r[1] = (((y1 + b2[1]) * std[1] + mean[1]) + term[1]) - p[1]
    r[2] = (((y2 + b2[2]) * std[2] + mean[2]) + term[2]) - p[2]
    return True, math.sqrt((r[0] * r[0] + r[1] * r[1]) + r[2] * r[2])


@numba.njit(**_JIT)
def _jacobian(h, K, jscale, J):
    """The forward network's Jacobian ``J`` (9,) (mm/mm, row-major 3 x 3) from its hidden values
    ``h``: ``(1 - h^2) @ K`` scaled per tip coordinate, as ``NumpyMLP`` and the model compute it."""
    j0 = j1 = j2 = j3 = j4 = j5 = j6 = j7 = j8 = 0.0
    for i in range(h.size):
        t = h[i]
        g = 1.0 - t * t
        j0 += g * K[i, 0]
        j1 += g * K[i, 1]
        j2 += g * K[i, 2]
        j3 += g * K[i, 3]
        j4 += g * K[i, 4]
        j5 += g * K[i, 5]
        j6 += g * K[i, 6]
        j7 += g * K[i, 7]
        j8 += g * K[i, 8]
    J[0] = j0 * jscale[0]
    J[1] = j1 * jscale[0]
    J[2] = j2 * jscale[0]
    J[3] = j3 * jscale[1]
    J[4] = j4 * jscale[1]
    J[5] = j5 * jscale[1]
    J[6] = j6 * jscale[2]
    J[7] = j7 * jscale[2]
    J[8] = j8 * jscale[2]


@numba.njit(**_JIT)
def _canonical_step(d, J, r, limit, damping, out, step):
    """:func:`tendonlab.kinematics.canonical.canonical_step` of one row of three cables (error
    ``-r``), kept on the rails by halving the step (30 tries), into ``out``."""
    low = 0  # the first smallest cable stays
    if d[1] < d[low]:
        low = 1
    if d[2] < d[low]:
        low = 2
    f0 = 1 if low == 0 else 0
    f1 = 1 if low == 2 else 2
    a = (J[f0] * J[f0] + J[3 + f0] * J[3 + f0]) + J[6 + f0] * J[6 + f0]
    b = (J[f0] * J[f1] + J[3 + f0] * J[3 + f1]) + J[6 + f0] * J[6 + f1]
    c = (J[f1] * J[f1] + J[3 + f1] * J[3 + f1]) + J[6 + f1] * J[6 + f1]
    g0 = (J[f0] * -r[0] + J[3 + f0] * -r[1]) + J[6 + f0] * -r[2]
    g1 = (J[f1] * -r[0] + J[3 + f1] * -r[1]) + J[6 + f1] * -r[2]
    lam = damping * (a + c) / 2.0 + 1e-12
    a = a + lam
    c = c + lam
    det = a * c - b * b
    step[low] = 0.0
    step[f0] = (c * g0 - b * g1) / det
    step[f1] = (a * g1 - b * g0) / det
    alpha = 1.0
    for _ in range(30):
        for j in range(3):
            out[j] = d[j] + alpha * step[j]
        lo = min(out[0], min(out[1], out[2]))
        top = -np.inf
        for j in range(3):
            out[j] = out[j] - lo
            top = max(top, out[j])
        if top <= limit:
            return
        alpha *= 0.5
    for j in range(3):
        out[j] = d[j]
