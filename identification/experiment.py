"""An experiment: a system PyTree, its record, what is measured and how
noisy it is; the unit every fit, score and comparison works on.

    experiment = identification.Experiment(
        name="slow_sine",
        system=RotaryJoint(friction=fj.LuGre(), amplitude=0.5),
        record=identification.Record(t=t, x=angle),
        noise_sd=1e-4,
    )

The system carries the value of every parameter: the known ones and the
starting value of each fitted one (the Module is the parameter tree). The
TOML reader (`identification.load_experiments`) builds these from an
`EXPERIMENTS.toml`; a user's own loop builds them directly.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import numpy as np


@dataclass(frozen=True)
class Record:
    """The samples of one experiment.

    Attributes:
        t: sample times, s, increasing.
        x: the recorded position, m (or rad), one per sample; `None` where
            the record has no position column.
        columns: other recorded signals by column name (`"v"`, m/s; a
            sensor method's name), each one per sample.
    """

    t: np.ndarray
    x: np.ndarray | None = None
    columns: Mapping = field(default_factory=dict)

    def signal(self, column: str) -> np.ndarray:
        """The recorded signal `column` (`"x"` or one of `columns`)."""
        if column == "x" and self.x is not None:
            return self.x
        return self.columns[column]

    def has(self, column: str) -> bool:
        """Whether the record has the signal `column`."""
        return (column == "x" and self.x is not None) or column in self.columns

    def head(self, count: int) -> "Record":
        """The first `count` samples."""
        return Record(
            t=self.t[:count],
            x=None if self.x is None else self.x[:count],
            columns={k: v[:count] for k, v in self.columns.items()},
        )


@dataclass(frozen=True)
class Experiment:
    """One experiment.

    Attributes:
        name: unique label.
        system: the system (any `eqx.Module` the experiment's problem
            simulates: a `frictionjax.AbstractSystem`, or the carriage's
            closed loop) with every parameter at its known or starting value.
        record: the measured samples (`None` before `synth` makes them).
        measured: the recorded signals fitted, by column
            (`identification.observables`); position by default.
        noise_sd: the standard deviation of each measured signal's noise, in
            its unit, one per entry of `measured` (a number for all).
        noise_sd_given: the noise levels are known (else assumed, and the
            standard errors scaled by the residuals).
        kind: how the TOML names the system (`"linkage"`, `"drag"`,
            `"carriage"`, `"module:Class"`).
        model: the registry name of its friction law, where it has one.
        data: the record's file.
        duration: record length `synth` writes, s.
        sample_interval: sample spacing `synth` writes, s.
        options: what the kind of system reads besides its fields (a
            linkage's `release_time` and `profile`, a drag's `u`, a
            carriage's `loss`, `holdout`, `delay` and `pulses_unit`).
        truth: `synth`'s values of this experiment's own (`[experiment.truth]`).
    """

    name: str
    system: eqx.Module
    record: object = None
    measured: tuple = ("x",)
    noise_sd: tuple | float = 1e-6
    noise_sd_given: bool = True
    kind: str = ""
    model: str | None = None
    data: Path | None = None
    duration: float | None = None
    sample_interval: float | None = None
    options: Mapping = field(default_factory=dict)
    truth: Mapping = field(default_factory=dict)

    def __post_init__(self):
        measured = (
            (self.measured,) if isinstance(self.measured, str) else tuple(self.measured)
        )
        object.__setattr__(self, "measured", measured)
        noise = self.noise_sd
        if isinstance(noise, int | float):
            noise = (float(noise),) * len(measured)
        noise = tuple(float(n) for n in noise)
        if len(noise) != len(measured):
            raise ValueError(
                f"experiment {self.name!r}: noise_sd needs one value per measured "
                f"signal ({len(measured)}), got {len(noise)}"
            )
        object.__setattr__(self, "noise_sd", noise)

    def with_system(self, system) -> "Experiment":
        """The same experiment with another system."""
        return _replace(self, system=system)

    def with_record(self, record) -> "Experiment":
        """The same experiment with another record."""
        return _replace(self, record=record)


def _replace(experiment: Experiment, **changes) -> Experiment:
    from dataclasses import replace

    return replace(experiment, **changes)
