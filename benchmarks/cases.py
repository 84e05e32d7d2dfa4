"""Benchmark cases, written twice: as frictionjax systems and as plain Python.

The plain-Python right-hand sides are an independent transcription of the
equations in docs/systems.md (Table 26.1 and 26.2 values). The SciPy peers and
the Radau reference integrate them, so the reference shares no code with
frictionjax.
"""

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

G = 9.81
FC = 0.1 * 1.0 * G  # Coulomb level, N
CACHE_DIR = Path(__file__).resolve().parent.parent / "results" / "benchmark_cache"


@dataclass(frozen=True)
class Case:
    """One run: `system` 'linkage' or 'drag', `model` 'lugre', 'coulomb' or 'dahl'."""

    system: str = "linkage"
    model: str = "lugre"
    release_time: float = 0.1
    zeta: float = 0.5
    duration: float = 8.0
    sigma0: float = 1e5  # LuGre bristle stiffness, N/m; sigma1 = 2 zeta sqrt(sigma0 m)

    @property
    def label(self) -> str:
        if self.system == "drag":
            return f"drag-{self.model}"
        extra = f" zeta={self.zeta:g}" if self.model == "lugre" else ""
        if self.model == "lugre" and self.sigma0 != 1e5:
            extra += f" sigma0={self.sigma0:g}"
        return f"{self.model} tr={self.release_time:g}{extra}"


def chapter_cases() -> list[Case]:
    """The 140-run chapter sweep (docs/metrics.md)."""
    trs = np.linspace(0.1, 2.0, 20)
    cases = [
        Case("linkage", "lugre", float(tr), float(zeta))
        for zeta in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7)
        for tr in trs
    ]
    cases += [Case("linkage", "coulomb", float(tr), 0.0) for tr in trs]
    return cases


# ---------------------------------------------------------------- plain Python
def linkage_params(case: Case) -> dict:
    k, x0, l1, l2 = 6600.0, -0.04, 0.25, 0.06
    return dict(
        m=1.0,
        inertia=0.01234,
        l1=l1,
        l2=l2,
        k=k,
        x0=x0,
        F0=k * abs(x0) * l2 / l1,
        tr=case.release_time,
        sigma0=case.sigma0,
        sigma1=2.0 * case.zeta * math.sqrt(case.sigma0 * 1.0),
        sigma2=0.04,
        Fc=FC,
        Fs=1.5 * FC,
        Vs=0.01,
        n=5000.0,
    )


def lugre_force(v, z, p):
    """LuGre friction force (N) and dz/dt (m/s) with parameters `p`
    (sigma0, sigma1, sigma2, Fc, Fs, Vs)."""
    g = p["Fc"] + (p["Fs"] - p["Fc"]) * math.exp(-((v / p["Vs"]) ** 2))
    dz = v - p["sigma0"] * abs(v) * z / g
    return p["sigma0"] * z + p["sigma1"] * dz + p["sigma2"] * v, dz


def linkage_rhs(p: dict, model: str):
    """`f(t, y) -> list` of the linkage (docs/systems.md, corrected signs) with
    parameters `p` (the keys of `linkage_params`); `model` 'lugre' (y = x, v,
    z) or 'coulomb' (sigmoid, y = x, v)."""
    m, inertia, l1, l2, k = p["m"], p["inertia"], p["l1"], p["l2"], p["k"]
    F0, tr = p["F0"], p["tr"]

    def accel(t, x, v, ff):
        c = math.sqrt(l2 * l2 - x * x)
        force = F0 * max(0.0, 1.0 - t / tr)
        rhs = -force * l1 * c / l2 - ff * c - k * x * c - inertia * x * v * v / c**3
        return rhs / (inertia / c + m * c)

    if model == "lugre":

        def lugre(t, y):
            x, v, z = y
            ff, dz = lugre_force(v, z, p)
            return [v, accel(t, x, v, ff), dz]

        return lugre

    def coulomb(t, y):
        x, v = y
        return [v, accel(t, x, v, p["Fc"] * math.tanh(0.5 * p["n"] * v))]

    return coulomb


def drag_lugre_rhs(p: dict):
    """`f(t, y) -> list` of the drag system (docs/systems.md) with LuGre
    friction; `p` has m, k, u and the LuGre parameters."""

    def rhs(t, y):
        x, v, z = y
        ff, dz = lugre_force(v, z, p)
        return [v, (p["k"] * (p["u"] * t - x) - ff) / p["m"], dz]

    return rhs


def python_rhs(case: Case):
    """`f(t, y) -> list` for the case, plain floats (for SciPy loops)."""
    if case.system == "drag":
        m, k, u, sigma0, fc = 1.0, 5.0, 0.1, 1e5, FC

        def drag_dahl(t, y):
            x, v, z = y
            dz = v - abs(v) * sigma0 * z / fc
            return [v, (k * (u * t - x) - sigma0 * z) / m, dz]

        return drag_dahl
    return linkage_rhs(linkage_params(case), case.model)


def initial_state(case: Case) -> list[float]:
    if case.system == "drag":
        return [0.0, 0.0, 0.0]
    return [-0.04, 0.0, 0.0] if case.model == "lugre" else [-0.04, 0.0]


def state_scale(case: Case) -> np.ndarray:
    """Per-state scale (m, m/s, m), as frictionjax's `state_scale`."""
    pos = 0.1 if case.system == "drag" else 0.04
    if case.model == "coulomb":
        return np.array([pos, pos])
    zscale = FC / 1e5 if case.model == "dahl" else 1.5 * FC / case.sigma0
    return np.array([pos, pos, zscale])


def atol_per_state(case: Case, atol: float) -> np.ndarray:
    """`atol` on position (m), scaled per state as `SolverConfig` does."""
    s = state_scale(case)
    return atol * s / s[0]


def segments(case: Case) -> list[tuple[float, float]]:
    """Integration pieces split at the input's kink (the end of the ramp)."""
    if case.system == "linkage" and case.release_time < case.duration:
        return [(0.0, case.release_time), (case.release_time, case.duration)]
    return [(0.0, case.duration)]


def sample_times(case: Case, dt: float = 1e-3) -> np.ndarray:
    return np.linspace(0.0, case.duration, int(round(case.duration / dt)) + 1)


def solve_scipy(case: Case, method: str, rtol: float, atol: float, dt: float = 1e-3):
    """SciPy `solve_ivp` over the pieces; returns (ys on the grid, nsteps, nfev).

    `nsteps` counts accepted steps (SciPy does not report rejected ones).
    """
    from scipy.integrate import solve_ivp

    f = python_rhs(case)
    ts = sample_times(case, dt)
    y = np.asarray(initial_state(case), dtype=float)
    out = np.empty((ts.size, y.size))
    nsteps = nfev = 0
    a = atol_per_state(case, atol)
    for lo, hi in segments(case):
        mask = (ts >= lo) & (ts <= hi)
        sol = solve_ivp(
            f, (lo, hi), y, method=method, rtol=rtol, atol=a, dense_output=True
        )
        if not sol.success:
            raise RuntimeError(f"{method} failed on {case.label}: {sol.message}")
        # solve_ivp samples t_eval from the same dense output; this way the
        # accepted steps can be counted as well
        out[mask] = sol.sol(ts[mask]).T
        y = sol.y[:, -1]
        nsteps += len(sol.t) - 1
        nfev += sol.nfev
    return out, nsteps, nfev


def reference(case: Case, dt: float = 1e-3) -> np.ndarray:
    """SciPy Radau at rtol 1e-10 (atol 1e-12 m, scaled per state), cached."""
    fields = asdict(case)
    if fields["sigma0"] == 1e5:
        del fields["sigma0"]  # the chapter's value: keys of older caches still hold
    key = hashlib.sha1(json.dumps(fields | {"dt": dt}).encode()).hexdigest()[:16]
    path = CACHE_DIR / f"radau_{key}.npy"
    if path.exists():
        return np.load(path)
    ys, _, _ = solve_scipy(case, "Radau", 1e-10, 1e-12, dt)
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npy")
    np.save(tmp, ys)
    tmp.replace(path)
    return ys


# ---------------------------------------------------------------- frictionjax
def build_system(case: Case, as_arrays: bool = True):
    """The frictionjax system for `case` (parameters as jnp arrays: no recompiles)."""
    import jax.numpy as jnp

    import frictionjax as fj

    arr = (lambda v: jnp.asarray(v, dtype=float)) if as_arrays else float
    if case.system == "drag":
        return fj.DragSystem(friction=fj.Dahl())
    if case.model == "lugre":
        friction = fj.LuGre(sigma1=arr(2.0 * case.zeta * math.sqrt(1e5)))
    else:
        friction = fj.CoulombSigmoid()
    return fj.Linkage(
        friction=friction, forcing=fj.LinearRelease(release_time=arr(case.release_time))
    )
