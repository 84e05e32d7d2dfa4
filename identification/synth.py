"""Synthetic records: simulate the experiments at true parameters, add noise."""

import numpy as np

from frictionjax import SolverConfig

from .errors import DataError
from .experiment import Experiment, Record
from .formats.csv import MIN_SAMPLES


def sample_grid(experiment: Experiment) -> np.ndarray:
    """The sample times `0, dt, ..., duration` (s) `synth` uses for an
    experiment (its `duration` and `sample_interval` keys)."""
    if experiment.duration is None or experiment.sample_interval is None:
        raise DataError(
            f"experiment {experiment.name!r}: synth needs duration and sample_interval"
        )
    n = int(round(experiment.duration / experiment.sample_interval)) + 1
    if n < MIN_SAMPLES:
        raise DataError(f"experiment {experiment.name!r}: fewer than 10 samples")
    return np.linspace(0.0, experiment.duration, n)


def synthesize(
    experiments: list,
    seed: int = 0,
    solver: SolverConfig | None = None,
) -> dict:
    """Noisy records of `experiments`, each simulated with its system as it
    is (at the true parameters: `identification.formats.toml.truth_systems`
    applies a file's `[truth]`).

    Args:
        experiments: `Experiment`s with `duration`, `sample_interval`,
            `measured` and `noise_sd` (one per measured signal, in its unit).
        seed: seed of the Gaussian noise (numpy `default_rng`).
        solver: integrator; default rtol 1e-10, far below any noise level.

    Returns:
        `{name: Record}`: each measured signal, noise-free plus
        N(0, noise_sd^2), the experiments' noise drawn in their order.

    Raises:
        DataError: a kind of system whose records are measured, not made
            (the carriage), or a failed simulation, naming the experiment.
    """
    from .problems.open_loop import open_loop_problem, simulated_signals

    if solver is None:
        solver = SolverConfig(rtol=1e-10, atol=1e-12, max_steps=2_000_000)
    for experiment in experiments:
        kind = experiment.options.get("kind")
        if kind is not None and kind.family != "open loop":
            raise DataError(
                f"experiment {experiment.name!r}: synth makes open-loop records; "
                f"{kind.name} records are measured"
            )
    grids = [sample_grid(e) for e in experiments]
    blank = [
        e.with_record(
            Record(
                t=g,
                x=np.zeros_like(g),
                columns={c: np.zeros_like(g) for c in e.measured if c != "x"},
            )
        )
        for e, g in zip(experiments, grids)
    ]
    try:
        problem = open_loop_problem(blank, (), solver=solver)
    except ValueError as error:
        raise DataError(str(error)) from None
    rng = np.random.default_rng(seed)
    clean = {}
    for batch, (signals, ok) in zip(
        problem.batches, simulated_signals(problem, np.zeros((0,)))
    ):
        signals, ok, ts = np.asarray(signals), np.asarray(ok), np.asarray(batch.ts)
        for i, name in enumerate(batch.names):
            if not ok[i]:
                raise DataError(
                    f"experiment {name!r}: simulation failed "
                    "(raise [solver] max_steps?)"
                )
            clean[name] = (ts[i], signals[i])
    out = {}
    for experiment in experiments:
        t, signals = clean[experiment.name]
        noisy = {}
        for j, column in enumerate(experiment.measured):
            noise = rng.normal(0.0, experiment.noise_sd[j], size=t.shape)
            noisy[column] = signals[:, j] + noise
        out[experiment.name] = Record(
            t=t,
            x=noisy.pop("x", None),
            columns=noisy,
        )
    return out
