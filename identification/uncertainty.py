"""Standard errors and identifiability from the Gauss-Newton Fisher information.

With residuals weighted by 1/noise_sd, `F = J^T J` (J: Jacobian of the
weighted residuals with respect to `theta = log(params)`) is the Gauss-Newton
approximation of the Fisher information, and `F^-1` the Cramer-Rao bound of
the covariance of `theta`. A standard error of `log(p)` is a relative standard
error of `p`, so `stderr(p) = p*sqrt(F^-1_ii)` to first order.
"""

from dataclasses import dataclass

import numpy as np


@dataclass
class Uncertainty:
    """Covariance summary of a fit.

    Attributes:
        names: fitted parameters.
        stderr: standard error of each parameter, SI.
        relative_stderr: stderr / value.
        correlation: correlation matrix of the estimates (nested dicts).
        eigenvalues: eigenvalues of the Fisher information in log
            coordinates, ascending (1/relative variance along each direction).
        worst_direction: unit eigenvector of the smallest eigenvalue, by name:
            the combination of relative changes the data determine worst.
        worst_direction_stderr: relative standard error along it,
            `1/sqrt(min eigenvalue)`.
        condition_number: largest / smallest eigenvalue.
        noise_scale: factor applied to the covariance (1 when every
            experiment gave noise_sd; else the reduced chi-square).
    """

    names: tuple
    stderr: dict
    relative_stderr: dict
    correlation: dict
    eigenvalues: list
    worst_direction: dict
    worst_direction_stderr: float
    condition_number: float
    noise_scale: float


def gauss_newton_uncertainty(
    names: tuple,
    params: dict,
    hessian: np.ndarray,
    noise_scale: float = 1.0,
    value_derivative: dict | None = None,
) -> Uncertainty:
    """Standard errors, correlations and an identifiability summary.

    Args:
        names: fitted parameter names, the order of `hessian`'s rows.
        params: fitted values, SI.
        hessian: `J^T J` in `log(params)` coordinates, shape (p, p).
        noise_scale: multiply the covariance by this (reduced chi-square
            when the noise level was not given).
        value_derivative: `dp/dtheta` of each parameter where `theta` is not
            `log(p)` (a signed parameter fitted as itself has 1); default `p`,
            i.e. every coordinate is `log(p)` and `hessian` is in log(params).

    Returns:
        An `Uncertainty`. A singular information matrix gives infinite
        standard errors to the parameters along its null space, not an
        error; the others' come from the information with those held at
        their values (`_covariance`).
    """
    hessian, eigenvalues, eigenvectors, floor = information_eigen(hessian)
    covariance = _covariance(hessian, floor, (eigenvalues, eigenvectors)) * noise_scale
    variance = np.diag(covariance)
    relative = np.sqrt(np.maximum(variance, 0.0))
    derivative = np.asarray(
        [params[n] if value_derivative is None else value_derivative[n] for n in names],
        dtype=float,
    )
    stderr = np.abs(derivative) * relative
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(relative, relative)
    worst = eigenvectors[:, 0]
    worst = worst * np.sign(worst[np.argmax(np.abs(worst))])
    smallest = float(eigenvalues[0])
    return Uncertainty(
        names=tuple(names),
        stderr={n: float(stderr[i]) for i, n in enumerate(names)},
        relative_stderr={
            n: float(stderr[i] / abs(params[n])) if params[n] != 0 else float("inf")
            for i, n in enumerate(names)
        },
        correlation={
            a: {b: float(correlation[i, j]) for j, b in enumerate(names)}
            for i, a in enumerate(names)
        },
        eigenvalues=[float(e) for e in eigenvalues],
        worst_direction={n: float(worst[i]) for i, n in enumerate(names)},
        worst_direction_stderr=float(np.sqrt(noise_scale / smallest))
        if smallest > floor
        else float("inf"),
        condition_number=float(eigenvalues[-1] / smallest)
        if smallest > floor
        else float("inf"),
        noise_scale=float(noise_scale),
    )


#: A direction of the information whose eigenvalue is at most this fraction
#: of the largest carries none (`J^T J`'s rounding).
NULL_EIGENVALUE_FRACTION = 1e-14


def information_eigen(information: np.ndarray) -> tuple:
    """`(F, eigenvalues, eigenvectors, floor)`: the symmetric part `F` of
    the information `information`, its eigenvalues (ascending) and unit
    eigenvectors (columns), and the `floor` at or below which an eigenvalue
    leaves its direction undetermined (`NULL_EIGENVALUE_FRACTION` of the
    largest in magnitude)."""
    information = np.asarray(information, dtype=float)
    information = 0.5 * (information + information.T)
    eigenvalues, eigenvectors = np.linalg.eigh(information)
    largest = max(float(np.max(np.abs(eigenvalues))), 1e-300)
    return information, eigenvalues, eigenvectors, largest * NULL_EIGENVALUE_FRACTION


#: A coordinate whose share of the information's null space (the norm of
#: its components in the null eigenvectors) is below this has it by the
#: rounding of `J^T J` (simulations at rtol 1e-8 leave components of order
#: 1e-7), not by a trade-off with the undetermined parameters.
NULL_SPACE_SHARE = 1e-3


def _covariance(
    information: np.ndarray, floor: float, eigen: tuple | None = None
) -> np.ndarray:
    """`F^-1`, where `F` is singular (eigenvalues at or below `floor`) the
    covariance of the coordinates outside its null space with those inside
    it held fixed: their variance infinite, their covariances with the
    others undefined (NaN). On drag records that never break loose, for
    example, `F` is singular along Vs alone, and sigma0 and Fs are still
    determined to a few percent; the whole pseudo-inverse would call every
    parameter undetermined through the null vector's rounding-level
    components."""
    eigenvalues, eigenvectors = np.linalg.eigh(information) if eigen is None else eigen
    null = eigenvalues <= floor
    if not np.any(null):
        return (eigenvectors / eigenvalues) @ eigenvectors.T
    free = ~_along(eigenvectors[:, null])
    size = information.shape[0]
    covariance = np.full((size, size), np.nan)
    covariance[np.diag_indices(size)] = np.inf
    if np.any(free):
        # (the null eigenvectors are unit vectors: some coordinate has a
        # share of at least 1/sqrt(size), so this is a smaller problem)
        inner = _covariance(information[np.ix_(free, free)], floor)
        covariance[np.ix_(free, free)] = inner
    return covariance


def _along(null_vectors: np.ndarray) -> np.ndarray:
    """Whether each coordinate has a share of at least `NULL_SPACE_SHARE`
    in the null space spanned by `null_vectors` (columns)."""
    return np.linalg.norm(null_vectors, axis=1) >= NULL_SPACE_SHARE


def null_space_coordinates(information: np.ndarray) -> np.ndarray:
    """Whether each coordinate lies along the null space of the information
    `information` (`information_eigen`'s floor), by more
    than rounding (`NULL_SPACE_SHARE`): the parameters it leaves
    undetermined."""
    _, eigenvalues, eigenvectors, floor = information_eigen(information)
    return _along(eigenvectors[:, eigenvalues <= floor])


def newton_decrement(gradient: np.ndarray, hessian: np.ndarray) -> float:
    """`sqrt(g^T H^-1 g)`: the length of the remaining Gauss-Newton step in
    units of the standard errors (residuals weighted by 1/noise_sd, `g` and
    `H = J^T J` in log(params)); infinite where `H` is singular."""
    try:
        return float(np.sqrt(max(gradient @ np.linalg.solve(hessian, gradient), 0.0)))
    except np.linalg.LinAlgError:
        return float("inf")
