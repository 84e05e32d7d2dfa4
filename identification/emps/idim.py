"""IDIM-LS: the inverse dynamic model fitted by linear least squares.

The carriage's law `M*q'' + Ff(q') + offset = gtau*vir` is linear in its
parameters once `q'` and `q''` are known. They are computed from the measured
position by a zero-phase Butterworth low-pass filter and central
differences; both sides are then low-pass filtered and decimated (the
"parallel filtering" of Gautier's method), and the overdetermined linear
system is solved by least squares. This is the published reference method of
the EMPS benchmark and gives this package its starting guess.

Reference: M. Gautier, "Dynamic identification of robots with power model",
ICRA 1997; A. Janot, M. Gautier, M. Brunot, "Data Set and Reference Models of
EMPS", Workshop on Nonlinear System Identification Benchmarks, 2019.
"""

from dataclasses import dataclass

import numpy as np

from .data import EMPSRecord

#: Regressor columns of each IDIM model, in the order of the estimates.
IDIM_PARAMETERS = {
    "coulomb_viscous": ("M", "Fv", "Fc", "offset"),
    "coulomb_viscous_asymmetric": ("M", "Fv_pos", "Fv_neg", "Fc_pos", "Fc_neg"),
}


@dataclass(frozen=True)
class FilterSettings:
    """How derivatives are computed and the regression decimated.

    Attributes:
        cutoff: Butterworth cut-off frequency, Hz.
        order: Butterworth order (applied forward and backward).
        decimation: keep one sample in `decimation` after the parallel
            low-pass filter (1 = no decimation).
        trim: samples dropped at each end of the decimated series (filter
            start-up).
    """

    cutoff: float = 50.0
    order: int = 4
    decimation: int = 10
    trim: int = 5


@dataclass(frozen=True)
class IDIMResult:
    """An IDIM-LS estimate.

    Attributes:
        model: "coulomb_viscous" or "coulomb_viscous_asymmetric".
        params: estimates by name (M kg, Fv N s/m, Fc N, offset N).
        stderr: their standard errors from the least-squares covariance.
        relative_error: `100*||tau - X*theta||/||tau||` on the decimated
            force, percent.
        samples: rows of the regression.
    """

    model: str
    params: dict
    stderr: dict
    relative_error: float
    samples: int


def filtered_derivatives(
    position: np.ndarray, dt: float, settings: FilterSettings = FilterSettings()
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity (m/s) and acceleration (m/s^2) of a sampled position (m).

    Zero-phase Butterworth low-pass (`scipy.signal.filtfilt`), then central
    differences.
    """
    from scipy import signal

    b, a = signal.butter(settings.order, settings.cutoff, fs=1.0 / dt)
    smooth = signal.filtfilt(b, a, position)
    velocity = np.gradient(smooth, dt)
    acceleration = np.gradient(velocity, dt)
    return velocity, acceleration


def regressor(model: str, velocity, acceleration) -> np.ndarray:
    """The IDIM regressor `X` with `X @ theta = gtau*vir`, one row a sample."""
    if model == "coulomb_viscous":
        columns = [acceleration, velocity, np.sign(velocity), np.ones_like(velocity)]
    elif model == "coulomb_viscous_asymmetric":
        positive = velocity > 0
        negative = velocity < 0
        columns = [
            acceleration,
            velocity * positive,
            velocity * negative,
            positive.astype(float),
            -negative.astype(float),
        ]
    else:
        raise ValueError(
            f"model: IDIM-LS knows {sorted(IDIM_PARAMETERS)}, got {model!r}"
        )
    return np.stack(columns, axis=1)


def idim_ls(
    record: EMPSRecord,
    model: str = "coulomb_viscous",
    gain: float = 35.15065188,
    settings: FilterSettings = FilterSettings(),
) -> IDIMResult:
    """Fit the inverse dynamic model to a record by least squares.

    Args:
        record: the measured record (`qm`, `vir`).
        model: "coulomb_viscous" (M, Fv, Fc, offset) or
            "coulomb_viscous_asymmetric" (M, Fv_pos, Fv_neg, Fc_pos, Fc_neg;
            a constant offset is collinear with the two Coulomb levels and is
            left out, as in the published model).
        gain: gtau, N/V.
        settings: derivative filter and decimation.

    Returns:
        An `IDIMResult`. On the EMPS estimation record it is close to the
        published M = 95.1089, Fv = 203.5034, Fc = 20.3935, offset = -3.1648.
    """
    from scipy import signal

    velocity, acceleration = filtered_derivatives(record.qm, record.dt, settings)
    X = regressor(model, velocity, acceleration)
    force = gain * record.vir
    if settings.decimation > 1:
        X = signal.decimate(X, settings.decimation, axis=0, zero_phase=True)
        force = signal.decimate(force, settings.decimation, zero_phase=True)
    if settings.trim > 0:
        X = X[settings.trim : -settings.trim]
        force = force[settings.trim : -settings.trim]
    theta, *_ = np.linalg.lstsq(X, force, rcond=None)
    residual = force - X @ theta
    rows, columns = X.shape
    variance = residual @ residual / (rows - columns)
    covariance = variance * np.linalg.inv(X.T @ X)
    names = IDIM_PARAMETERS[model]
    return IDIMResult(
        model=model,
        params={name: float(value) for name, value in zip(names, theta)},
        stderr={
            name: float(value)
            for name, value in zip(names, np.sqrt(np.diag(covariance)))
        },
        relative_error=float(100.0 * np.linalg.norm(residual) / np.linalg.norm(force)),
        samples=rows,
    )
