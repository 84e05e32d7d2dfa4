"""Record lengths under a rig-time budget: how long to run each chosen
experiment when the total time is fixed.

A record's information grows with its length, but not evenly: a linkage
release carries most of it in its first swings and almost none once the
mass has settled, a stick-slip drag about the same in every period. With the
total length of the records fixed (`budget`, s), the lengths are a design
variable of their own. The information of the first `d` seconds of a record
is the sum of its samples' `J_i^T J_i` up to `d`, so one Jacobian of each
record at its longest allowed length gives its information at every shorter
length (`cumulative_information`), and the allocation is a search over
lengths alone, with no further simulation (`allocate_durations`).

Only the lengths are free here: sample rate and noise are not. With white
measurement noise of a fixed spectral density, `noise_sd^2` grows as the
sample interval shrinks and the information per second stays the same, so a
rate has no optimum of its own; with a fixed per-sample noise the information
grows with the rate and its optimum is the fastest the rig allows. Either way
it sits at a bound or nowhere, until a cost of the rate is stated.
"""

from dataclasses import dataclass

import numpy as np

from .criteria import numpy_criterion


def cumulative_information(jacobian: np.ndarray) -> np.ndarray:
    """`C[k] = sum_{i <= k} J_i^T J_i`, the information of a record's first
    `k + 1` samples, shape (samples, p, p), from its Jacobian (samples, p)
    of weighted residuals in log(params)."""
    jacobian = np.asarray(jacobian, dtype=float)
    return np.cumsum(jacobian[:, :, None] * jacobian[:, None, :], axis=0)


@dataclass(frozen=True)
class RecordCurve:
    """The information of one record as a function of its length.

    Attributes:
        cumulative: `cumulative_information` of its longest record, (n, p, p).
        sample_interval: s between samples (sample `k` at `k*sample_interval`).
        lower, upper: bounds of its length, s.
    """

    cumulative: np.ndarray
    sample_interval: float
    lower: float
    upper: float

    def information(self, duration: float) -> np.ndarray:
        """Information of the first `duration` s (its samples at `t <= duration`)."""
        k = int(np.floor(duration / self.sample_interval + 1e-9))
        return self.cumulative[min(k, self.cumulative.shape[0] - 1)]


@dataclass(frozen=True)
class DurationResult:
    """The outcome of `allocate_durations`.

    Attributes:
        durations: the length of each record, s (multiples of `quantum`,
            within their bounds, summing to at most the budget).
        criterion: the design criterion at those lengths.
        equal_criterion: the criterion with the budget split equally
            (`equal_split`), for comparison.
        equal_durations: those equal-split lengths, s.
        quantum: the step of the search, s.
    """

    durations: tuple
    criterion: float
    equal_criterion: float
    equal_durations: tuple
    quantum: float


def equal_split(curves: list[RecordCurve], budget: float) -> list[float]:
    """The budget (s) split equally, each length clipped to its bounds and
    what clipping frees or takes dealt equally among the others (water
    filling), so that the lengths use the whole budget where the bounds
    allow."""
    durations = [0.0] * len(curves)
    free = list(range(len(curves)))
    left = budget
    while free:
        share = left / len(free)
        clipped = [i for i in free if not curves[i].lower <= share <= curves[i].upper]
        if not clipped:
            for i in free:
                durations[i] = share
            break
        for i in clipped:
            durations[i] = float(np.clip(share, curves[i].lower, curves[i].upper))
            left -= durations[i]
            free.remove(i)
    return durations


def allocate_durations(
    curves: list[RecordCurve],
    budget: float,
    criterion: str = "D",
    prior_information: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    quantum: float | None = None,
    random_starts: int = 16,
) -> DurationResult:
    """The record lengths that minimise `criterion` with their sum at most
    `budget` s.

    Each length moves in steps of `quantum` (default: the largest sample
    interval, or a hundredth of the budget if that is coarser). The starts:
    from every record at its lower bound, the rest of the budget handed out
    a step at a time to the record whose step lowers the criterion most
    (greedy) or dealt evenly; the equal split (`equal_split`); each record
    as long as it may be with the others at their shortest; and
    `random_starts` random splits (seeded, so the result is repeatable).
    What a start leaves of the budget goes where it helps most. From each,
    every pair of records re-splits its combined length at the best point
    of a grid of steps through the current split or at either end of its
    range, until no pair improves (block coordinate descent, exact on the
    grid for two records); the best end wins, so the result is never worse
    than the equal split. Only `p x p` algebra: the information at every
    length is already known.

    Args:
        curves: one `RecordCurve` per record.
        budget: the total length, s; at least the sum of the lower bounds.
        criterion, prior_information, targets: as for
            `identification.design.optimise_design`.
        quantum: the step, s.
        random_starts: random starting splits besides the others.

    Returns:
        A `DurationResult`.

    Raises:
        ValueError: a budget below the sum of the lower bounds (naming
            `budget`), or a bound the wrong way round.
    """
    for index, curve in enumerate(curves):
        if not 0 < curve.lower <= curve.upper:
            raise ValueError(
                f"duration bounds of record {index + 1} must satisfy "
                f"0 < lower <= upper, got [{curve.lower}, {curve.upper}]"
            )
    floor = sum(c.lower for c in curves)
    if not budget >= floor * (1 - 1e-12):
        raise ValueError(
            f"budget must be at least the sum of the shortest record lengths, "
            f"{floor:g} s, got {budget:g} s"
        )
    if quantum is None:
        quantum = max(max(c.sample_interval for c in curves), budget / 100.0)
    p = curves[0].cumulative.shape[-1]
    prior = np.zeros((p, p)) if prior_information is None else prior_information
    # A ridge far below the information keeps the search's criterion finite
    # where the shortest records cannot yet identify every parameter (the
    # criterion is infinite at a singular information, and every step would
    # look alike); the result is scored without it.
    longest = prior + sum(c.cumulative[-1] for c in curves)
    ridge = 1e-10 * max(float(np.max(np.diag(longest))), 1e-300) * np.eye(p)

    def value(durations, regularised=True):
        total = prior + sum(c.information(d) for c, d in zip(curves, durations))
        if regularised:
            total = total + ridge
        return numpy_criterion(total, criterion, targets)

    def room(i, durations):
        return durations[i] + quantum <= curves[i].upper * (1 + 1e-12)

    def greedy():
        durations = [c.lower for c in curves]
        left = budget - sum(durations)
        while left >= quantum * (1 - 1e-9):
            trials = []
            for i in range(len(curves)):
                moved = list(durations)
                moved[i] += quantum
                trials.append(value(moved) if room(i, durations) else np.nan)
            if np.all(np.isnan(trials)):
                break  # every record is at its upper bound
            durations[int(np.nanargmin(trials))] += quantum
            left -= quantum
        return durations

    def spread():
        # The budget left over the lower bounds, dealt a step at a time to
        # each record in turn.
        durations = [c.lower for c in curves]
        left = budget - sum(durations)
        while left >= quantum * (1 - 1e-9):
            dealt = False
            for i in range(len(curves)):
                if left >= quantum * (1 - 1e-9) and room(i, durations):
                    durations[i] += quantum
                    left -= quantum
                    dealt = True
            if not dealt:
                break
        return durations

    def exchange(durations):
        # Re-split each pair's combined length at its best (every step of
        # the grid, not one step at a time: the information of a drag that
        # breaks loose late grows faster than linearly, and moving single
        # steps stalls there), until no pair improves.
        current = value(durations)
        improved = True
        while improved:
            improved = False
            for i in range(len(curves)):
                for j in range(i + 1, len(curves)):
                    total = durations[i] + durations[j]
                    low = max(curves[i].lower, total - curves[j].upper)
                    high = min(curves[i].upper, total - curves[j].lower)
                    steps = int(np.floor((high - durations[i]) / quantum + 1e-9))
                    back = int(np.floor((durations[i] - low) / quantum + 1e-9))
                    # The grid through the current split, and both ends.
                    splits = [
                        durations[i] + k * quantum for k in range(-back, steps + 1)
                    ]
                    best, best_value = durations, current
                    for split in [*splits, low, high]:
                        moved = list(durations)
                        moved[i] = split
                        moved[j] = total - split
                        trial = value(moved)
                        if trial < best_value - 1e-12 * max(abs(best_value), 1.0):
                            best, best_value = moved, trial
                    if best is not durations:
                        durations, current, improved = best, best_value, True
        return durations, current

    def top_up(durations):
        # What a start left of the budget (less than a step) goes where it
        # lowers the criterion most, as far as the bounds allow.
        durations = list(durations)
        left = budget - sum(durations)
        while left > 1e-12 * budget:
            trials = []
            for i, curve in enumerate(curves):
                give = min(left, curve.upper - durations[i])
                moved = list(durations)
                moved[i] += give
                trials.append(value(moved) if give > 1e-12 * budget else np.nan)
            if np.all(np.isnan(trials)):
                break
            best = int(np.nanargmin(trials))
            given = min(left, curves[best].upper - durations[best])
            durations[best] += given
            left -= given
        return durations

    def favouring(i):
        # Record i as long as the budget and its bound allow, the rest short.
        durations = [c.lower for c in curves]
        durations[i] = min(curves[i].upper, budget - sum(durations) + curves[i].lower)
        return durations

    def random_split(rng):
        # The budget over the lower bounds in random shares, capped.
        durations = [c.lower for c in curves]
        shares = rng.dirichlet(np.ones(len(curves))) * (budget - sum(durations))
        return [min(d + s, c.upper) for d, s, c in zip(durations, shares, curves)]

    # The information of a record can grow faster than linearly (a drag that
    # breaks loose late), so the criterion is not convex in the lengths and
    # the descent has local optima: it runs from many starts.
    rng = np.random.default_rng(0)
    starts = [greedy(), spread(), equal_split(curves, budget)]
    starts += [favouring(i) for i in range(len(curves))]
    starts += [random_split(rng) for _ in range(random_starts)]
    durations, _ = min(
        (exchange(top_up(start)) for start in starts), key=lambda r: r[1]
    )
    # Whole samples: a length is written to the TOML as a multiple of its
    # record's sample interval (the information above already counted
    # only whole samples).
    durations = [
        round(np.floor(d / c.sample_interval + 1e-9) * c.sample_interval, 12)
        for c, d in zip(curves, durations)
    ]
    equal = equal_split(curves, budget)
    return DurationResult(
        durations=tuple(float(d) for d in durations),
        criterion=float(value(durations, regularised=False)),
        equal_criterion=float(value(equal, regularised=False)),
        equal_durations=tuple(equal),
        quantum=float(quantum),
    )
