"""What the fused loop's samples cost: the chapter sweep's 120 LuGre runs
sampled three ways, in one process, timed interleaved.

    python benchmarks/sweep_sampling.py --cpu 0 [--rtol 1e-6,1e-7,1e-8]

Variants of `frictionjax.solvers.fused.solve_batch` (24 lanes, Rodas5P, atol
rtol/1000 m as the benchmarks use): every state sampled on the 1 ms grid
(`components=None`, what `simulate_batch` returns), the position alone on
the 1 ms grid (`components=(0,)`, what `frictionjax.sweep` samples for its
metrics), and the position alone every 8 ms (a bound: an eighth of the
samples, what a loop that wrote almost none would approach). The first two
must agree to the bit and take the same steps (checked, printed). Each rung
compiles its programs first, then times `--repeats` rounds, the variants in
turn, CPU time of the process (`time.process_time`); the best round counts.
`--cpu N` pins the process, XLA's threads included, to core N.
"""

import argparse
import os
import time

os.environ.setdefault("FRICTIONJAX_CACHE_DIR", "off")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=int, default=None, help="pin to this core")
    ap.add_argument("--rtol", default="1e-6,1e-7,1e-8", help="comma list")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})

    import jax
    import jax.numpy as jnp
    import numpy as np

    import frictionjax as fj
    from frictionjax.models import make_friction
    from frictionjax.simulate import sample_times
    from frictionjax.solvers.fused import solve_batch
    from frictionjax.sweep import _chapter_linkage, _replaced

    base = _chapter_linkage(make_friction("lugre"))
    release, zeta = np.meshgrid(
        np.linspace(0.1, 2.0, 20), np.arange(0.2, 0.71, 0.1), indexing="ij"
    )
    paths = ("forcing.release_time", "friction.sigma1")
    sigma1 = 2.0 * zeta.ravel() * np.sqrt(float(base.friction.sigma0) * 1.0)
    values = jnp.stack([jnp.asarray(release.ravel()), jnp.asarray(sigma1)], axis=1)

    def build(system, value):
        return _replaced(system, paths, value)

    def program(rtol, components, dt):
        solver = fj.SolverConfig(rtol=rtol, atol=rtol * 1e-3)
        ts = sample_times(8.0, dt)

        def run(v):
            out = solve_batch(
                build, base, v, ts, solver, lanes=24, components=components
            )
            return out.ys[..., 0], out.steps

        return jax.jit(run).lower(values).compile()

    variants = {
        "every state, 1 ms": (None, 1e-3),
        "position, 1 ms": ((0,), 1e-3),
        "position, 8 ms": ((0,), 8e-3),
    }
    print("| rtol | steps | " + " | ".join(f"{v} CPU s" for v in variants) + " |")
    print("|---|---|" + "---|" * len(variants))
    for rtol in (float(r) for r in args.rtol.split(",")):
        compiled = {name: program(rtol, *spec) for name, spec in variants.items()}
        (x_all, steps_all), (x_one, steps_one) = (
            jax.block_until_ready(compiled[name](values))
            for name in ("every state, 1 ms", "position, 1 ms")
        )
        same = bool(jnp.all(x_all == x_one)) and bool(jnp.all(steps_all == steps_one))
        best = {name: np.inf for name in variants}
        for _ in range(args.repeats):
            for name, fn in compiled.items():
                start = time.process_time()
                jax.block_until_ready(fn(values))
                best[name] = min(best[name], time.process_time() - start)
        cells = " | ".join(f"{best[name]:.3f}" for name in variants)
        print(
            f"| {rtol:g} | {int(steps_all.sum())} | {cells} |"
            f" (identical x and steps: {same})"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
