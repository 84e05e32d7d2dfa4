"""Shared test utilities: finite differences and SciPy references.

The references are written from docs/friction.md, docs/systems.md and
classical mechanics, not from the project's code: the linkage is integrated
in its lever angle, with the equation of motion derived by hand from its Lagrangian
(`linkage_angular_acceleration`; `tests/test_simulate.py` checks that
derivation against the Lagrangian by finite differences).
"""

import ast
import functools
import hashlib
import inspect
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np
from scipy.integrate import solve_ivp

from frictionjax import AbstractFriction

G = 9.81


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


# --- Friction and forcing (docs/friction.md, docs/systems.md) ---------------


def stribeck_np(v, Fc, Fs, Vs):
    """g(v) = Fc + (Fs - Fc)*exp(-(v/Vs)^2), N."""
    return Fc + (Fs - Fc) * np.exp(-((v / Vs) ** 2))


def lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs):
    """dz/dt of LuGre (eq. 26.4), m/s."""
    return v - sigma0 * abs(v) * z / stribeck_np(v, Fc, Fs, Vs)


def lugre_force_np(v, z, sigma0, sigma1, sigma2, Fc, Fs, Vs):
    """LuGre friction force sigma0*z + sigma1*dz/dt + sigma2*v, N."""
    dz = lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs)
    return sigma0 * z + sigma1 * dz + sigma2 * v


def release_force_np(t, F0, profile, release_time, table=None):
    """Pedal force F(t), N, of a release profile (docs/systems.md).

    `profile`: "linear" `F0*max(0, 1 - t/tr)`; "smooth" the smooth step
    `F0*(1 - 3s^2 + 2s^3)`, `s = min(t/tr, 1)`; "exponential"
    `F0*exp(-t/tr)` (`tr` the time constant); "tabulated" linear
    interpolation of `table = (times, forces)`, held past its ends.
    """
    if profile == "linear":
        return F0 * max(0.0, 1.0 - t / release_time)
    if profile == "smooth":
        s = min(t / release_time, 1.0)
        return F0 * (1.0 - 3.0 * s**2 + 2.0 * s**3)
    if profile == "exponential":
        return F0 * np.exp(-t / release_time)
    if profile == "tabulated":
        times, forces = table
        return float(np.interp(t, times, forces))
    raise ValueError(f"unknown profile {profile!r}")


def release_kinks(profile, release_time, table=None):
    """Times (s) where the profile's force or one of its derivatives jumps."""
    if profile in ("linear", "smooth"):
        return [release_time]
    if profile == "tabulated":
        return list(table[0])
    return []


# --- The linkage in its lever angle (classical mechanics) -------------------
#
# Lever angle theta, rate omega; the cable end sits on the lever at l2, so the
# cable mass is at x = l2*sin(theta) and moves at v = l2*cos(theta)*omega.
# The pedal force F acts parallel to the cable at the pedal arm l1, so its
# point of application moves along F by l1*sin(theta). Then
#
#   T = I*omega^2/2 + m*(l2*cos(theta)*omega)^2/2,   V = k*(l2*sin(theta))^2/2,
#   Q = -(F*l1 + Ff*l2)*cos(theta)  (virtual work of pedal force and friction),
#
# and d/dt(dT/domega) - dT/dtheta + dV/dtheta = Q gives
#
#   (I + m*l2^2*cos^2) * domega/dt
#       = m*l2^2*sin*cos*omega^2 - k*l2^2*sin*cos - (F*l1 + Ff*l2)*cos.
#
# At rest, F = k*|x0|*l2/l1 holds any x0 (the torques F*l1*cos and k*x*l2*cos
# balance), which is the holding force of docs/systems.md.


def linkage_lagrangian(theta, omega, m, inertia, l2, k):
    """T - V of the linkage at lever angle `theta` (rad), rate `omega` (rad/s), J."""
    kinetic = 0.5 * inertia * omega**2 + 0.5 * m * (l2 * np.cos(theta) * omega) ** 2
    potential = 0.5 * k * (l2 * np.sin(theta)) ** 2
    return kinetic - potential


def linkage_generalized_force(theta, F, Ff, l1, l2):
    """Virtual work per unit lever angle of the pedal force F and the friction
    Ff on the cable mass (both along the cable), N m."""
    return -(F * l1 + Ff * l2) * np.cos(theta)


def linkage_angular_acceleration(theta, omega, F, Ff, m, inertia, l1, l2, k):
    """domega/dt from the Euler-Lagrange equation above, rad/s^2."""
    s, c = np.sin(theta), np.cos(theta)
    return (
        m * l2**2 * s * c * omega**2
        - k * l2**2 * s * c
        + linkage_generalized_force(theta, F, Ff, l1, l2)
    ) / (inertia + m * (l2 * c) ** 2)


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
    profile="linear",
    table=None,
):
    """Radau solution of the linkage (docs/systems.md) on a grid, integrated in
    the lever angle.

    `model` "lugre" or "coulomb" (sigmoid); `Fs` (N) overrides `Fs_ratio*Fc`;
    `profile` and `table` as in `release_force_np` (`release_time` is the time
    constant of "exponential"). Returns (ts, ys) with ys of shape (len(ts), 3)
    as [x, v, z] (z = 0 for Coulomb).
    """
    Fc = mu * m * G
    if Fs is None:
        Fs = Fs_ratio * Fc
    if sigma1 is None:
        sigma1 = 2 * zeta * np.sqrt(sigma0 * m)
    F0 = k * abs(x0) * l2 / l1

    def rhs(t, y):
        theta, omega, z = y
        v = l2 * np.cos(theta) * omega
        if model == "lugre":
            dz = lugre_rhs_np(v, z, sigma0, Fc, Fs, Vs)
            Ff = sigma0 * z + sigma1 * dz + sigma2 * v
        else:
            dz = 0.0
            Ff = Fc * np.tanh(0.5 * n * v)
        F = release_force_np(t, F0, profile, release_time, table)
        domega = linkage_angular_acceleration(
            theta, omega, F, Ff, m, inertia, l1, l2, k
        )
        return [omega, domega, dz]

    y0 = [np.arcsin(x0 / l2), 0.0, 0.0]
    # atol 1e-13 m on x and m/s on v, in the angle's units
    atol = np.array([1e-13 / l2, 1e-13 / l2, 1e-17])
    kinks = release_kinks(profile, release_time, table)
    ts, ys = _radau_in_pieces(rhs, y0, duration, dt, rtol, atol, kinks)
    theta, omega = ys[:, 0], ys[:, 1]
    x = l2 * np.sin(theta)
    v = l2 * np.cos(theta) * omega
    return ts, np.stack([x, v, ys[:, 2]], axis=1)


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
    """Radau solution of the drag system (docs/systems.md) on a grid; `model`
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

    atol = np.array([1e-13, 1e-13, 1e-17])
    return _radau_in_pieces(rhs, [0.0, 0.0, 0.0], duration, dt, rtol, atol, [])


def _radau_in_pieces(rhs, y0, duration, dt, rtol, atol, kinks):
    n = int(round(duration / dt)) + 1
    ts = np.linspace(0.0, duration, n)
    edges = [0.0] + sorted(t for t in set(kinks) if 0 < t < duration) + [duration]
    ys = np.empty((n, len(y0)))
    y = np.asarray(y0, dtype=float)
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
        if sol.t.size and sol.t[-1] == b:
            y = sol.y[:, -1]
        else:
            end = solve_ivp(rhs, (a, b), y, method="Radau", rtol=rtol, atol=atol)
            y = end.y[:, -1]
    return ts, ys


def assert_recovered(report, truth, names, within=3.0) -> None:
    """Every parameter of `names` in `report` (a `FitReport`) within
    `within` of its own standard errors from `truth`."""
    params, stderr = report.result.params, report.uncertainty.stderr
    for name in names:
        off = abs(params[name] - truth[name]) / stderr[name]
        assert off < within, f"{name}: {params[name]} is {off:.1f} stderr from truth"


def write_records(spec, records) -> None:
    """Write `records` (`{name: Record}`) to the CSV files the experiments of
    `spec` name."""
    from identification import record_csv

    for experiment in spec.experiments:
        experiment.data.parent.mkdir(parents=True, exist_ok=True)
        record = records[experiment.name]
        experiment.data.write_text(record_csv(record.t, record.x))


def problem_of(spec, names, records=None, values=None, experiments=None):
    """The residual problem of `spec`'s experiments (or of `experiments`, a
    subset) fitting `names`: their records read from their files unless
    `records` (same order) are given, every system started at `values` (by
    name, Table 26.2's namespace) where given."""
    from identification import file_problem, solver_from, with_records
    from identification.kinds import with_values

    experiments = spec.experiments if experiments is None else list(experiments)
    if values is not None:
        experiments = [
            e.with_system(with_values(e.system, values, "start", set(values)))
            for e in experiments
        ]
    chosen = spec.with_experiments(experiments)
    if records is None:
        chosen = with_records(chosen)
    else:
        chosen = with_records(chosen, records)
    return file_problem(chosen, tuple(names), solver_from(spec))


# --- Friction laws side by side ----------------------------------------------


class Parallel(AbstractFriction):
    """Friction laws acting side by side; the state is theirs, concatenated."""

    laws: tuple

    @property
    def state_size(self) -> int:
        return sum(law.state_size for law in self.laws)

    def _parts(self):
        start = 0
        for law in self.laws:
            yield law, slice(start, start + law.state_size)
            start += law.state_size

    def force(self, v, z):
        return sum(law.force(v, z[part]) for law, part in self._parts())

    def state_rhs(self, v, z):
        return jnp.concatenate(
            [law.state_rhs(v, z[part]) for law, part in self._parts()]
        )

    def state_scale(self):
        return jnp.concatenate([law.state_scale() for law in self.laws])


# --- Reference cache ----------------------------------------------------------

#: Everything a reference's numbers depend on besides its arguments.
_REFERENCE_CODE = (
    stribeck_np,
    lugre_rhs_np,
    release_force_np,
    release_kinks,
    linkage_generalized_force,
    linkage_angular_acceleration,
    linkage_reference,
    drag_reference,
    _radau_in_pieces,
)


@functools.cache
def _code_text(function) -> str:
    """The syntax tree of `function` without docstrings: what it computes, not
    how it is laid out, commented or documented."""
    tree = ast.parse(inspect.getsource(function))
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (
            isinstance(node, ast.FunctionDef)
            and body
            and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant)
            and isinstance(body[0].value.value, str)
        ):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def reference_path(reference, **params) -> Path:
    """Where `cached(reference, **params)` keeps its result: named by a hash of
    the arguments and of the reference code, so a changed parameter or model
    gets a new file."""
    text = _arguments_text(params)
    code = "".join(_code_text(f) for f in _REFERENCE_CODE)
    module = inspect.getmodule(reference)
    if module is not None and module.__name__ != __name__:
        # a reference of another module: all of that module's code
        code += _code_text(module)
    digest = hashlib.sha256((reference.__name__ + text + code).encode()).hexdigest()
    return COMPUTED_REFERENCES / f"{reference.__name__}_{digest[:20]}.npz"


#: Where `cached` keeps the references it computes (per checkout).
COMPUTED_REFERENCES = (
    Path(__file__).resolve().parent.parent / ".pytest_cache" / "references"
)

#: References kept with the tests (`python tests/store_references.py`), so a
#: fresh clone does not spend minutes recomputing them: the same files, by
#: the same names, as `COMPUTED_REFERENCES` holds. A change to a reference's
#: code or arguments changes its name, and the reference is computed afresh.
STORED_REFERENCES = Path(__file__).resolve().parent / "references"


def _arguments_text(params: dict) -> str:
    """The arguments of a reference as the text its name is hashed from (and
    that its file records)."""
    return json.dumps(params, sort_keys=True, default=repr)


def _kept_reference(reference, **params) -> Path | None:
    """The file holding `reference(**params)`: the one kept with the tests,
    else the one computed in this checkout, else `None`."""
    path = reference_path(reference, **params)
    for candidate in (STORED_REFERENCES / path.name, path):
        if candidate.exists():
            return candidate
    return None


def has_reference(reference, **params) -> bool:
    """Whether `cached(reference, **params)` finds its result without
    computing it."""
    return _kept_reference(reference, **params) is not None


def save_reference(reference, ts, ys, **params) -> None:
    """Keep `(ts, ys)`, computed as `reference(**params)`, where `cached` finds it."""
    path = reference_path(reference, **params)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(
        tmp, ts=ts, ys=ys, reference=reference.__name__, params=_arguments_text(params)
    )
    tmp.replace(path)


def cached(reference, **params):
    """`reference(**params)` (a `(ts, ys)` pair): from `STORED_REFERENCES`
    where it is kept with the tests, else computed once per checkout and kept
    under `.pytest_cache/references/`.

    The references are slow (Radau at rtol 1e-10 on a stiff LuGre run takes
    tens of seconds) and independent of the project's code, so reusing them
    across test modules and runs is safe; the file is keyed by the arguments
    and the reference code (`reference_path`).
    """
    kept = _kept_reference(reference, **params)
    if kept is not None:
        data = np.load(kept)
        return data["ts"], data["ys"]
    ts, ys = reference(**params)
    save_reference(reference, ts, ys, **params)
    return ts, ys


def linkage_energy_residual(traj, system, dt: float) -> float:
    """|E(t) - E(0) + work of friction and pedal| relative to E(0), for a
    linkage trajectory sampled every `dt` s (work by trapezoids).

    With T = m v^2/2 + I (v/c)^2/2 and c = sqrt(l2^2 - x^2), eq. 26.11 gives
    d(T + k x^2/2)/dt = -v*(F*l1/l2 + Ff) exactly.
    """
    x, v = np.asarray(traj.x), np.asarray(traj.v)
    l2, inertia = float(system.cable_arm), float(system.inertia)
    c = np.sqrt(l2**2 - x**2)
    energy = (
        0.5 * float(system.mass) * v**2
        + 0.5 * inertia * (v / c) ** 2
        + 0.5 * float(system.stiffness) * x**2
    )
    power = -v * (
        np.asarray(traj.input_force) * float(system.pedal_arm) / l2
        + np.asarray(traj.friction_force)
    )
    work = np.concatenate([[0.0], np.cumsum(0.5 * (power[1:] + power[:-1]) * dt)])
    return float(np.max(np.abs(energy - energy[0] - work)) / energy[0])


def design_candidates_toml(duration: float) -> str:
    """A release and a drag experiment of `duration` s at 100 Hz, the
    candidates of the design tests."""
    return f"""
[truth]
Fs = 1.3
[[experiment]]
name = "release"
system = "linkage"
data = "release.csv"
release_time = 0.2
noise_sd = 1e-6
duration = {duration!r}
sample_interval = 1e-2
[[experiment]]
name = "drag"
system = "drag"
data = "drag.csv"
u = 0.05
noise_sd = 1e-5
duration = {duration!r}
sample_interval = 1e-2
[experiment.known]
k = 50.0
"""
