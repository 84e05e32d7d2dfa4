"""The 140-run chapter sweep (docs/metrics.md): frictionjax and its peers.

Every tool integrates the same runs at rtol 1e-6 / atol 1e-9 m (the bristle
state z gets atol 1e-9 * (Fs/sigma0)/0.04, the per-state scaling that
`SolverConfig` uses; tools with one scalar atol integrate z/(Fs/sigma0)*0.04
instead, which is the same thing). Accuracy is max |x - Radau(rtol 1e-10)|
over each run's 1 ms grid and the error of the section 4 metrics computed from
it. Times exclude compilation or setup, which is reported apart.
"""

import math
import time

import cases as C
import numpy as np

RTOL, ATOL = 1e-6, 1e-9


# ------------------------------------------------------------------ frictionjax
def project_runner(
    group_by_cost: bool = True,
    group_size: int = 24,
    devices: int = 1,
    rtol: float = RTOL,
    loop: str = "fused",
    lanes: int | None = 16,
):
    """Build the frictionjax sweep: batches of `eqx.tree_at` systems, each
    run's position sampled as `frictionjax.sweep` samples it
    (`simulate_runs_position`).

    LuGre runs are one pytree structure, Coulomb runs another, so each is its
    own compiled batch function. With `group_by_cost`, runs are sorted by
    release time (the stiff short releases cost about three times more steps)
    and solved in groups of `group_size` of equal shape, so a cheap run does
    not wait for the dearest one of the whole sweep. With `devices > 1` each
    group is sharded over that many devices along the batch axis. An `rtol`
    other than 1e-6 (atol = rtol/1000 m) compares at matched error instead of
    matched tolerance. `loop` is `SolverConfig.batch_loop`: `"fused"` (the
    batched Rosenbrock loop) or `"vmap"` (`jax.vmap` of `simulate`), and
    `lanes` its `batch_lanes`.
    """
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import frictionjax as fj
    from frictionjax.simulate import simulate_runs_position

    config = fj.SolverConfig(
        rtol=rtol, atol=rtol * 1e-3, batch_loop=loop, batch_lanes=lanes
    )
    templates = {
        "lugre": C.build_system(C.Case("linkage", "lugre", 0.5, 0.5)),
        "coulomb": C.build_system(C.Case("linkage", "coulomb", 0.5, 0.0)),
    }
    sharding = None
    if devices > 1:
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        mesh = Mesh(np.array(jax.devices()[:devices]), ("batch",))
        sharding = NamedSharding(mesh, PartitionSpec("batch"))

    def make_batch_fn(template, model):
        def one(release_time, sigma1):
            system = eqx.tree_at(
                lambda s: s.forcing.release_time, template, release_time
            )
            if model == "lugre":
                system = eqx.tree_at(lambda s: s.friction.sigma1, system, sigma1)
            return system

        def batch(release_times, sigma1s):
            # what `frictionjax.sweep` runs: the position alone is sampled
            def build(values, run):
                return one(*(leaf[run] for leaf in values))

            runs = jnp.arange(release_times.shape[0])
            sampled = simulate_runs_position(
                build, (release_times, sigma1s), runs, 8.0, 1e-3, config
            )
            return sampled.x, sampled.steps, sampled.rejected_steps, sampled.result

        return eqx.filter_jit(batch)

    batch_fns = {m: make_batch_fn(t, m) for m, t in templates.items()}

    def groups(cases):
        out = []
        for model in ("lugre", "coulomb"):
            idx = [i for i, c in enumerate(cases) if c.model == model]
            if group_by_cost:
                idx.sort(key=lambda i: cases[i].release_time)
                size = group_size
            else:
                size = len(idx)
            size = max(devices, size - size % devices)
            for k in range(0, len(idx), size):
                chunk = idx[k : k + size]
                # pad the last group to the common shape (repeats are dropped)
                chunk = chunk + [chunk[-1]] * (size - len(chunk))
                out.append((model, chunk))
        return out

    def run(cases):
        xs = [None] * len(cases)
        steps = np.zeros(len(cases), int)
        rejected = np.zeros(len(cases), int)
        results = np.zeros(len(cases), int)
        pending = []
        for model, chunk in groups(cases):
            trs = jnp.asarray([cases[i].release_time for i in chunk])
            s1 = jnp.asarray([2 * cases[i].zeta * math.sqrt(1e5) for i in chunk])
            if sharding is not None:
                trs, s1 = jax.device_put((trs, s1), sharding)
            pending.append((chunk, batch_fns[model](trs, s1)))
        for chunk, out in pending:
            x, st, rej, res = jax.block_until_ready(out)
            x, st, rej, res = map(np.asarray, (x, st, rej, res))
            for j, i in enumerate(chunk):
                xs[i], steps[i], rejected[i], results[i] = x[j], st[j], rej[j], res[j]
        return np.stack(xs), steps, rejected, results

    return run


def time_project(cases, **kwargs):
    run = project_runner(**kwargs)
    t0 = time.perf_counter()
    run(cases)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    xs, steps, rejected, results = run(cases)
    run_s = time.perf_counter() - t0
    return dict(
        xs=xs,
        steps=steps,
        rejected=rejected,
        run_s=run_s,
        setup_s=max(first - run_s, 0.0),
        failed=int(np.sum(results != 0)),
    )


# ------------------------------------------------------------------ SciPy loops
def time_scipy(cases, method, rtol: float = RTOL, atol: float = ATOL):
    t0 = time.perf_counter()
    c0 = time.process_time()
    xs, steps = [], []
    for case in cases:
        ys, n, _ = C.solve_scipy(case, method, rtol, atol)
        xs.append(ys[:, 0])
        steps.append(n)
    return dict(
        xs=np.stack(xs),
        steps=np.array(steps),
        rejected=None,
        run_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        setup_s=0.0,
        failed=0,
    )


# ------------------------------------------------------------------ numbalsoda
def numbalsoda_solver(rtol: float = RTOL, atol: float = ATOL):
    """`solve(case) -> x on the 1 ms grid` by numbalsoda LSODA (compiled
    right-hand sides; the release time, sigma1 and sigma0 of each case are
    passed as data, so one compilation serves every case)."""
    import numba as nb
    from numbalsoda import lsoda, lsoda_sig

    p = C.linkage_params(C.Case())
    m, inertia, l1, l2, k = p["m"], p["inertia"], p["l1"], p["l2"], p["k"]
    F0, s2 = p["F0"], p["sigma2"]
    fc, fs, vs, n = p["Fc"], p["Fs"], p["Vs"], p["n"]

    @nb.njit
    def accel(t, x, v, ff, tr):
        c = math.sqrt(l2 * l2 - x * x)
        force = F0 * max(0.0, 1.0 - t / tr)
        rhs = -force * l1 * c / l2 - ff * c - k * x * c - inertia * x * v * v / c**3
        return rhs / (inertia / c + m * c)

    @nb.cfunc(lsoda_sig)
    def lugre(t, u, du, data):
        tr, s1, s0 = data[0], data[1], data[2]
        zs = fs / s0 / 0.04  # z is integrated as z/zs so one scalar atol fits all
        x, v, z = u[0], u[1], u[2] * zs
        g = fc + (fs - fc) * math.exp(-((v / vs) ** 2))
        dz = v - s0 * abs(v) * z / g
        du[0] = v
        du[1] = accel(t, x, v, s0 * z + s1 * dz + s2 * v, tr)
        du[2] = dz / zs

    @nb.cfunc(lsoda_sig)
    def coulomb(t, u, du, data):
        du[0] = u[1]
        du[1] = accel(t, u[0], u[1], fc * math.tanh(0.5 * n * u[1]), data[0])

    ptrs = {"lugre": lugre.address, "coulomb": coulomb.address}

    def solve(case):
        ts = C.sample_times(case)
        y = np.array(C.initial_state(case), dtype=float)
        s1 = 2 * case.zeta * math.sqrt(case.sigma0)
        data = np.array([case.release_time, s1, case.sigma0])
        out = np.empty((ts.size, y.size))
        for lo, hi in C.segments(case):
            mask = (ts >= lo) & (ts <= hi)
            # LSODA needs its first output time to be the start itself; a grid
            # time within 1e-9 s of it (0.7 vs 0.7000000000000001) is the start
            first = 0 if ts[mask][0] - lo > 1e-9 else 1
            # The piece ends at the kink itself, which need not be a grid
            # time (0.7999999999999999 s lies between the samples 0.799 and
            # 0.8): the next piece starts from the state there.
            end = [hi] if hi - ts[mask][-1] > 1e-12 else []
            grid = np.concatenate([[lo], ts[mask][first:], end])
            usol, ok = lsoda(ptrs[case.model], y, grid, data=data, rtol=rtol, atol=atol)
            if not ok:
                raise RuntimeError(f"numbalsoda failed on {case.label}")
            out[mask] = usol[: usol.shape[0] - len(end)][-mask.sum() :]
            y = usol[-1].copy()
        return out[:, 0]

    return solve


def time_numbalsoda(cases, rtol: float = RTOL, atol: float = ATOL):
    t0 = time.perf_counter()
    solve = numbalsoda_solver(rtol, atol)
    solve(cases[0])
    solve(cases[-1])  # compile both right-hand sides
    setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    c0 = time.process_time()
    xs = np.stack([solve(c) for c in cases])
    return dict(
        xs=xs,
        steps=None,
        rejected=None,
        run_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        setup_s=setup,
        failed=0,
    )


# ------------------------------------------------------------------ CasADi
def time_casadi(cases, rtol: float = RTOL, atol: float | None = None):
    import casadi as ca

    t0 = time.perf_counter()
    p = C.linkage_params(C.Case())
    zs = p["Fs"] / p["sigma0"] / 0.04
    t = ca.SX.sym("t")
    prm = ca.SX.sym("p", 3)  # release time, sigma1, force on (1) / off (0)

    def accel(x, v, ff):
        c = ca.sqrt(p["l2"] ** 2 - x * x)
        force = prm[2] * p["F0"] * (1 - t / prm[0])
        rhs = (
            -force * p["l1"] * c / p["l2"]
            - ff * c
            - p["k"] * x * c
            - p["inertia"] * x * v * v / c**3
        )
        return rhs / (p["inertia"] / c + p["m"] * c)

    xl = ca.SX.sym("x", 3)
    z = xl[2] * zs
    g = p["Fc"] + (p["Fs"] - p["Fc"]) * ca.exp(-((xl[1] / p["Vs"]) ** 2))
    dz = xl[1] - p["sigma0"] * ca.fabs(xl[1]) * z / g
    ff = p["sigma0"] * z + prm[1] * dz + p["sigma2"] * xl[1]
    ode_l = ca.vertcat(xl[1], accel(xl[0], xl[1], ff), dz / zs)
    xc = ca.SX.sym("x", 2)
    ode_c = ca.vertcat(
        xc[1], accel(xc[0], xc[1], p["Fc"] * ca.tanh(0.5 * p["n"] * xc[1]))
    )
    daes = {
        "lugre": {"x": xl, "p": prm, "t": t, "ode": ode_l},
        "coulomb": {"x": xc, "p": prm, "t": t, "ode": ode_c},
    }
    opts = {
        "abstol": rtol * 1e-3 if atol is None else atol,
        "reltol": rtol,
        "max_num_steps": 200000,
    }
    # one integrator per model and piece, on a normalised grid: setup cost
    plans = []
    for case in cases:
        ts = C.sample_times(case)
        pieces = []
        for j, (lo, hi) in enumerate(C.segments(case)):
            mask = (ts >= lo) & (ts <= hi)
            grid = ts[mask]
            grid = grid[grid > lo]
            # end the piece at the kink itself (see time_numbalsoda)
            end = [hi] if hi - grid[-1] > 1e-12 else []
            grid = np.concatenate([grid, end])
            integ = ca.integrator("I", "cvodes", daes[case.model], lo, list(grid), opts)
            pieces.append((integ, mask, grid.size - len(end), 1.0 if j == 0 else 0.0))
        plans.append((case, pieces))
    setup = time.perf_counter() - t0

    t0 = time.perf_counter()
    c0 = time.process_time()
    xs, steps, rejected = [], [], []
    for case, pieces in plans:
        ts = C.sample_times(case)
        y = np.array(C.initial_state(case), dtype=float)
        out = np.empty((ts.size, y.size))
        out[0] = y
        nst = nrej = 0
        for integ, mask, ngrid, on in pieces:
            res = integ(x0=y, p=[case.release_time, 2 * case.zeta * math.sqrt(1e5), on])
            sol = np.asarray(res["xf"]).T
            idx = np.flatnonzero(mask)[-ngrid:]
            out[idx] = sol[:ngrid]
            y = sol[-1]
            st = integ.stats()
            nst += int(st.get("nsteps", 0))
            nrej += int(st.get("netfails", 0))
        xs.append(out[:, 0])
        steps.append(nst)
        rejected.append(nrej)
    return dict(
        xs=np.stack(xs),
        steps=np.array(steps),
        rejected=np.array(rejected),
        run_s=time.perf_counter() - t0,
        cpu_s=time.process_time() - c0,
        setup_s=setup,
        failed=0,
    )


# ------------------------------------------------------------------ accuracy
def accuracy(cases, xs, refs):
    """(max |x error| over all runs, max metric errors) against the references."""
    import jax.numpy as jnp

    from frictionjax.metrics import trajectory_metrics

    ts = jnp.asarray(C.sample_times(cases[0]))
    err = float(np.max(np.abs(xs - refs)))
    worst = {"t_settle": 0.0, "t_zc": 0.0, "period": 0.0, "max_amplitude_rel": 0.0}
    for x, r in zip(xs, refs, strict=True):
        a = trajectory_metrics(ts, jnp.asarray(x), -0.04)
        b = trajectory_metrics(ts, jnp.asarray(r), -0.04)
        for name in ("t_settle", "t_zc", "period"):
            va, vb = float(getattr(a, name)), float(getattr(b, name))
            if np.isnan(va) and np.isnan(vb):
                continue
            worst[name] = max(
                worst[name], abs(va - vb) if np.isfinite(va - vb) else np.inf
            )
        # max(x) can be near 0 m (the pedal barely crosses), so its error is
        # taken relative to the initial displacement |x0| = 0.04 m
        rel = abs(float(a.max_amplitude) - float(b.max_amplitude)) / 0.04
        worst["max_amplitude_rel"] = max(worst["max_amplitude_rel"], rel)
    return err, worst
