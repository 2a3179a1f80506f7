"""Step 3's update as one compiled pass (numba): the twin critics' TD step, and every
``policy_delay`` updates the actor's step and the Polyak averaging of the target networks, done in
place on the learner's flat parameter tensors and on its Adam state.

Why: torch's update of these small networks (``Learner._torch_update``) is ~250 operations of
~20 µs of dispatch each, ~5.5 ms on machine A, for ~13 MFLOP of arithmetic. Here the matrix
products are BLAS's ``sgemm`` (numba's ``np.dot``, scipy's OpenBLAS, held to ``cfg.threads``
threads by ``blas_threads``) and the rest are loops, ~0.5-0.7 ms in all.

What: the same losses, the same Adam (torch's formula, no weight decay, no AMSGrad) and the same
gradient-norm clipping as the torch path, which stays the readable reference (torch's autograd and
Adam over the learner's formulas), the path on a GPU, and the default when ``CUAS_KERNELS=0`` asks
for every kernel's readable form (``compiled_by_default``, the default of
``TrainConfig.compiled_update``). The gradients are derived by hand, layer by layer:

- an ``mlp``'s layer ``a' = relu(a W^T + b)``: ``dW = dz^T a``, ``db = sum_rows dz``,
  ``da = dz W``, and ``dz = da' * (a' > 0)`` (torch's ReLU gradient: zero where the output is 0);
- the actor's head ``g = [sigmoid(z_0), z_12 / max(|z_12|, 1e-6)]``:
  ``dz_0 = dg_0 s (1 - s)``, ``dz_12 = (dg_12 - g_12 (g_12 . dg_12)) / |z_12|`` (``dg_12 / 1e-6``
  below the clamp);
- the critic loss ``mean (Q_i - y)^2 + lambda_Q mean Q_i^2`` for i = 1, 2 with y held:
  ``dQ_i = 2 (Q_i - y + lambda_Q Q_i) / n``;
- the actor loss ``beta (-mean Q_1(x, g) / D) + (1 - beta) bc + lambda_g mean |z|^2`` with the
  denominator ``D = mean |Q_1(x, g)| + 1e-6`` held (torch's ``detach``), Q_1's gradient with
  respect to its input g, and ``bc = sum_i keep_i |g_i - u_i|^2 / max(sum keep, 1)``.

Not torch's bits: the sums run in another order (BLAS's blocking, float32 row sums), so the
numbers agree to float32 rounding, not exactly; ``tests/policies/test_update_kernel.py`` holds the
gradients to torch's autograd and many updates to torch's update. Like every kernel here it calls
no kernel of another file (numba's disk cache is keyed per file).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from policies.drone import ACT_DIM
from sim_vehicles import compiled

_jit = njit(cache=True, error_model="numpy")


@_jit
def _layer_offsets(sizes, off):
    """Offset in the flat parameters of each layer's weight (its bias follows it)."""
    n = sizes.shape[0] - 1
    offs = np.empty(n, dtype=np.int64)
    at = off
    for l in range(n):
        offs[l] = at
        at += sizes[l] * sizes[l + 1] + sizes[l + 1]
    return offs


@_jit
def _forward(flat, off, sizes, acts):
    """``acts[l + 1] = relu(acts[l] W_l^T + b_l)`` for an ``mlp`` whose parameters start at
    ``flat[off]`` (the last layer without the ReLU); ``acts[0]`` holds the input."""
    n = sizes.shape[0] - 1
    offs = _layer_offsets(sizes, off)
    for l in range(n):
        n_in, n_out = sizes[l], sizes[l + 1]
        at = offs[l]
        w = flat[at : at + n_out * n_in].reshape((n_out, n_in))
        b = flat[at + n_out * n_in : at + n_out * n_in + n_out]
        z = acts[l + 1]
        np.dot(acts[l], w.T, z)
        relu = l < n - 1
        for i in range(z.shape[0]):
            for j in range(n_out):
                v = z[i, j] + b[j]
                if relu and v < 0.0:
                    v = np.float32(0.0)
                z[i, j] = v


@_jit
def _backward(flat, grad, off, sizes, acts, dz, want_w, want_x):
    """Back through the ``mlp`` of ``_forward`` from ``dz`` = dL/d(output): writes dL/dW and dL/db
    into ``grad`` at the same offsets when ``want_w``; returns dL/d(input) when ``want_x``."""
    n = sizes.shape[0] - 1
    offs = _layer_offsets(sizes, off)
    rows = dz.shape[0]
    for l in range(n - 1, -1, -1):
        n_in, n_out = sizes[l], sizes[l + 1]
        at = offs[l]
        if want_w:
            np.dot(dz.T, acts[l], grad[at : at + n_out * n_in].reshape((n_out, n_in)))
            gb = grad[at + n_out * n_in : at + n_out * n_in + n_out]
            gb[:] = 0.0
            for i in range(rows):
                for j in range(n_out):
                    gb[j] += dz[i, j]
        if l == 0 and not want_x:
            break
        w = flat[at : at + n_out * n_in].reshape((n_out, n_in))
        da = np.empty((rows, n_in), dtype=np.float32)
        np.dot(dz, w, da)
        if l > 0:
            a = acts[l]
            for i in range(rows):
                for j in range(n_in):
                    if not a[i, j] > 0.0:
                        da[i, j] = 0.0
        dz = da
    return dz


@_jit
def _acts(rows, sizes):
    out = [np.empty((rows, sizes[0]), dtype=np.float32)]
    for l in range(1, sizes.shape[0]):
        out.append(np.empty((rows, sizes[l]), dtype=np.float32))
    return out


@_jit
def _head(z, g):
    """The actor's action rows from its output rows (``drone.Actor.forward_raw``)."""
    for i in range(z.shape[0]):
        g[i, 0] = 1.0 / (1.0 + math.exp(-z[i, 0]))
        nrm = math.sqrt(z[i, 1] * z[i, 1] + z[i, 2] * z[i, 2])
        d = max(nrm, 1e-6)
        g[i, 1] = z[i, 1] / d
        g[i, 2] = z[i, 2] / d


@_jit
def _adam(param, grad, m, v, step, lr, beta1, beta2, eps, clip):
    """Clip ``grad`` to norm ``clip`` (0: no clipping), then one Adam step of ``param`` (torch's
    formula; ``step`` counts this one)."""
    if clip > 0.0:
        s = 0.0
        for k in range(grad.shape[0]):
            s += float(grad[k]) * float(grad[k])
        f = min(clip / (math.sqrt(s) + 1e-6), 1.0)
        if f < 1.0:
            f32 = np.float32(f)
            for k in range(grad.shape[0]):
                grad[k] *= f32
    bc1 = 1.0 - beta1**step
    bc2_sqrt = math.sqrt(1.0 - beta2**step)
    step_size = np.float32(lr / bc1)
    b2s = np.float32(bc2_sqrt)
    one_b1, b2, one_b2, e = np.float32(1.0 - beta1), np.float32(beta2), np.float32(1.0 - beta2), np.float32(eps)
    for k in range(param.shape[0]):
        g = grad[k]
        mk = m[k] + one_b1 * (g - m[k])
        vk = v[k] * b2 + one_b2 * (g * g)
        m[k] = mk
        v[k] = vk
        param[k] -= step_size * (mk / (math.sqrt(vk) / b2s + e))


@_jit
def update(
    x,
    u,
    x2,
    rew,
    rew_h,
    done,
    human,
    online,
    target,
    grad_c,
    grad_a,
    m_c,
    v_c,
    m_a,
    v_a,
    step_c,
    step_a,
    a_sizes,
    c_sizes,
    gamma,
    lambda_q,
    beta,
    lambda_g,
    q_filter,
    do_actor,
    clip,
    lr_c,
    lr_a,
    beta1,
    beta2,
    eps,
    tau,
    out,
):
    """One step-3 update (the module's docstring). ``online`` and ``target`` are the flat
    parameters (actor, Q_1, Q_2 in that order), ``grad_c``/``grad_a`` the critics'/actor's
    gradients (written), ``m_*``, ``v_*`` Adam's moments and ``step_*`` its step counts including
    this update's. ``out`` gets critic loss, mean Q_1(x, u), actor loss, bc loss, rows kept."""
    rows = x.shape[0]
    n_obs = x.shape[1]
    n_actor = online.shape[0] - 2 * (grad_c.shape[0] // 2)
    n_critic = grad_c.shape[0] // 2
    off_q1, off_q2 = n_actor, n_actor + n_critic
    inv_n = np.float32(1.0 / rows)

    # -- the TD target y = r + r_H + gamma (1 - done) min_i Q_i'(x', g'(x')) --------------------
    aa = _acts(rows, a_sizes)
    aa[0][:, :] = x2
    _forward(target, 0, a_sizes, aa)
    ca = _acts(rows, c_sizes)
    cb = _acts(rows, c_sizes)
    ca[0][:, :n_obs] = x2
    _head(aa[-1], ca[0][:, n_obs:])
    cb[0][:, :] = ca[0]
    _forward(target, off_q1, c_sizes, ca)
    _forward(target, off_q2, c_sizes, cb)
    y = np.empty(rows, dtype=np.float32)
    for i in range(rows):
        q_next = min(ca[-1][i, 0], cb[-1][i, 0])
        y[i] = rew[i] + rew_h[i] + np.float32(gamma) * (np.float32(1.0) - done[i]) * q_next

    # -- the critics' step ---------------------------------------------------------------------
    ca[0][:, :n_obs] = x
    ca[0][:, n_obs:] = u
    cb[0][:, :] = ca[0]
    _forward(online, off_q1, c_sizes, ca)
    _forward(online, off_q2, c_sizes, cb)
    d1 = np.empty((rows, 1), dtype=np.float32)
    d2 = np.empty((rows, 1), dtype=np.float32)
    se1 = se2 = sq1 = sq2 = qsum = 0.0
    lq = np.float32(lambda_q)
    for i in range(rows):
        q1, q2 = ca[-1][i, 0], cb[-1][i, 0]
        e1, e2 = q1 - y[i], q2 - y[i]
        se1 += e1 * e1
        se2 += e2 * e2
        sq1 += q1 * q1
        sq2 += q2 * q2
        qsum += q1
        d1[i, 0] = np.float32(2.0) * (e1 + lq * q1) * inv_n
        d2[i, 0] = np.float32(2.0) * (e2 + lq * q2) * inv_n
    out[0] = (se1 + se2) / rows + lambda_q * (sq1 + sq2) / rows
    out[1] = qsum / rows
    g1 = grad_c[:n_critic]
    g2 = grad_c[n_critic:]
    _backward(online[off_q1:off_q2], g1, 0, c_sizes, ca, d1, True, False)
    _backward(online[off_q2:], g2, 0, c_sizes, cb, d2, True, False)
    _adam(online[n_actor:], grad_c, m_c, v_c, step_c, lr_c, beta1, beta2, eps, clip)
    if not do_actor:
        return

    # -- the actor's step (against the updated Q_1), then the target networks ------------------
    aa[0][:, :] = x
    _forward(online, 0, a_sizes, aa)
    z = aa[-1]
    ca[0][:, :n_obs] = x
    _head(z, ca[0][:, n_obs:])
    g = ca[0][:, n_obs:].copy()
    _forward(online, off_q1, c_sizes, ca)
    keep = human.copy()
    if q_filter:
        cb[0][:, :n_obs] = x
        cb[0][:, n_obs:] = u
        _forward(online, off_q1, c_sizes, cb)
        for i in range(rows):
            if not cb[-1][i, 0] > ca[-1][i, 0]:
                keep[i] = 0.0
    qg_sum = qg_abs = 0.0
    for i in range(rows):
        qg_sum += ca[-1][i, 0]
        qg_abs += abs(ca[-1][i, 0])
    den = qg_abs / rows + 1e-6
    n_keep = 0.0
    bc = 0.0
    zz = 0.0
    for i in range(rows):
        n_keep += keep[i]
        for j in range(3):
            e = g[i, j] - u[i, j]
            bc += keep[i] * (e * e)
            zz += z[i, j] * z[i, j]
    bc_den = max(n_keep, 1.0)
    out[2] = beta * (-(qg_sum / rows) / den) + (1.0 - beta) * (bc / bc_den) + lambda_g * zz / rows
    out[3] = bc / bc_den
    out[4] = n_keep
    dq = np.full((rows, 1), np.float32(-beta / (rows * den)), dtype=np.float32)
    dxg = _backward(online[off_q1:off_q2], g1, 0, c_sizes, ca, dq, False, True)
    dz = np.empty((rows, 3), dtype=np.float32)
    w_bc = np.float32(2.0 * (1.0 - beta) / bc_den)
    w_z = np.float32(2.0 * lambda_g / rows)
    for i in range(rows):
        dg0 = dxg[i, n_obs] + w_bc * keep[i] * (g[i, 0] - u[i, 0])
        dg1 = dxg[i, n_obs + 1] + w_bc * keep[i] * (g[i, 1] - u[i, 1])
        dg2 = dxg[i, n_obs + 2] + w_bc * keep[i] * (g[i, 2] - u[i, 2])
        s = g[i, 0]
        dz[i, 0] = dg0 * s * (np.float32(1.0) - s) + w_z * z[i, 0]
        nrm = math.sqrt(z[i, 1] * z[i, 1] + z[i, 2] * z[i, 2])
        if nrm > 1e-6:
            dot = g[i, 1] * dg1 + g[i, 2] * dg2
            dz[i, 1] = (dg1 - g[i, 1] * dot) / nrm + w_z * z[i, 1]
            dz[i, 2] = (dg2 - g[i, 2] * dot) / nrm + w_z * z[i, 2]
        else:
            dz[i, 1] = dg1 / np.float32(1e-6) + w_z * z[i, 1]
            dz[i, 2] = dg2 / np.float32(1e-6) + w_z * z[i, 2]
    _backward(online, grad_a, 0, a_sizes, aa, dz, True, False)
    _adam(online[:n_actor], grad_a, m_a, v_a, step_a, lr_a, beta1, beta2, eps, clip)
    keep_t = np.float32(1.0 - tau)
    t32 = np.float32(tau)
    for k in range(target.shape[0]):
        target[k] = target[k] * keep_t + t32 * online[k]


def compiled_by_default() -> bool:
    """The default of ``TrainConfig.compiled_update``: this pass, unless ``CUAS_KERNELS=0`` asks
    for every kernel's readable reference (``sim_vehicles.compiled``), which for the update is
    torch's autograd and Adam (``Learner._torch_update``)."""
    return compiled.enabled()


def blas_threads(n: int):
    """Hold the BLAS libraries to ``n`` threads (a context manager; numba's ``np.dot`` calls
    scipy's OpenBLAS, which would use every core for these products, slower than one here)."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=n, user_api="blas")


def compile_all() -> None:
    """Compile (or load from the cache) ``update`` for the learner's array types."""

    rng = np.random.default_rng(0)
    a_sizes = np.array([5, 4, 3], dtype=np.int64)
    c_sizes = np.array([5 + ACT_DIM, 4, 1], dtype=np.int64)
    n_a = 5 * 4 + 4 + 4 * 3 + 3
    n_c = 8 * 4 + 4 + 4 + 1
    online = rng.standard_normal(n_a + 2 * n_c).astype(np.float32)
    target = online.copy()
    f = np.float32
    x = rng.random((2, 5), dtype=f)
    u = rng.random((2, 3), dtype=f)
    z1 = np.zeros(2, dtype=f)
    update(
        x,
        u,
        x,
        z1,
        z1,
        z1,
        np.ones(2, dtype=f),
        online,
        target,
        np.zeros(2 * n_c, dtype=f),
        np.zeros(n_a, dtype=f),
        np.zeros(2 * n_c, dtype=f),
        np.zeros(2 * n_c, dtype=f),
        np.zeros(n_a, dtype=f),
        np.zeros(n_a, dtype=f),
        1.0,
        1.0,
        a_sizes,
        c_sizes,
        0.95,
        1e-4,
        0.5,
        1e-3,
        True,
        True,
        10.0,
        1e-3,
        1e-3,
        0.9,
        0.999,
        1e-8,
        0.01,
        np.zeros(5),
    )


if __name__ == "__main__":
    compile_all()
