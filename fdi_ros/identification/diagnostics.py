"""Fit-quality tests of an identified predictor, as an identification textbook states them.

- **Whiteness of the innovations** (Ljung, *System Identification*, §16.6; Box–Jenkins): the
  normalised autocorrelation ``ρ(τ) = Σ ε_k ε_{k+τ} / Σ ε_k²`` of each output's normalised
  innovation for lags 1…M; for a white sequence of N samples ρ(τ) is approximately
  N(0, 1/N), so the 95 % band is ±1.96/√N and about 5 % of lags fall outside it. The
  portmanteau (Ljung–Box) statistic ``Q = N(N+2) Σ ρ(τ)²/(N−τ)`` is compared with χ²(M).
- **NIS consistency** (Bar-Shalom, *Estimation with Applications*, §5.4): the mean of
  ``NIS_k = r_kᵀ S_k⁻¹ r_k`` over N samples of a consistent filter with m outputs lies in
  the two-sided 95 % band of χ²(N·m)/N.

Both are computed on the innovations of the identified model's predictor
(:mod:`.predictor`) on the recordings it was fitted to or on held-out ones.
"""
from __future__ import annotations

import numpy as np
from scipy import stats


def autocorrelation(e: np.ndarray, max_lag: int) -> np.ndarray:
    e = np.asarray(e, float) - np.mean(e)
    n = len(e)
    f = np.fft.rfft(e, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[: max_lag + 1]
    return ac[1:] / ac[0]


def whiteness(e: np.ndarray, max_lag: int = 25) -> dict:
    """Autocorrelation test of one normalised innovation sequence."""
    n = len(e)
    rho = autocorrelation(e, max_lag)
    band = 1.96 / np.sqrt(n)
    out = np.abs(rho) > band
    lags = np.arange(1, max_lag + 1)
    Q = float(n * (n + 2) * np.sum(rho ** 2 / (n - lags)))
    return {"lags": max_lag, "band": float(band), "rho": rho,
            "fraction_outside": float(out.mean()), "max_abs_rho": float(np.abs(rho).max()),
            "ljung_box_Q": Q, "ljung_box_p": float(stats.chi2.sf(Q, max_lag)),
            "white": bool(out.mean() <= 0.05 + 1.96 * np.sqrt(0.05 * 0.95 / max_lag))}


def nis_band(nis: np.ndarray, m: int = 2, level: float = 0.95) -> dict:
    n = len(nis)
    lo = stats.chi2.ppf((1 - level) / 2, n * m) / n
    hi = stats.chi2.ppf(1 - (1 - level) / 2, n * m) / n
    mean = float(np.mean(nis))
    return {"mean": mean, "band": (float(lo), float(hi)), "expected": m, "inside": bool(lo <= mean <= hi)}


def normalised(inn: np.ndarray, S3: np.ndarray) -> np.ndarray:
    """Per-output normalised innovations ``r_i / sqrt(S_ii)`` (K, 2)."""
    return np.stack([inn[:, 0] / np.sqrt(S3[:, 0]), inn[:, 1] / np.sqrt(S3[:, 2])], axis=1)


def effective_samples(x: np.ndarray, max_lag: int = 200) -> float:
    """Effective number of independent samples of a stationary sequence,
    ``n / (1 + 2 Σ ρ(τ))`` with the sum over the initial positive autocorrelations
    (Geyer's initial-positive-sequence rule)."""
    x = np.asarray(x, float)
    n = len(x)
    if n < 3 or not np.std(x) > 0:
        return float(n)
    rho = autocorrelation(x, min(max_lag, n - 2))
    s = 0.0
    for r in rho:
        if r <= 0:
            break
        s += r
    return float(n / (1.0 + 2.0 * s))
