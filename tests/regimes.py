"""Drag records in every friction regime, from the independent SciPy Radau
reference (`helpers.drag_reference`, `helpers.linkage_reference`), for the
regime matrix (`test_regimes.py`, `benchmarks/fit_regimes.py`).

The rig is the stick-slip example's (a 1 kg block pulled through Table
26.1's 5 N/m spring; 20 s at 200 Hz; 10 um noise); the truths are other
than the example's, each within a factor 2 of Table 26.2, and the fits
start from Table 26.2. With sigma2 = 2 N s/m (known) the block slides on
once it has broken loose; with the chapter's 0.04 N s/m it stick-slips.
"""

from pathlib import Path

import numpy as np
from helpers import cached, drag_reference, linkage_reference

#: The regimes: drag speeds (m/s), the truth, the known sigma2 (N s/m) and
#: what the records determine.
REGIMES = {
    # Fs/(k*u) = 48 s and 24 s: neither run breaks loose in 20 s.
    "presliding": dict(
        speeds=(0.005, 0.01),
        truth=dict(sigma0=1.6e5, sigma1=200.0, Fs=1.2, Vs=0.015),
        sigma2=0.04,
    ),
    # The slow runs never break loose (52 s and 26 s to pull Fs); the fast
    # ones break loose at 5.4 s and 2.8 s and slide on.
    "presliding+sliding": dict(
        speeds=(0.005, 0.01, 0.05, 0.1),
        truth=dict(sigma0=6e4, sigma1=450.0, Fs=1.3, Vs=0.008),
        sigma2=2.0,
    ),
    "stick-slip": dict(
        speeds=(0.05, 0.1),
        truth=dict(sigma0=8e4, sigma1=400.0, Fs=1.6, Vs=0.008),
        sigma2=0.04,
    ),
    # Break loose within 2 s, then slide at 0.2 and 0.5 m/s.
    "sliding": dict(
        speeds=(0.2, 0.5),
        truth=dict(sigma0=1.2e5, sigma1=300.0, Fs=1.25, Vs=0.012),
        sigma2=2.0,
    ),
}

FITTED = ("sigma0", "sigma1", "Fs", "Vs")
DRAG_NOISE = 1e-5  # m
RELEASE_NOISE = 1e-6  # m
RELEASE_TIME = 0.3  # s


def write_regime(folder: Path, regime: str, release: bool = False) -> Path:
    """Write `regime`'s records (and one linkage release, 3 s at 1 kHz,
    where `release`) as CSV files and their `EXPERIMENTS.toml` under
    `folder`; return the TOML's path."""
    spec = REGIMES[regime]
    truth = spec["truth"]
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(sum(map(ord, regime)) + (1000 if release else 0))
    lines = ["[truth]"] + [f"{k} = {v!r}" for k, v in truth.items()]
    lines += ["[solver]", "rtol = 1e-8"]
    for u in spec["speeds"]:
        ts, ys = cached(
            drag_reference,
            model="lugre",
            duration=20.0,
            dt=5e-3,
            u=u,
            sigma2=spec["sigma2"],
            **truth,
        )
        name = f"drag_{u}"
        _write_csv(folder / f"{name}.csv", ts, ys[:, 0], DRAG_NOISE, rng)
        lines += [
            "[[experiment]]",
            f'name = "{name}"',
            'system = "drag"',
            f'data = "{name}.csv"',
            f"u = {u}",
            f"noise_sd = {DRAG_NOISE}",
            "[experiment.known]",
            f"sigma2 = {spec['sigma2']}",
        ]
    if release:
        ts, ys = cached(
            linkage_reference,
            release_time=RELEASE_TIME,
            model="lugre",
            duration=3.0,
            **truth,
        )
        _write_csv(folder / "release.csv", ts, ys[:, 0], RELEASE_NOISE, rng)
        lines += [
            "[[experiment]]",
            'name = "release"',
            'system = "linkage"',
            'data = "release.csv"',
            f"release_time = {RELEASE_TIME}",
            f"noise_sd = {RELEASE_NOISE}",
        ]
    path = folder / "EXPERIMENTS.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _write_csv(path: Path, t, x, noise, rng) -> None:
    noisy = x + noise * rng.standard_normal(len(t))
    rows = "\n".join(f"{float(a)!r},{float(b)!r}" for a, b in zip(t, noisy))
    path.write_text("t,x\n" + rows + "\n")
