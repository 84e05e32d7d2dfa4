"""Where the batched Rodas5P step's time goes, on a chunk of the chapter sweep.

    python benchmarks/step_profile.py [--batch 24] [--rtol 1e-6] [--calls 2000]

Three views of one batch of LuGre linkage runs (release time 0.1..2 s, zeta
0.5; `vmap` of `frictionjax.simulate`, as the sweep compiles it):

1. The compiled program: HLO instructions of the optimized module, how many
   are fusions, and the `while` loops with the instruction count of each
   body (the step loop is the largest), from `compiled.as_text()`.
2. The whole solve: run time after compile, the batch's steps (the slowest
   run's steps set how often the batched loop body runs) and the time per
   batched loop iteration and per run-step.
3. The parts of one step, each compiled alone as a `lax.fori_loop` of
   `--calls` calls over the same batch (a data dependency from call to call
   keeps XLA from hoisting it): one vector-field evaluation, the
   forward-mode Jacobian (n + 1 directional derivatives), the 3x3
   `small_inverse`, the stage solve `inverse @ b`, and a whole Rodas5P
   `step` (8 stages). The loop body of the solve minus the step is the
   controller, SaveAt and loop bookkeeping.

Prints one table and writes results/step_profile.json.
"""

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

os.environ.setdefault("FRICTIONJAX_CACHE_DIR", "off")

import equinox as eqx  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import frictionjax as fj  # noqa: E402
from frictionjax.solvers.rosenbrock import small_inverse  # noqa: E402

OUT = Path(__file__).resolve().parent.parent / "results" / "step_profile.json"


def hlo_summary(text: str) -> dict:
    """Instruction counts of an optimized HLO module (`compiled.as_text()`):
    all, fusions, and for each `while` the size of its body computation."""
    computations: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$", line)
        if head and not line.startswith(" "):
            current = head.group(1)
            computations[current] = []
        elif current and line.startswith("  ") and "=" in line:
            computations[current].append(line.strip())
    instructions = [i for body in computations.values() for i in body]
    fusions = [i for i in instructions if " fusion(" in i]
    whiles = []
    for inst in instructions:
        m = re.search(r" while\(.*body=%?([\w.\-]+)", inst)
        if m:
            body = computations.get(m.group(1), [])
            whiles.append(
                dict(
                    body=m.group(1),
                    instructions=len(body),
                    fusions=sum(" fusion(" in b for b in body),
                    custom_calls=sum(" custom-call(" in b for b in body),
                )
            )
    whiles.sort(key=lambda w: -w["instructions"])
    return dict(
        computations=len(computations),
        instructions=len(instructions),
        fusions=len(fusions),
        whiles=whiles[:6],
    )


def systems(batch: int):
    """`batch` LuGre linkages (zeta 0.5), release times 0.1..2 s, stacked."""
    release = jnp.linspace(0.1, 2.0, batch)
    base = fj.Linkage(
        friction=fj.LuGre(sigma1=jnp.asarray(316.22776601683796)),
        forcing=fj.LinearRelease(release_time=jnp.asarray(1.0)),
    )
    return base, release


def timed(fn, *args, repeats=3):
    jax.block_until_ready(fn(*args))
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=24)
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    # as the sweep compiles it: a batch of runs, the stages written out
    solver = fj.SolverConfig(rtol=args.rtol, atol=args.rtol * 1e-3).for_wide_batches()
    base, release = systems(args.batch)

    def one(tr):
        system = eqx.tree_at(lambda s: s.forcing.release_time, base, tr)
        traj = fj.simulate(system, 8.0, solver=solver)
        return traj.x, traj.steps, traj.accepted_steps

    batched = jax.jit(jax.vmap(one))
    start = time.perf_counter()
    compiled = batched.lower(release).compile()
    compile_s = time.perf_counter() - start
    hlo = hlo_summary(compiled.as_text())
    run_s = timed(compiled, release)
    _, steps, accepted = map(np.asarray, compiled(release))
    # The same batch of one run repeated (release time 0.1 s, the dearest):
    # every run takes the same steps, so the loop body runs exactly `steps`
    # times and the time per iteration is exact.
    same = jnp.full(args.batch, 0.1)
    same_s = timed(compiled, same)
    same_steps = int(np.asarray(compiled(same)[1])[0])
    blocks = -(-8000 // solver.samples_per_chunk)
    # The batched loop body runs as often as the slowest run of each block
    # needs; at least the slowest run's total.
    loop_iterations = int(steps.max())
    per_iteration = same_s / same_steps
    per_run_step = run_s / steps.sum()

    # --- the parts, each in a fori_loop over the batch
    y = jnp.tile(jnp.asarray([-0.039, 0.01, 1e-6]), (args.batch, 1))
    t = jnp.full(args.batch, 0.05)
    stacked = jax.vmap(
        lambda tr: eqx.tree_at(lambda s: s.forcing.release_time, base, tr)
    )(release)
    calls = args.calls

    def looped(body):
        def run(y):
            def step(i, carry):
                return carry + 1e-30 * body(carry)

            return jax.lax.fori_loop(0, calls, step, y)

        return jax.jit(run)

    def field(ys):
        return jax.vmap(lambda s, tt, yy: s.vector_field(tt, yy))(stacked, t, ys)

    def jacobian(ys):
        def jac(s, tt, yy):
            tangents = jnp.eye(4, 3, k=-1)
            t_tan = jnp.zeros(4).at[0].set(1.0)
            _, d = jax.vmap(
                lambda dt, dy: jax.jvp(
                    lambda a, b: s.vector_field(a, b), (tt, yy), (dt, dy)
                ),
            )(t_tan, tangents)
            return d[1:].sum(0) + d[0]

        return jax.vmap(jac)(stacked, t, ys)

    def inverse(ys):
        def inv(yy):
            w = jnp.eye(3) * 4.7 - jnp.outer(yy, yy) * 1e3 - jnp.diag(yy)
            return small_inverse(w) @ yy

        return jax.vmap(inv)(ys)

    def matvec(ys):
        w = jnp.eye(3) * 4.7 + 0.1
        return jax.vmap(lambda yy: w @ yy)(ys)

    import diffrax

    rodas = solver.solver

    def rodas_step(ys):
        def st(s, tt, yy):
            term = diffrax.ODETerm(s.vector_field)
            y1, err, _, _, _ = rodas.step(term, tt, tt + 1e-5, yy, None, None, False)
            return y1 - yy + err

        return jax.vmap(st)(stacked, t, ys)

    parts = {}
    for name, body in (
        ("vector field", field),
        ("Jacobian (jvp x 4)", jacobian),
        ("small_inverse 3x3", inverse),
        ("matvec 3x3", matvec),
        ("Rodas5P step", rodas_step),
    ):
        fn = looped(body)
        per_call = timed(fn, y) / calls
        parts[name] = per_call
    step = parts["Rodas5P step"]
    row = dict(
        batch=args.batch,
        rtol=args.rtol,
        compile_s=compile_s,
        run_s=run_s,
        steps_sum=int(steps.sum()),
        steps_max=loop_iterations,
        steps_mean=float(steps.mean()),
        blocks=blocks,
        same_run_s=same_s,
        same_steps=same_steps,
        mixed_lower_bound_iterations=loop_iterations,
        mixed_us_per_max_step=1e6 * run_s / loop_iterations,
        per_loop_iteration_us=1e6 * per_iteration,
        per_run_step_us=1e6 * per_run_step,
        parts_us={k: 1e6 * v for k, v in parts.items()},
        bookkeeping_us=1e6 * (per_iteration - step),
        hlo=hlo,
        load=os.getloadavg()[0],
    )
    print(json.dumps(row, indent=1))
    print(
        f"\nbatch {args.batch}, rtol {args.rtol:g}: run {run_s:.3f} s, compile "
        f"{compile_s:.1f} s; steps mean {steps.mean():.0f}, max {steps.max()}; "
        f"{1e6 * per_run_step:.2f} us per run-step; "
        f"{1e6 * run_s / loop_iterations:.1f} us per step of the slowest run"
    )
    print(
        f"same batch of {args.batch} copies of tr = 0.1 s: {same_s:.3f} s, "
        f"{same_steps} steps each: {1e6 * per_iteration:.1f} us per batched "
        f"loop iteration"
    )
    for k, v in parts.items():
        print(
            f"  {k:22s} {1e6 * v:8.2f} us per batched call "
            f"({100 * v / per_iteration:5.1f} % of an iteration)"
        )
    print(
        f"  {'loop, controller, SaveAt':22s} {1e6 * (per_iteration - step):8.2f} us "
        f"({100 * (per_iteration - step) / per_iteration:5.1f} %)"
    )
    print(f"HLO: {hlo['instructions']} instructions, {hlo['fusions']} fusions; ")
    for w in hlo["whiles"][:4]:
        print(
            f"  while body {w['body']}: {w['instructions']} instructions, "
            f"{w['fusions']} fusions, {w['custom_calls']} custom calls"
        )
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(row, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
