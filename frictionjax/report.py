"""The claims report: the chapter's section 4 claims checked against a sweep.

Pure functions of sweep rows (dicts with the keys of
`frictionjax.sweep.ROW_FIELDS`); they build text and touch no files. Each claim
gets a numeric test decided before looking at the data:

- "later", "longer": agrees where at least 90 % of the (release time, zeta)
  pairs that differ go the claimed way, disagrees where at most 10 % do,
  partly between; settling times within one 1 ms sample count as tied.
- "alike" before the zero crossing: first zero crossings within 5 ms.
- "about the same" amplitude: within 10 % wherever both models make a real
  excursion (both cross zero); partly where at least 90 % of those pairs are.
- "far more" cost: LuGre's steps at tr <= 0.2 s at least twice its median
  at the other release times, at least twice Coulomb's at the same tr, and
  a LuGre/Coulomb ratio there above its median (partly where only the
  first holds).
"""

import math
from dataclasses import dataclass

import numpy as np

AGREE_FRACTION = 0.9
ALIKE_S = 5e-3
SAME_AMPLITUDE = 0.10
FAR_MORE = 2.0
SHORT_RELEASE_S = 0.2
TIE_S = 1e-3


@dataclass(frozen=True)
class Claim:
    """One chapter claim and what a sweep found.

    Attributes:
        figures: the chapter figures it rests on, e.g. "26.9, 26.10".
        statement: the claim as the chapter makes it.
        finding: the numbers this sweep found, one sentence.
        verdict: "agrees", "disagrees", "partly" or "undetermined".
    """

    figures: str
    statement: str
    finding: str
    verdict: str


def _good(rows, model):
    return [r for r in rows if r["model"] == model and r["success"]]


def _pairs(rows, key):
    """(release_time, zeta, lugre value, coulomb value) where both are finite."""
    coulomb = {round(r["release_time"], 9): r[key] for r in _good(rows, "coulomb")}
    out = []
    for r in _good(rows, "lugre"):
        c = coulomb.get(round(r["release_time"], 9))
        if c is not None and math.isfinite(c) and math.isfinite(r[key]):
            out.append((r["release_time"], r["zeta"], r[key], c))
    return out


def _fraction_verdict(fraction):
    if fraction >= AGREE_FRACTION:
        return "agrees"
    # 1 - 0.9 is 0.09999999999999998 in binary: without the margin exactly
    # 10 % (1 of 10) would come out "partly".
    if fraction <= 1 - AGREE_FRACTION + 1e-12:
        return "disagrees"
    return "partly"


def _ms(seconds):
    return f"{1e3 * seconds:.1f} ms"


def _period_claim(rows):
    pairs = _pairs(rows, "period")
    statement = "LuGre has the longer period"
    if not pairs:
        return Claim("26.13", statement, "no pair with a period", "undetermined")
    diff = np.array([lg - c for (_, _, lg, c) in pairs])
    longer, shorter = int(np.sum(diff > 0)), int(np.sum(diff < 0))
    finding = (
        f"LuGre's period is longer in {longer} and shorter in "
        f"{shorter} of {len(pairs)} (tr, zeta) pairs; LuGre minus "
        f"Coulomb median {_ms(float(np.median(diff)))}, "
        f"range {_ms(float(diff.min()))} to {_ms(float(diff.max()))}"
    )
    # Of the pairs that differ, as for the settling times.
    fraction = longer / max(longer + shorter, 1)
    return Claim("26.13", statement, finding, _fraction_verdict(fraction))


def _later(pairs, tie):
    """(later, earlier, tied) counts of Coulomb against LuGre, and diffs."""
    diff = np.array([c - lg for (_, _, lg, c) in pairs])
    # One sample apart is a tie, though the difference of two sample times
    # may come out a few ulp above `tie`.
    margin = tie * (1 + 1e-9)
    later = int(np.sum(diff > margin))
    earlier = int(np.sum(diff < -margin))
    return later, earlier, diff.size - later - earlier, diff


def _settling_claim(rows):
    statement = "Coulomb settles later than LuGre"
    settle = _pairs(rows, "t_settle")
    after = _pairs(rows, "settle_after_zc")
    if not settle:
        return Claim("26.9, 26.10", statement, "no pair to compare", "undetermined")
    later, earlier, tied, diff = _later(settle, TIE_S)
    finding = (
        f"settling time: Coulomb later in {later}, earlier in {earlier}, within "
        f"{_ms(TIE_S)} in {tied} of {diff.size} (tr, zeta) pairs (median "
        f"{_ms(float(np.median(diff)))} later, range {_ms(float(diff.min()))} to "
        f"{_ms(float(diff.max()))})"
    )
    fractions = [later / max(later + earlier, 1)]
    if after:
        later2, earlier2, tied2, diff2 = _later(after, TIE_S)
        finding += (
            f"; settling after the zero crossing: later in {later2}, earlier in "
            f"{earlier2}, within {_ms(TIE_S)} in {tied2} of {diff2.size}"
        )
        fractions.append(later2 / max(later2 + earlier2, 1))
    return Claim("26.9, 26.10", statement, finding, _fraction_verdict(min(fractions)))


def _zero_crossing_claim(rows):
    pairs = _pairs(rows, "t_zc")
    statement = "Before the zero crossing LuGre and Coulomb behave alike"
    if not pairs:
        return Claim("26.11", statement, "no pair with a zero crossing", "undetermined")
    diff = np.array([abs(c - lg) for (_, _, lg, c) in pairs])
    worst = pairs[int(np.argmax(diff))]
    finding = (
        f"first zero crossings differ by at most {_ms(float(diff.max()))} "
        f"(tr = {worst[0]:.2f} s, zeta = {worst[1]:g}), median "
        f"{_ms(float(np.median(diff)))}; the test is {_ms(ALIKE_S)}"
    )
    verdict = "agrees" if diff.max() <= ALIKE_S else "disagrees"
    return Claim("26.11", statement, finding, verdict)


def _cost_claim(rows):
    statement = "LuGre costs far more at tr = 0.1 and 0.2 s"
    lugre = _good(rows, "lugre")
    coulomb = {round(r["release_time"], 9): r["steps"] for r in _good(rows, "coulomb")}
    short = [r for r in lugre if r["release_time"] <= SHORT_RELEASE_S + 1e-9]
    rest = [r for r in lugre if r["release_time"] > SHORT_RELEASE_S + 1e-9]
    if not short or not rest:
        return Claim(
            "26.12",
            statement,
            "the sweep lacks release times on both sides of 0.2 s",
            "undetermined",
        )
    short_steps = float(np.mean([r["steps"] for r in short]))
    rest_steps = float(np.median([r["steps"] for r in rest]))
    ratio_self = short_steps / rest_steps
    ratios = [
        r["steps"] / coulomb[k]
        for r in lugre
        if (k := round(r["release_time"], 9)) in coulomb and coulomb[k] > 0
    ]
    short_ratios = [
        r["steps"] / coulomb[k]
        for r in short
        if (k := round(r["release_time"], 9)) in coulomb and coulomb[k] > 0
    ]
    finding = (
        f"LuGre takes {short_steps:.0f} steps on average at tr <= 0.2 s, "
        f"{ratio_self:.1f} times its median ({rest_steps:.0f}) at the other "
        "release times"
    )
    verdict = "agrees" if ratio_self >= FAR_MORE else "disagrees"
    if short_ratios:
        coulomb_short = [v for k, v in coulomb.items() if k <= SHORT_RELEASE_S + 1e-9]
        coulomb_rest = [v for k, v in coulomb.items() if k > SHORT_RELEASE_S + 1e-9]
        if coulomb_short and coulomb_rest:
            own = np.mean(coulomb_short) / np.median(coulomb_rest)
            finding += f"; Coulomb's own ratio is {own:.1f}"
        finding += (
            f"; LuGre/Coulomb step ratio {np.mean(short_ratios):.1f} at tr <= 0.2 s "
            f"against a median of {np.median(ratios):.1f} over all release times"
        )
        penalty_grows = np.mean(short_ratios) > np.median(ratios)
        if verdict == "agrees" and (
            np.mean(short_ratios) < FAR_MORE or not penalty_grows
        ):
            verdict = "partly"
    return Claim("26.12", statement, finding, verdict)


def _amplitude_claim(rows):
    statement = "The maximum amplitude is about the same for LuGre and Coulomb"
    pairs = _pairs(rows, "max_amplitude")
    crossing = {(round(tr, 9), zeta) for (tr, zeta, lg, c) in _pairs(rows, "t_zc")}
    real = [p for p in pairs if (round(p[0], 9), p[1]) in crossing]
    if not real:
        return Claim(
            "26.14", statement, "no pair where both cross zero", "undetermined"
        )
    rel = np.array([abs(lg - c) / abs(c) for (_, _, lg, c) in real])
    worst = real[int(np.argmax(rel))]
    absolute = np.array([abs(lg - c) for (_, _, lg, c) in pairs])
    finding = (
        f"where both cross zero ({len(real)} of {len(pairs)} pairs) the maximum "
        f"displacements differ by at most {100 * rel.max():.1f} % (tr = "
        f"{worst[0]:.2f} s, zeta = {worst[1]:g}; {1e6 * abs(worst[2] - worst[3]):.0f}"
        f" um), median {100 * np.median(rel):.1f} %; over all pairs at most "
        f"{1e6 * absolute.max():.0f} um apart; the test is "
        f"{100 * SAME_AMPLITUDE:.0f} %"
    )
    verdict = "agrees" if rel.max() <= SAME_AMPLITUDE else "disagrees"
    if verdict == "disagrees" and np.mean(rel <= SAME_AMPLITUDE) >= AGREE_FRACTION:
        verdict = "partly"
    return Claim("26.14", statement, finding, verdict)


def evaluate_claims(rows: list[dict]) -> list[Claim]:
    """The five section 4 claims, each with this sweep's numbers and verdict."""
    return [
        _settling_claim(rows),
        _zero_crossing_claim(rows),
        _cost_claim(rows),
        _period_claim(rows),
        _amplitude_claim(rows),
    ]


def _failures(rows):
    failed = [r for r in rows if not r["success"]]
    if not failed:
        return "Every run finished (solver result 0)."
    listed = ", ".join(
        f"{r['model']} tr = {r['release_time']:.2f} s"
        + ("" if math.isnan(r["zeta"]) else f" zeta = {r['zeta']:g}")
        + f" (result {r['result']})"
        for r in failed
    )
    return (
        f"{len(failed)} of {len(rows)} runs failed and are left out of the "
        f"comparisons: {listed}."
    )


def render_report(
    rows: list[dict],
    *,
    claims: list[Claim] | None = None,
    solver: str = "",
    timing: dict | None = None,
    figures: dict[str, str] | None = None,
    command: str = "frictionjax reproduce",
) -> str:
    """The markdown of `report.md`.

    Args:
        rows: chapter sweep rows.
        claims: the evaluated claims (default `evaluate_claims(rows)`).
        solver: one line describing the integrator and tolerances.
        timing: e.g. `{"compile_s": ..., "run_s": ..., "runs": ...}`, s.
        figures: `{"Figure 26.9": "figure_26_9.png", ...}` to link.
        command: the command that produced the run.
    """
    if claims is None:
        claims = evaluate_claims(rows)
    models = sorted({r["model"] for r in rows})
    trs = sorted({r["release_time"] for r in rows})
    zetas = sorted({r["zeta"] for r in rows if not math.isnan(r["zeta"])})
    lines = [
        "# Release-time sweep: the chapter's claims checked",
        "",
        f"Produced by `{command}`. Linkage of Table 26.2 (spring sign corrected), "
        "linear release, 8 s horizon, metrics from 1 ms samples "
        "(see docs/metrics.md).",
        "",
        f"- runs: {len(rows)} ({', '.join(models)}); release times "
        f"{trs[0]:.2f}..{trs[-1]:.2f} s ({len(trs)} values)"
        + (f"; LuGre zeta {', '.join(f'{z:g}' for z in zetas)}" if zetas else ""),
    ]
    if solver:
        lines.append(f"- solver: {solver}")
    if timing:
        lines.append(
            "- sweep time: "
            + ", ".join(
                f"{k} {v:.1f} s" if isinstance(v, float) else f"{k} {v}"
                for k, v in timing.items()
            )
        )
    lines += ["- " + _failures(rows), "", "## Claims", ""]
    lines += [
        "| figures | the chapter claims | this run found | verdict |",
        "|---|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c.figures} | {c.statement} | {c.finding} | **{c.verdict}** |")
    lines += [
        "",
        "How each verdict is decided: orderings agree where at least "
        f"{100 * AGREE_FRACTION:.0f} % of the (tr, zeta) pairs that differ go the "
        f"claimed way (settling times within {_ms(TIE_S)}, one sample, are tied), "
        f"disagree where at most {100 * (1 - AGREE_FRACTION):.0f} % do, partly "
        f"between; zero crossings are alike within {_ms(ALIKE_S)}; amplitudes are "
        f"about the same within {100 * SAME_AMPLITUDE:.0f} % where both models "
        "cross zero (below that the mass sticks short of 0 and the maximum is a "
        f"few um either side of it); LuGre costs far more where its steps at tr <= "
        f"{SHORT_RELEASE_S:g} s are at least {FAR_MORE:g} times its median "
        f"elsewhere and {FAR_MORE:g} times Coulomb's, with a LuGre/Coulomb ratio "
        "above its median over all release times. Cost is counted in solver "
        "steps: it depends on the integrator, which is not the chapter's.",
        "",
        "## Per release time",
        "",
    ]
    header = [
        "tr (s)",
        "model",
        "t_settle (s)",
        "t_zc (s)",
        "settle after zc (s)",
        "period (ms)",
        "max x (mm)",
        "steps",
    ]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for tr in trs:
        for r in sorted(
            (r for r in rows if r["release_time"] == tr),
            key=lambda r: (r["model"] != "lugre", r["model"], r["zeta"]),
        ):
            label = r["model"] + ("" if math.isnan(r["zeta"]) else f" {r['zeta']:g}")
            if not r["success"]:
                lines.append(
                    f"| {tr:.2f} | {label} | failed (result {r['result']}) | | | | | |"
                )
                continue
            lines.append(
                f"| {tr:.2f} | {label} | {r['t_settle']:.3f} | {r['t_zc']:.4f} | "
                f"{r['settle_after_zc']:.3f} | {1e3 * r['period']:.2f} | "
                f"{1e3 * r['max_amplitude']:.3f} | {r['steps']} |"
            )
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"- [{name}]({path})" for name, path in figures.items()]
    return "\n".join(lines) + "\n"
