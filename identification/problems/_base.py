"""What every fit problem is: weighted residuals of the fitted parameters'
coordinates, and the parameters themselves."""

import abc
from dataclasses import dataclass

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..transforms import AbstractTransform


@dataclass(frozen=True)
class FittedParameter:
    """One fitted value.

    Attributes:
        name: how reports name it: the name the fit was asked for
            (`"sigma0"`, `"inertia"`, `"friction.k_2"`), with `[experiment]`
            for a value of one experiment only (`"offset[slow]"`).
        transform: its coordinate (`identification.transforms`).
        experiment: the experiment it belongs to, `None` where every
            experiment shares it.
        unit: its declared unit, if any.
    """

    name: str
    transform: AbstractTransform
    experiment: str | None = None
    unit: str | None = None

    @property
    def field(self) -> str:
        """The name without its `[experiment]`."""
        return self.name if self.experiment is None else self.name.split("[")[0]


class ParameterSet(eqx.Module):
    """The fitted parameters, in the order of the coordinate vector `theta`.

    Attributes:
        parameters: one `FittedParameter` per entry of `theta`.
        start: `theta` at the start (the systems' values).
        initial: the systems' values themselves, in `theta` order.
    """

    parameters: tuple = eqx.field(static=True)
    start: tuple = eqx.field(static=True)
    initial: tuple = eqx.field(static=True, default=())

    def initial_dict(self) -> dict[str, float]:
        """The starting values by name (as the systems hold them)."""
        return dict(zip(self.names, self.initial))

    @property
    def names(self) -> tuple[str, ...]:
        """The fitted names, in `theta` order."""
        return tuple(p.name for p in self.parameters)

    def __len__(self) -> int:
        return len(self.parameters)

    def values(self, theta) -> Float[Array, " p"]:
        """The fitted values at `theta` (traceable)."""
        if not self.parameters:
            return jnp.zeros((0,))
        return jnp.stack(
            [p.transform.to_value(theta[i]) for i, p in enumerate(self.parameters)]
        )

    def values_dict(self, theta) -> dict[str, float]:
        """The fitted values at a concrete `theta`, by name, as floats."""
        values = np.asarray(self.values(jnp.asarray(theta, dtype=float)))
        return {n: float(v) for n, v in zip(self.names, values)}

    def theta(self, values: dict) -> np.ndarray:
        """The coordinates of `values` (by name; the start where missing)."""
        out = np.asarray(self.start, dtype=float).copy()
        for i, p in enumerate(self.parameters):
            if p.name in values:
                out[i] = p.transform.to_theta(float(values[p.name]))
        return out

    def derivatives(self, values: dict) -> dict[str, float]:
        """`dvalue/dtheta` of every parameter at `values` (by name)."""
        return {p.name: p.transform.derivative(values[p.name]) for p in self.parameters}

    def relative(self) -> np.ndarray:
        """Whether each coordinate is a log (steps are relative changes)."""
        return np.asarray([p.transform.relative for p in self.parameters])


@dataclass(frozen=True)
class ResidualLayout:
    """Where each residual comes from, aligned with `residuals()`.

    Attributes:
        times: the sample time of each residual, s.
        series: an integer per residual: consecutive residuals with the same
            value are successive samples of one signal of one record.
        experiments: the experiment name of each series, by series index.
    """

    times: np.ndarray
    series: np.ndarray
    experiments: tuple


@dataclass(frozen=True)
class Signals:
    """One experiment's recorded signals beside the simulated ones.

    Attributes:
        name: the experiment.
        t: sample times, s.
        measured: the recorded signals by column.
        simulated: the simulated ones, same columns (NaN where the
            simulation failed).
        ok: the simulation succeeded.
    """

    name: str
    t: np.ndarray
    measured: dict
    simulated: dict
    ok: bool


class AbstractResidualProblem(eqx.Module):
    """A least-squares problem: residuals of the fitted coordinates `theta`.

    Every fitter (`identification.fit`) calls `residuals` only; the rest
    serves the reports (curves, scores, the decorrelation test). One unit of
    `0.5*sum(r^2)` is half a squared standard deviation of the noise where
    the residuals are weighted by the known noise levels (`noise_known`);
    otherwise the noise level is estimated from the residuals.
    """

    parameters: eqx.AbstractVar[ParameterSet]

    @abc.abstractmethod
    def residuals(
        self, theta: Float[Array, " p"], t_end=None, adjoint=None
    ) -> tuple[Float[Array, " m"], Bool[Array, ""]]:
        """All residuals, flattened, at `theta`, and whether every simulation
        succeeded. Samples after `t_end` (s, may be traced; `None`: all)
        are zero."""

    @property
    @abc.abstractmethod
    def size(self) -> int:
        """Number of residuals."""

    @property
    @abc.abstractmethod
    def noise_known(self) -> bool:
        """Whether the residuals are weighted by the true noise levels."""

    @abc.abstractmethod
    def layout(self) -> ResidualLayout:
        """Where each residual comes from."""

    @abc.abstractmethod
    def signals(self, theta) -> list[Signals]:
        """Every experiment's recorded and simulated signals at `theta`."""

    @abc.abstractmethod
    def placements(self) -> dict:
        """Where the coordinates lie in each experiment's system, by
        experiment name: a list of `(theta index, FieldPath)`."""

    @abc.abstractmethod
    def systems_at(self, theta) -> dict:
        """Every experiment's system with the fitted values at `theta` set,
        by experiment name: the fitted mechanism as a Module."""

    def parts(self) -> tuple["AbstractResidualProblem", ...]:
        """The problem as independent problems over the same parameters
        whose residuals, concatenated in order, are this one's: the fit
        compiles and runs each as a program of its own
        (`identification.evaluate`), side by side. Default: itself alone.
        A subclass that changes `residuals` (adds rows of its own) changes
        this too."""
        return (self,)

    @property
    def names(self) -> tuple[str, ...]:
        """The fitted names."""
        return self.parameters.names

    def start(self) -> np.ndarray:
        """`theta` at the start."""
        return np.asarray(self.parameters.start, dtype=float)

    @property
    def duration(self) -> float:
        """The latest sample time of any residual, s."""
        return float(np.max(self.layout().times))

    def objective_scale(self, mask: Bool[Array, " m"]) -> Float[Array, ""]:
        """What `sum(r^2)` over the residuals of `mask` is divided by in the
        learned laws' objective (`identification.fit_learned`): the count of
        residuals, so that `sqrt` of the ratio is the RMS residual."""
        return jnp.sum(mask, dtype=float)

    def holdout_split(self, fraction: float) -> tuple[np.ndarray, float]:
        """The residuals in the last `fraction` of every record (what a
        learned fit holds out), by time: after `(1 - fraction)` of the
        record's last time; and the end of the fitted part, s (`(1 -
        fraction)` of the latest time)."""
        layout = self.layout()
        held = np.zeros(layout.times.shape, dtype=bool)
        for series in np.unique(layout.series):
            where = layout.series == series
            last = layout.times[where][-1]
            held[where] = layout.times[where] > last * (1.0 - fraction)
        return held, float(np.max(layout.times)) * (1.0 - fraction)
