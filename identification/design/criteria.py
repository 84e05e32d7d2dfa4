"""Optimal experiment design: criteria of the Gauss-Newton covariance and
their optimisation by gradient over continuous experiment settings.

With residuals weighted by 1/noise_sd and parameters in log space, an
experiment with Jacobian `J` adds `J^T J` to the Fisher information `F`, and
`F^-1` is the Cramer-Rao bound of the covariance of `log(params)`: the
relative covariance (`identification.uncertainty`). A design is a set of
experiments, each from a *family* (a system with one continuous setting:
a linkage release time, a drag speed) at a setting within the family's
bounds. Its criterion (`CRITERIA`), to be minimised:

- `"D"`: `-log det F`, the log volume of the confidence ellipsoid;
- `"A"`: `trace F^-1`, the sum of the squared relative standard errors;
- `"max-rse"`: the largest relative standard error of the named parameters.

`family_information` makes `F` of a family's experiments a differentiable
function of their settings: its `custom_jvp` differentiates each
experiment's forward-mode Jacobian by one more forward-mode tangent
(diffrax's `ForwardMode` admits no reverse pass), so `jax.grad` and
`jax.jacfwd` of any criterion work and cost one extra tangent per
experiment. `optimise_design` searches the family allocations and settings
on a grid first (the information of every grid point once, then exchanges
of grid points, which is exact and cheap), then refines the best distinct
grid designs by projected Adam (optax) in normalised coordinates, vmapped
over the starts of each allocation.
"""

from collections.abc import Callable
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
from jaxtyping import Array, Float

from ..uncertainty import gauss_newton_uncertainty
from .projected_adam import projected_adam

#: Design criteria, each minimised (see the module docstring).
CRITERIA = ("D", "A", "max-rse")

#: How a family's information is differentiated in its setting (`Family`).
DERIVATIVES = ("forward", "central")


@dataclass(frozen=True)
class Family:
    """Experiments of one kind with one continuous setting.

    Attributes:
        name: label (e.g. "linkage").
        setting: what the setting is (e.g. "release_time"), for reports.
        unit: its unit (e.g. "s").
        lower, upper: bounds of the setting, `0 < lower < upper`.
        jacobian: `setting -> J`, the Jacobian (samples, parameters) of the
            weighted residuals `(x_model - x_data)/noise_sd` with respect to
            `log(params)` of one experiment at that setting; pure JAX,
            differentiable by forward mode in its argument.
        log_scale: whether the setting is searched evenly in its logarithm
            (settings spanning decades, such as drag speeds).
        derivative: how `dF/ds` of one experiment is formed:
            `"forward"`, one more forward-mode tangent through its
            forward-mode Jacobian (exact for the numerical map where the
            model is smooth); `"central"`, a central difference of two
            forward-mode Jacobians at `s*(1 +- relative_step)`. A friction
            law with `|v|` in it (LuGre, Dahl, elasto-plastic, GMS) makes
            the Jacobian jump wherever a solver stage's velocity changes
            sign, and a derivative by automatic differentiation misses
            those jumps; on sticking records it was measured to have the
            wrong sign (docs/design.md), so the families of
            `identification.design_families` use `"central"`.
        relative_step: the central difference's step, relative to `s`.
    """

    name: str
    setting: str
    unit: str
    lower: float
    upper: float
    jacobian: Callable[[Float[Array, ""]], Float[Array, "n p"]]
    log_scale: bool = True
    derivative: str = "forward"
    relative_step: float = 1e-3

    def __post_init__(self):
        if self.derivative not in DERIVATIVES:
            raise ValueError(
                f"derivative must be one of {list(DERIVATIVES)}, got "
                f"{self.derivative!r}"
            )
        if not 0 < self.lower < self.upper:
            raise ValueError(
                f"family {self.name!r}: bounds of {self.setting} must satisfy "
                f"0 < lower < upper, got [{self.lower}, {self.upper}]"
            )

    def to_setting(self, u: Float[Array, "..."]) -> Float[Array, "..."]:
        """The setting at normalised coordinate `u` in [0, 1] (lower..upper)."""
        if self.log_scale:
            return self.lower * (self.upper / self.lower) ** u
        return self.lower + (self.upper - self.lower) * u

    def to_unit(self, setting) -> np.ndarray:
        """The normalised coordinate of `setting` (inverse of `to_setting`)."""
        setting = np.asarray(setting, dtype=float)
        if self.log_scale:
            return np.log(setting / self.lower) / np.log(self.upper / self.lower)
        return (setting - self.lower) / (self.upper - self.lower)


def gram(jacobian: Float[Array, "n p"]) -> Float[Array, "p p"]:
    """`J^T J`: the Fisher information of weighted residuals (log params)."""
    return jacobian.T @ jacobian


def family_information(
    family: Family, settings: Float[Array, " k"]
) -> Float[Array, "p p"]:
    """Fisher information `sum_e J_e^T J_e` of `family` at `settings` (one
    experiment each), differentiable in `settings` by `jax.grad` or
    `jax.jacfwd`.

    Written as a `custom_jvp`: each experiment's `dF_e/ds_e` is one
    forward-mode tangent through its own forward-mode Jacobian (or a central
    difference of two, `Family.derivative`), vmapped over the experiments, so
    the derivative costs one tangent per experiment rather than one per
    setting of the whole design (what `jax.jacfwd` of the sum would pay), and
    its output is linear in the tangent, so reverse mode transposes it even
    though the solves inside support forward mode only.
    """

    def one(setting):
        if family.derivative == "central":
            step = family.relative_step * setting
            value = gram(family.jacobian(setting))
            up = gram(family.jacobian(setting + step))
            down = gram(family.jacobian(setting - step))
            return value, (up - down) / (2.0 * step)
        return jax.jvp(
            lambda s: gram(family.jacobian(s)), (setting,), (jnp.ones_like(setting),)
        )

    @jax.custom_jvp
    def information(settings):
        return jnp.sum(jax.vmap(lambda s: gram(family.jacobian(s)))(settings), axis=0)

    @information.defjvp
    def information_jvp(primals, tangents):
        (settings,), (dsettings,) = primals, tangents
        values, derivatives = jax.vmap(one)(settings)
        return jnp.sum(values, axis=0), jnp.einsum("e,eij->ij", dsettings, derivatives)

    return information(jnp.asarray(settings, dtype=float))


def covariance(information: Float[Array, "p p"]) -> Float[Array, "p p"]:
    """`F^-1` (relative covariance of the parameters), by a Cholesky solve
    (lineax) of `F X = I`."""
    operator = lx.MatrixLinearOperator(information, lx.positive_semidefinite_tag)

    def column(e):
        return lx.linear_solve(operator, e, lx.Cholesky(), throw=False).value

    return jax.vmap(column, out_axes=1)(jnp.eye(information.shape[0]))


def criterion_value(
    information: Float[Array, "p p"],
    criterion: str,
    targets: Float[Array, " p"] | None = None,
) -> Float[Array, ""]:
    """The design criterion of `information` (to be minimised).

    Args:
        information: `F = J^T J` in log(params) (dimensionless).
        criterion: one of `CRITERIA`.
        targets: for `"max-rse"`, 1.0 for each parameter whose relative
            standard error counts, 0.0 for the others (default all).

    Returns:
        `-log det F` (D), `trace F^-1` (A, squared relative standard errors
        summed) or the largest relative standard error (max-rse).
    """
    if criterion == "D":
        sign, logdet = jnp.linalg.slogdet(information)
        return jnp.where(sign > 0, -logdet, jnp.inf)
    if criterion == "A":
        return jnp.trace(covariance(information))
    if criterion == "max-rse":
        rse = jnp.sqrt(jnp.maximum(jnp.diag(covariance(information)), 0.0))
        if targets is None:
            return jnp.max(rse)
        return jnp.max(jnp.where(targets > 0, rse, 0.0))
    raise ValueError(f"criterion must be one of {list(CRITERIA)}, got {criterion!r}")


def check_criterion(criterion: str) -> None:
    """Raise `ValueError` naming `--criterion` for an unknown criterion."""
    if criterion not in CRITERIA:
        raise ValueError(
            f"--criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}"
        )


def design_criterion(
    families: tuple,
    settings: tuple,
    criterion: str,
    prior_information: Float[Array, "p p"] | None = None,
    targets: Float[Array, " p"] | None = None,
) -> Float[Array, ""]:
    """The criterion of a design: `settings[i]` (array, one entry per
    experiment, possibly empty) of `families[i]`, with `prior_information`
    (e.g. an earlier fit's inverse covariance) added. Differentiable in the
    settings (`family_information`)."""
    total = 0.0 if prior_information is None else prior_information
    for family, values in zip(families, settings):
        if values.shape[0] > 0:
            total = total + family_information(family, values)
    return criterion_value(total, criterion, targets)


@dataclass
class DesignResult:
    """The outcome of `optimise_design`.

    Attributes:
        settings: `{family name: sorted settings}` of the best design.
        criterion: its criterion value.
        information: its Fisher information (log params), with the prior.
        grid_criterion: the best grid design's criterion (before refinement).
        starts: the criterion of every start, before and after refinement,
            as `[(allocation, grid value, refined value)]`.
        history: the best criterion after each Adam iteration (over all
            starts of the winning allocation).
    """

    settings: dict
    criterion: float
    information: np.ndarray
    grid_criterion: float
    starts: list
    history: list


def _grid_information(family: Family, points: int) -> tuple[np.ndarray, np.ndarray]:
    """Settings of an even grid in normalised coordinates and the information
    of one experiment at each (one vmapped compile per family)."""
    settings = np.asarray(family.to_setting(np.linspace(0.0, 1.0, points)))
    values = eqx.filter_jit(jax.vmap(lambda s: gram(family.jacobian(s))))(
        jnp.asarray(settings)
    )
    return settings, np.asarray(values)


def numpy_criterion(information, criterion: str, targets) -> float:
    """A design criterion (`CRITERIA`) of the information matrix
    `information` (NumPy, log params), infinite where it is singular;
    `targets` (one flag per parameter, or `None`) restricts `"max-rse"` to
    the flagged parameters."""
    information = 0.5 * (information + information.T)
    eigenvalues = np.linalg.eigvalsh(information)
    if eigenvalues[0] <= 1e-14 * max(eigenvalues[-1], 1e-300):
        return np.inf
    if criterion == "D":
        return float(-np.sum(np.log(eigenvalues)))
    inverse = np.linalg.inv(information)
    if criterion == "A":
        return float(np.trace(inverse))
    rse = np.sqrt(np.maximum(np.diag(inverse), 0.0))
    if targets is not None:
        rse = np.where(np.asarray(targets) > 0, rse, 0.0)
    return float(np.max(rse))


def _exchange(candidates, chosen, prior, criterion, targets):
    """Replace one chosen grid point at a time by the candidate that lowers
    the criterion most, until none does (Fedorov's exchange); returns the
    multiset (sorted tuple of candidate indices) and its criterion."""
    chosen = list(chosen)
    value = numpy_criterion(prior + candidates[chosen].sum(0), criterion, targets)
    improved = True
    while improved:
        improved = False
        for position in range(len(chosen)):
            rest = prior + candidates[chosen].sum(0) - candidates[chosen[position]]
            trials = [numpy_criterion(rest + c, criterion, targets) for c in candidates]
            best = int(np.argmin(trials))
            if trials[best] < value - 1e-12 * max(abs(value), 1.0):
                chosen[position], value, improved = best, trials[best], True
    return tuple(sorted(chosen)), value


def exchange_designs(
    candidates: np.ndarray,
    n: int,
    criterion: str = "D",
    prior_information: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    restarts: int = 16,
    seed: int = 0,
) -> dict:
    """Designs of `n` experiments from a finite set of candidates, by Fedorov
    exchange from the greedy design and from `restarts` random ones.

    Args:
        candidates: the information of one experiment at each candidate
            setting, shape (candidates, p, p); a candidate may be chosen
            more than once.
        n, criterion, prior_information, targets: as for `optimise_design`.
        restarts: random starting designs besides the greedy one.
        seed: their seed.

    Returns:
        `{design: criterion}` of every distinct local optimum found, each
        design a sorted tuple of candidate indices. Exact on the candidates
        (NumPy, no simulation): this is the grid search of `optimise_design`.
    """
    candidates = np.asarray(candidates, dtype=float)
    p = candidates.shape[-1]
    prior = np.zeros((p, p)) if prior_information is None else prior_information
    rng = np.random.default_rng(seed)
    greedy: list = []
    for _ in range(n):
        base = prior + (candidates[greedy].sum(0) if greedy else 0.0)
        trials = [
            numpy_criterion(base + c + 1e-9 * np.eye(p), criterion, targets)
            for c in candidates
        ]
        greedy.append(int(np.argmin(trials)))
    found = {}
    initial = [greedy] + [
        list(rng.integers(0, len(candidates), n)) for _ in range(restarts)
    ]
    for chosen in initial:
        design, value = _exchange(candidates, chosen, prior, criterion, targets)
        found[design] = value
    return found


def optimise_design(
    families: tuple,
    n: int,
    criterion: str = "D",
    prior_information: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    grid_points: int = 9,
    starts: int = 4,
    iterations: int = 40,
    learning_rate: float = 0.02,
    seed: int = 0,
    progress: Callable[[int], None] | None = None,
) -> DesignResult:
    """Choose `n` experiments from `families` that minimise `criterion`.

    Args:
        families: the candidate `Family`s (their Jacobians share the
            parameter order).
        n: number of experiments (>= 1).
        criterion: one of `CRITERIA`.
        prior_information: information already held (p, p), e.g. an earlier
            fit's inverse relative covariance; default none.
        targets: for `"max-rse"`, which parameters count (1.0) or not (0.0).
        grid_points: grid settings per family for the first search.
        starts: distinct grid designs refined by gradient (the best of the
            exchanges from the greedy design and from random grid designs).
        iterations: projected Adam steps per start.
        learning_rate: Adam step in normalised coordinates (the whole range
            of a setting is 1).
        seed: seed of the random grid designs.
        progress: called with 1 after each Adam step.

    Returns:
        A `DesignResult`; the refined design is kept only where it beats its
        grid start, so the result is never worse than the grid search.
    """
    check_criterion(criterion)
    if n < 1:
        raise ValueError(f"--n must be >= 1, got {n}")
    grids = [_grid_information(f, grid_points) for f in families]
    candidates = np.concatenate([values for _, values in grids])
    owner = np.concatenate([np.full(grid_points, i) for i in range(len(families))])
    p = candidates.shape[-1]
    prior = np.zeros((p, p)) if prior_information is None else prior_information
    found = exchange_designs(
        candidates, n, criterion, prior, targets, restarts=4 * starts, seed=seed
    )
    # Too few distinct local optima: add the best design's grid neighbours
    # (one setting moved one grid step), so that every start is distinct.
    best_design = min(found, key=found.get)
    for position, index in enumerate(best_design):
        for neighbour in (index - 1, index + 1):
            if 0 <= neighbour < len(candidates) and owner[neighbour] == owner[index]:
                design = list(best_design)
                design[position] = neighbour
                design = tuple(sorted(design))
                if design not in found:
                    found[design] = numpy_criterion(
                        prior + candidates[list(design)].sum(0), criterion, targets
                    )
    ranked = sorted(found.items(), key=lambda item: item[1])[:starts]
    grid_best = ranked[0][1]

    # Group the starts by allocation (experiments per family): one vmapped,
    # compiled Adam loop per allocation.
    groups: dict = {}
    for design, value in ranked:
        allocation = tuple(
            int(np.sum(owner[list(design)] == i)) for i in range(len(families))
        )
        units = tuple(
            np.asarray(
                [
                    np.linspace(0.0, 1.0, grid_points)[j - i * grid_points]
                    for j in design
                    if owner[j] == i
                ]
            )
            for i in range(len(families))
        )
        groups.setdefault(allocation, []).append((units, value))
    prior_j = jnp.asarray(prior)
    targets_j = None if targets is None else jnp.asarray(targets, dtype=float)
    best = None
    start_log = []
    for allocation, members in groups.items():

        def objective(units, families=families):
            settings = tuple(f.to_setting(u) for f, u in zip(families, units))
            return design_criterion(families, settings, criterion, prior_j, targets_j)

        units = tuple(
            jnp.asarray(np.stack([m[0][i] for m in members]))
            for i in range(len(families))
        )
        kept, best_units, values = projected_adam(
            objective, units, iterations, learning_rate, progress
        )
        finite = np.where(np.isfinite(values), values, np.inf)
        history = np.minimum.accumulate(np.min(finite, axis=1)).tolist()
        kept_units = [tuple(u[k] for u in best_units) for k in range(len(members))]
        for k, (start_units, grid_value) in enumerate(members):
            refined = kept[k] if kept[k] < grid_value else grid_value
            chosen_units = kept_units[k] if kept[k] < grid_value else start_units
            start_log.append((allocation, float(grid_value), float(refined)))
            if best is None or refined < best[0]:
                best = (refined, chosen_units, history)
    value, units, history = best
    settings = {
        f.name: np.sort(np.asarray(f.to_setting(jnp.asarray(u)))).tolist()
        for f, u in zip(families, units)
    }
    information = prior + sum(
        np.asarray(family_information(f, jnp.asarray(settings[f.name])))
        for f in families
        if settings[f.name]
    )
    return DesignResult(
        settings=settings,
        criterion=float(value),
        information=information,
        grid_criterion=float(grid_best),
        starts=start_log,
        history=history,
    )


def relative_standard_errors(information: np.ndarray) -> np.ndarray:
    """`sqrt(diag(F^-1))`: relative standard errors predicted by `F` (log
    params), by the fit's own computation
    (`identification.gauss_newton_uncertainty`); infinite along a null
    space of `F`."""
    information = np.asarray(information, dtype=float)
    names = tuple(str(i) for i in range(information.shape[0]))
    summary = gauss_newton_uncertainty(names, dict.fromkeys(names, 1.0), information)
    return np.asarray([summary.relative_stderr[n] for n in names])


__all__ = [
    "CRITERIA",
    "DERIVATIVES",
    "DesignResult",
    "Family",
    "covariance",
    "criterion_value",
    "design_criterion",
    "exchange_designs",
    "family_information",
    "gram",
    "optimise_design",
    "relative_standard_errors",
]
