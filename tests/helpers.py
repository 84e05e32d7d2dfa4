"""Shared test utilities: tree comparison, finite differences, SciPy references."""

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from scipy.integrate import solve_ivp

G = 9.81


def tree_allclose(a, b, rtol=1e-7, atol=1e-10) -> bool:
    """True where two pytrees have the same structure and close leaves."""
    leaves_a, tree_a = jtu.tree_flatten(a)
    leaves_b, tree_b = jtu.tree_flatten(b)
    if tree_a != tree_b:
        return False
    return all(
        np.allclose(np.asarray(x), np.asarray(y), rtol=rtol, atol=atol)
        for x, y in zip(leaves_a, leaves_b)
    )


def finite_difference_grad(f, x: np.ndarray, relative_step: float | None = None):
    """Central finite-difference gradient of scalar `f` at `x` (float64).

    The step is `sqrt(eps)*max(|x_i|, 1)` unless `relative_step` is given, in
    which case it is `relative_step*|x_i|`.
    """
    x = np.asarray(x, dtype=float)
    grad = np.zeros_like(x)
    for i in range(x.size):
        scale = max(abs(x[i]), 1.0) if relative_step is None else abs(x[i])
        h = (
            np.sqrt(np.finfo(float).eps) if relative_step is None else relative_step
        ) * scale
        up, down = x.copy(), x.copy()
        up[i] += h
        down[i] -= h
        grad[i] = (float(f(up)) - float(f(down))) / (2 * h)
    return grad


# --- Independent NumPy/SciPy models (written from SPEC sections 1-3) --------


def lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs):
    g = Fc + (Fs - Fc) * np.exp(-((v / Vs) ** 2))
    return v - sigma0 * abs(v) * z / g


def linkage_reference(
    release_time,
    model,
    zeta=0.5,
    duration=8.0,
    dt=1e-3,
    rtol=1e-10,
    m=1.0,
    inertia=0.01234,
    l1=0.25,
    l2=0.06,
    k=6600.0,
    x0=-0.04,
    sigma0=1e5,
    sigma2=0.04,
    mu=0.1,
    n=5000.0,
    Fs_ratio=1.5,
    Vs=0.01,
    sigma1=None,
    Fs=None,
):
    """Radau solution of the linkage (SPEC section 3, corrected signs) on a grid.

    `Fs` (N) overrides `Fs_ratio*Fc`. Returns (ts, ys) with ys of shape
    (len(ts), 3) as [x, v, z] (z = 0 for Coulomb).
    """
    Fc = mu * m * G
    if Fs is None:
        Fs = Fs_ratio * Fc
    if sigma1 is None:
        sigma1 = 2 * zeta * np.sqrt(sigma0 * m)
    F0 = k * abs(x0) * l2 / l1

    def force_in(t):
        return F0 * max(0.0, 1.0 - t / release_time)

    def rhs(t, y):
        x, v, z = y
        if model == "lugre":
            dz = lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs)
            Ff = sigma0 * z + sigma1 * dz + sigma2 * v
        else:
            dz = 0.0
            Ff = Fc * np.tanh(0.5 * n * v)
        c = np.sqrt(l2 * l2 - x * x)
        dv = (
            -force_in(t) * l1 * c / l2 - Ff * c - k * x * c - inertia * x * v * v / c**3
        ) / (inertia / c + m * c)
        return [v, dv, dz]

    return _radau_in_pieces(rhs, [x0, 0.0, 0.0], duration, dt, rtol, [release_time])


def drag_reference(
    model,
    duration=20.0,
    dt=1e-3,
    rtol=1e-10,
    m=1.0,
    k=5.0,
    u=0.1,
    sigma0=1e5,
    mu=0.1,
    n=5000.0,
    sigma1=None,
    sigma2=0.04,
    Fs=None,
    Vs=0.01,
):
    """Radau solution of the drag system (SPEC section 2) on a grid; `model`
    'dahl', 'coulomb' (sigmoid) or 'lugre' (sigma1 default
    `sqrt(sigma0*m)`, i.e. zeta 0.5; Fs default 1.5 Fc)."""
    Fc = mu * m * G
    if sigma1 is None:
        sigma1 = np.sqrt(sigma0 * m)
    if Fs is None:
        Fs = 1.5 * Fc

    def rhs(t, y):
        x, v, z = y
        if model == "dahl":
            dz = v - abs(v) * sigma0 * z / Fc
            Ff = sigma0 * z
        elif model == "lugre":
            dz = lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs)
            Ff = sigma0 * z + sigma1 * dz + sigma2 * v
        else:
            dz = 0.0
            Ff = Fc * np.tanh(0.5 * n * v)
        return [v, (k * (u * t - x) - Ff) / m, dz]

    return _radau_in_pieces(rhs, [0.0, 0.0, 0.0], duration, dt, rtol, [])


def _radau_in_pieces(rhs, y0, duration, dt, rtol, kinks):
    n = int(round(duration / dt)) + 1
    ts = np.linspace(0.0, duration, n)
    edges = [0.0] + [t for t in kinks if 0 < t < duration] + [duration]
    ys = np.empty((n, 3))
    y = np.asarray(y0, dtype=float)
    atol = np.array([1e-13, 1e-13, 1e-17])
    for a, b in zip(edges[:-1], edges[1:]):
        mask = (ts >= a) & (ts <= b)
        sol = solve_ivp(
            rhs,
            (a, b),
            y,
            method="Radau",
            rtol=rtol,
            atol=atol,
            t_eval=ts[mask],
            dense_output=False,
        )
        assert sol.success, sol.message
        ys[mask] = sol.y.T
        y = sol.y[:, -1] if sol.t[-1] == b else _final(rhs, a, b, y, rtol, atol)
    return ts, ys


def _final(rhs, a, b, y, rtol, atol):
    sol = solve_ivp(rhs, (a, b), y, method="Radau", rtol=rtol, atol=atol)
    return sol.y[:, -1]


def as_jnp(x):
    return jnp.asarray(x, dtype=float)


def jit_value_and_grad(f):
    return jax.jit(jax.value_and_grad(f))


def cached(name: str, compute):
    """Compute `(ts, ys)` once per checkout and keep it under `.pytest_cache/`.

    The references are slow (Radau at rtol 1e-10 on a stiff LuGre run takes
    tens of seconds) and independent of the project's code, so reusing them
    across test modules and runs is safe.
    """
    from pathlib import Path

    folder = Path(__file__).resolve().parent.parent / ".pytest_cache" / "references"
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}.npz"
    if path.exists():
        data = np.load(path)
        return data["ts"], data["ys"]
    ts, ys = compute()
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, ts=ts, ys=ys)
    tmp.replace(path)
    return ts, ys
