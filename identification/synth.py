"""Synthetic records: simulate the experiments at true parameters, add noise."""

import numpy as np

from frictionjax import SolverConfig

from .experiments import MODEL_PARAMETERS, DataError, Experiment, Record
from .model import make_batches, simulated_positions


def sample_grid(experiment: Experiment) -> np.ndarray:
    """The sample times `0, dt, ..., duration` (s) `synth` uses for an
    experiment (its `duration` and `sample_interval` keys)."""
    if experiment.duration is None or experiment.sample_interval is None:
        raise DataError(
            f"experiment {experiment.name!r}: synth needs duration and sample_interval"
        )
    n = int(round(experiment.duration / experiment.sample_interval)) + 1
    if n < 10:
        raise DataError(f"experiment {experiment.name!r}: fewer than 10 samples")
    return np.linspace(0.0, experiment.duration, n)


def synthesize(
    experiments: list,
    truth: dict,
    seed: int = 0,
    solver: SolverConfig | None = None,
) -> dict:
    """Noisy position records of `experiments` at the parameters `truth`.

    Args:
        experiments: `Experiment`s with `duration`, `sample_interval` and
            `noise_sd` (m).
        truth: every friction parameter, SI.
        seed: seed of the Gaussian noise (numpy `default_rng`).
        solver: integrator; default rtol 1e-10, far below any noise level.

    Returns:
        `{name: Record}`, the noise-free positions plus N(0, noise_sd^2).

    Raises:
        DataError: a failed simulation, naming the experiment.
    """
    if solver is None:
        solver = SolverConfig(rtol=1e-10, atol=1e-12, max_steps=2_000_000)
    grids = [sample_grid(e) for e in experiments]
    records = [Record(t=g, x=np.zeros_like(g)) for g in grids]
    batches = make_batches(experiments, records, truth)
    rng = np.random.default_rng(seed)
    by_name = {e.name: e for e in experiments}
    clean = {}
    for batch in batches:
        names = MODEL_PARAMETERS[by_name[batch.names[0]].model]
        values = np.asarray([truth[n] for n in names], dtype=float)
        x, ok = simulated_positions(batch, names, values, solver)
        x, ok = np.asarray(x), np.asarray(ok)
        for i, name in enumerate(batch.names):
            if not ok[i]:
                raise DataError(
                    f"experiment {name!r}: simulation failed "
                    "(raise [solver] max_steps?)"
                )
            clean[name] = (np.asarray(batch.ts[i]), x[i])
    out = {}
    for experiment in experiments:
        t, x = clean[experiment.name]
        noise = rng.normal(0.0, experiment.noise_sd, size=x.shape)
        out[experiment.name] = Record(t=t, x=x + noise)
    return out
