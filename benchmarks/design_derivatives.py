"""Forward-mode derivative of the design criterion in a linkage release time
against central differences, for LuGre (a `|v|` kink) and the sigmoid
Coulomb law (smooth).

Two linkage releases (release times 0.245 and 0.6 s, records of
`--duration` s at 250 Hz, noise 1 um), the D criterion of their joint
information, linearised at Table 26.2 (`identification.design`,
`derivative="forward"` and `"central"`), against central differences of the
criterion itself with steps 1e-3 and 1e-4 s.

    python benchmarks/design_derivatives.py --model lugre --duration 0.2
"""

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np

TOML = """
[[experiment]]
name = "release"
system = "linkage"
model = "{model}"
data = "release.csv"
release_time = 0.2
noise_sd = 1e-6
duration = {duration}
sample_interval = 4e-3
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="lugre", choices=["lugre", "coulomb"])
    parser.add_argument("--duration", type=float, default=0.2)
    args = parser.parse_args()

    from frictionjax.cli.common import enable_compilation_cache

    enable_compilation_cache()
    import jax
    import jax.numpy as jnp

    from identification import design_families, load_experiments
    from identification.design import design_criterion
    from identification.design.families import family_of
    from identification.pipeline import solver_from

    folder = Path(tempfile.mkdtemp())
    (folder / "EXPERIMENTS.toml").write_text(
        TOML.format(model=args.model, duration=args.duration)
    )
    spec = load_experiments(folder / "EXPERIMENTS.toml")
    names = ("sigma0", "sigma1", "Fs", "Vs") if args.model == "lugre" else ("Fc",)
    spec_family = design_families(spec)[0]
    settings = jnp.asarray([0.245, 0.6])
    out = {"model": args.model, "duration_s": args.duration, "settings_s": [0.245, 0.6]}
    for derivative in ("forward", "central"):
        family = family_of(
            dataclasses.replace(spec_family),
            names,
            spec.initial,
            solver_from(spec),
            derivative,
        )

        def value(s, family=family):
            return design_criterion((family,), (s,), "D")

        out[derivative] = np.asarray(jax.jit(jax.grad(value))(settings)).tolist()
        if derivative == "forward":
            f = jax.jit(value)
            for h in (1e-3, 1e-4):
                out[f"central_difference_h{h:g}"] = [
                    float((f(settings + h * e) - f(settings - h * e)) / (2 * h))
                    for e in jnp.eye(2)
                ]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
