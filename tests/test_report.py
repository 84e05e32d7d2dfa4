"""The claims report's verdict rules on small hand-made sweep rows whose
verdicts are known: each rule on both sides of its threshold, at the
threshold, with ties and with failed runs left out; and the rendered report."""

import math

import numpy as np
import pytest

from frictionjax.report import evaluate_claims, render_report

NAN = math.nan
#: The sweep's 1 ms sample grid over 8 s: settling times are its values.
GRID = np.linspace(0.0, 8.0, 8001)


def row(model, release_time, zeta=NAN, **values):
    """One sweep row with plausible metrics; `values` override them."""
    out = {
        "model": model,
        "release_time": release_time,
        "zeta": zeta,
        "x_final": 0.0,
        "band": 8e-4,
        "t_settle": float(GRID[1500]),
        "t_zc": 0.3,
        "settle_after_zc": float(GRID[1500]) - 0.3,
        "period": 0.16,
        "max_amplitude": 5e-3,
        "steps": 1000,
        "accepted_steps": 900,
        "rejected_steps": 100,
        "rhs_evals": 8000,
        "wall_s": 0.1,
        "result": 0,
        "success": True,
    }
    out.update(values)
    return out


def paired(lugre_values, coulomb_values=None, release_time=0.5):
    """One LuGre row per dict of `lugre_values` (zetas 0.1, 0.2, ...) at one
    release time, and the Coulomb row there."""
    rows = [
        row("lugre", release_time, round(0.1 * (i + 1), 1), **values)
        for i, values in enumerate(lugre_values)
    ]
    return rows + [row("coulomb", release_time, **(coulomb_values or {}))]


def verdict(rows, figures):
    (claim,) = [c for c in evaluate_claims(rows) if c.figures == figures]
    return claim.verdict


# --- "Coulomb settles later than LuGre" (26.9, 26.10) -----------------------

SETTLING = "26.9, 26.10"
COULOMB_SETTLES = 3000  # sample index of the Coulomb row's settling time


def settling_rows(offsets):
    """LuGre rows settling `offsets` samples before Coulomb (negative: after);
    the time after the zero crossing moves with it."""
    t_coulomb = float(GRID[COULOMB_SETTLES])
    lugre = []
    for k in offsets:
        t = float(GRID[COULOMB_SETTLES - k])
        lugre.append({"t_settle": t, "settle_after_zc": t - 0.3})
    return paired(lugre, {"t_settle": t_coulomb, "settle_after_zc": t_coulomb - 0.3})


@pytest.mark.parametrize(
    "offsets, expected",
    [
        ([5] * 10, "agrees"),
        ([5] * 9 + [-5], "agrees"),  # 90 % later: the threshold
        ([5] * 8 + [-5] * 2, "partly"),
        ([5] * 2 + [-5] * 8, "partly"),
        ([5] + [-5] * 9, "disagrees"),  # 10 % later: the other threshold
        ([-5] * 10, "disagrees"),
        # Ties (within one sample) are left out of the fraction.
        ([5] * 9 + [1], "agrees"),
        ([5] * 8 + [1, -1], "agrees"),
        ([5] * 8 + [-1] * 5 + [-5], "partly"),
        # Two samples apart is no tie.
        ([2] * 9 + [-2], "agrees"),
        ([2] + [-2] * 9, "disagrees"),
        # No pair differs: nothing settles later.
        ([1, -1, 0, 1], "disagrees"),
    ],
)
def test_settling_fraction_of_pairs_that_differ(offsets, expected):
    assert verdict(settling_rows(offsets), SETTLING) == expected


def test_one_sample_is_a_tie_at_every_sample_of_the_grid():
    # One sample, 1 ms, comes out a few ulp above 1e-3 at about half the grid.
    rows = []
    for i, start in enumerate(range(200, 8000, 400)):
        tr = 0.1 * (i + 1)
        late, early = float(GRID[start + 1]), float(GRID[start])
        rows += [
            row("lugre", tr, 0.5, t_settle=early, settle_after_zc=early - 0.3),
            row("coulomb", tr, t_settle=late, settle_after_zc=late - 0.3),
        ]
    (claim,) = [c for c in evaluate_claims(rows) if c.figures == SETTLING]
    assert claim.verdict == "disagrees"
    assert "later in 0, earlier in 0, within 1.0 ms in 20 of 20" in claim.finding


def test_settling_takes_the_weaker_of_the_two_measures():
    # Coulomb's settling time is later in every pair, its settling after the
    # zero crossing in only 8 of 10: partly.
    t_coulomb = float(GRID[COULOMB_SETTLES])
    lugre = [
        {"t_settle": float(GRID[COULOMB_SETTLES - 5]), "settle_after_zc": 2.6}
        for _ in range(8)
    ]
    lugre += [
        {"t_settle": float(GRID[COULOMB_SETTLES - 5]), "settle_after_zc": 2.9}
    ] * 2
    rows = paired(lugre, {"t_settle": t_coulomb, "settle_after_zc": 2.7})
    assert verdict(rows, SETTLING) == "partly"


def test_settling_without_pairs_is_undetermined():
    rows = [row("lugre", 0.5, 0.5), row("coulomb", 1.0)]
    assert verdict(rows, SETTLING) == "undetermined"


# --- "Before the zero crossing both behave alike" (26.11) -------------------

ZERO_CROSSING = "26.11"


@pytest.mark.parametrize(
    "shifts, expected",
    [
        ([0.0, 1e-3, -2e-3], "agrees"),
        ([0.0, 5e-3 - 1e-9, -(5e-3 - 1e-9)], "agrees"),  # just inside 5 ms
        ([0.0, 5e-3 + 1e-9], "disagrees"),  # just outside
        ([0.0, -(5e-3 + 1e-9)], "disagrees"),
    ],
)
def test_zero_crossings_alike_within_5_ms(shifts, expected):
    rows = paired([{"t_zc": 0.25 + s} for s in shifts], {"t_zc": 0.25})
    assert verdict(rows, ZERO_CROSSING) == expected


def test_zero_crossing_pairs_need_both_crossings():
    # A LuGre run that never crosses zero (NaN) is no pair.
    rows = paired([{"t_zc": 0.25}, {"t_zc": NAN}], {"t_zc": 0.25})
    assert verdict(rows, ZERO_CROSSING) == "agrees"
    rows = paired([{"t_zc": NAN}], {"t_zc": 0.25})
    assert verdict(rows, ZERO_CROSSING) == "undetermined"


# --- "LuGre costs far more at tr = 0.1 and 0.2 s" (26.12) -------------------

COST = "26.12"
COST_RELEASE_TIMES = (0.1, 0.2, 0.5, 1.0, 2.0)


def cost_rows(lugre_short, lugre_rest, coulomb_short=None, coulomb_rest=None):
    """LuGre (zeta 0.5) and Coulomb steps at tr <= 0.2 s ('short') and above."""
    rows = []
    for tr in COST_RELEASE_TIMES:
        short = tr <= 0.2
        rows.append(row("lugre", tr, 0.5, steps=lugre_short if short else lugre_rest))
        coulomb = coulomb_short if short else coulomb_rest
        if coulomb is not None:
            rows.append(row("coulomb", tr, steps=coulomb))
    return rows


@pytest.mark.parametrize(
    "steps, expected",
    [
        ((4000, 1000, 1000, 1000), "agrees"),
        ((2000, 1000, 1000, 1000), "agrees"),  # twice its median: the threshold
        ((1999, 1000, 1000, 1000), "disagrees"),
        ((4000, 1000, None, None), "agrees"),  # no Coulomb: its own ratio only
        ((1999, 1000, None, None), "disagrees"),
        # Coulomb also slows down at short tr: LuGre/Coulomb there 1.6 < 2.
        ((4000, 1000, 2500, 500), "partly"),
        # LuGre/Coulomb exactly 2 at short tr, median of the ratios 1: agrees.
        ((4000, 1000, 2000, 1000), "agrees"),
        # The LuGre/Coulomb ratio does not grow at short tr (4 = its median).
        ((4000, 1000, 1000, 250), "partly"),
        # Only the second condition holds: disagrees, never partly.
        ((1500, 1000, 100, 1000), "disagrees"),
    ],
)
def test_cost_rule(steps, expected):
    assert verdict(cost_rows(*steps), COST) == expected


def test_cost_needs_release_times_on_both_sides_of_0_2_s():
    rows = [row("lugre", tr, 0.5, steps=4000) for tr in (0.1, 0.2)]
    assert verdict(rows, COST) == "undetermined"


# --- "LuGre has the longer period" (26.13) -----------------------------------

PERIOD = "26.13"


@pytest.mark.parametrize(
    "differences, expected",
    [
        ([1e-3] * 10, "agrees"),
        ([1e-3] * 9 + [-1e-3], "agrees"),  # 90 %: the threshold
        ([1e-3] * 8 + [-1e-3] * 2, "partly"),
        ([1e-3] + [-1e-3] * 9, "disagrees"),  # 10 %: the other threshold
        ([-1e-3] * 10, "disagrees"),
        # Equal periods are no pair that differs.
        ([1e-3] * 9 + [0.0] * 2, "agrees"),
        ([1e-3] * 8 + [-1e-3] * 2 + [0.0] * 3, "partly"),
    ],
)
def test_period_fraction_of_pairs_that_differ(differences, expected):
    coulomb = 0.16
    rows = paired([{"period": coulomb + d} for d in differences], {"period": coulomb})
    assert verdict(rows, PERIOD) == expected


def test_period_without_pairs_is_undetermined():
    rows = paired([{"period": NAN}] * 3, {"period": 0.16})
    assert verdict(rows, PERIOD) == "undetermined"


# --- "The maximum amplitude is about the same" (26.14) ----------------------

AMPLITUDE = "26.14"
#: Amplitudes in units of 2^-12 m (exact in binary): Coulomb's is 20, so 22 and
#: 18 are exactly 10 % off.
UNIT = 2.0**-12


@pytest.mark.parametrize(
    "lugre_units, expected",
    [
        ([20, 21, 19], "agrees"),
        ([22, 18, 20], "agrees"),  # exactly 10 %: the threshold
        ([20, 23], "disagrees"),
        ([20] * 9 + [24], "partly"),  # 90 % of the pairs within 10 %
        ([20] * 8 + [24, 16], "disagrees"),
    ],
)
def test_amplitude_within_10_percent(lugre_units, expected):
    rows = paired(
        [{"max_amplitude": n * UNIT} for n in lugre_units],
        {"max_amplitude": 20 * UNIT},
    )
    assert verdict(rows, AMPLITUDE) == expected


def test_amplitude_counts_only_pairs_where_both_cross_zero():
    # A LuGre run stuck short of zero (no crossing) at a tenth of Coulomb's
    # amplitude is no pair; without any crossing the claim is undetermined.
    rows = paired([{}, {"t_zc": NAN, "max_amplitude": 5e-4}], {"max_amplitude": 5e-3})
    assert verdict(rows, AMPLITUDE) == "agrees"
    rows = paired([{"t_zc": NAN}], {"t_zc": NAN})
    assert verdict(rows, AMPLITUDE) == "undetermined"


# --- failed runs and the rendered report --------------------------------------


def test_failed_runs_are_left_out_of_every_claim():
    good = settling_rows([5] * 10)
    failed = row(
        "lugre",
        0.5,
        0.9,
        t_settle=NAN,
        t_zc=NAN,
        settle_after_zc=NAN,
        period=NAN,
        max_amplitude=NAN,
        steps=200_000,
        result=8,
        success=False,
    )
    # A failed Coulomb row at the same release time would pair with every LuGre
    # row if it were used: here it has wild metrics.
    wild = row("coulomb", 0.5, t_settle=0.0, t_zc=9.0, period=9.0, success=False)
    with_failures = evaluate_claims(good + [failed, wild])
    assert [c.verdict for c in with_failures] == [
        c.verdict for c in evaluate_claims(good)
    ]


def test_report_shows_each_verdict_and_the_failed_runs():
    rows = settling_rows([5] * 9 + [-5]) + [
        row("lugre", 1.0, 0.5, steps=300),
        row("coulomb", 1.0, steps=300),
        row("lugre", 0.1, 0.5, steps=5000),
        row("coulomb", 0.1, steps=1000),
        row(
            "lugre",
            2.0,
            0.5,
            t_settle=NAN,
            t_zc=NAN,
            settle_after_zc=NAN,
            period=NAN,
            max_amplitude=NAN,
            result=8,
            success=False,
        ),
    ]
    claims = evaluate_claims(rows)
    assert [c.figures for c in claims] == [
        "26.9, 26.10",
        "26.11",
        "26.12",
        "26.13",
        "26.14",
    ]
    text = render_report(rows, solver="Rodas5P, rtol 1e-06")
    table = [line for line in text.splitlines() if line.startswith("| 26.")]
    assert len(table) == 5
    for line, claim in zip(table, claims):
        assert line.startswith(f"| {claim.figures} | {claim.statement} |")
        assert line.endswith(f"| **{claim.verdict}** |")
    assert claims[0].verdict == "agrees"
    assert "1 of 16 runs failed" in text and "lugre tr = 2.00 s zeta = 0.5" in text
    assert "| 2.00 | lugre 0.5 | failed (result 8) |" in text
    assert "- solver: Rodas5P, rtol 1e-06" in text
    everything_ran = render_report(rows[:-1])
    assert "Every run finished (solver result 0)." in everything_ran
