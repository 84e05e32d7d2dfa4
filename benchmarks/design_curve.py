"""The information of the joint example's candidate experiments, for the
curve of predicted standard errors against the number of experiments.

Writes, for the families of `identification/examples/EXPERIMENTS.toml`
(linkage release time 0.05-2 s, drag speed 0.002-0.2 m/s, everything else as
the file's first release and first drag), the Fisher information (log
params) of one experiment at each of `--grid-points` settings per family,
and that of each of the file's own eight experiments, linearised at the
joint fit (`identification/examples/design/joint_fit.json`). Notebook 06
builds its designs from them with `identification.exchange_designs`.

    python benchmarks/design_curve.py \\
        --json identification/examples/design/candidates.json
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent / "identification/examples"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid-points", type=int, default=13)
    parser.add_argument("--json", type=Path, required=True)
    args = parser.parse_args()

    from frictionjax.cli.common import enable_compilation_cache

    enable_compilation_cache()
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    from identification import design_families, load_experiments, read_prior
    from identification.design.criteria import gram
    from identification.design.families import experiments_information, family_of
    from identification.pipeline import solver_from

    spec = load_experiments(ROOT / "EXPERIMENTS.toml")
    prior = read_prior(ROOT / "design/joint_fit.json")
    point = dict(spec.initial) | prior.params
    names = spec.fit_params
    solver = solver_from(spec)
    start = time.perf_counter()
    families = []
    for spec_family in design_families(spec):
        family = family_of(spec_family, names, point, solver)
        settings = family.to_setting(np.linspace(0.0, 1.0, args.grid_points))
        information = eqx.filter_jit(jax.vmap(lambda s: gram(family.jacobian(s))))(
            jnp.asarray(settings)
        )
        families.append(
            {
                "name": family.name,
                "setting": family.setting,
                "unit": family.unit,
                "settings": np.asarray(settings).tolist(),
                "information": np.asarray(information).tolist(),
            }
        )
    own = {
        e.name: experiments_information([e], names, point, solver).tolist()
        for e in spec.experiments
    }
    out = {
        "params": list(names),
        "point": {n: point[n] for n in names},
        "families": families,
        "own": own,
        "wall_s": time.perf_counter() - start,
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out) + "\n")
    print(f"wrote {args.json} in {out['wall_s']:.1f} s")


if __name__ == "__main__":
    main()
