"""Frequency analysis of the thesis's sections 3.2–3.3 and tables 3.2 / 6.1 / 6.2.

Amplitudes are in the signal's own unit: the one-sided spectrum of the mean-removed signal is scaled so that
a sine of amplitude A shows a peak of A (the thesis's tables give unscaled FFT magnitudes, which depend on the
record length). The cumulative spectrum is the cumulative RMS, sqrt(Σ A_k²/2), which by Parseval ends at the
signal's standard deviation, so two runs' curves show where in frequency their errors accumulate.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cosim.analysis.stats import Array


def amplitude_spectrum(x: Array, fs: float) -> tuple[Array, Array]:
    """(frequencies in Hz, one-sided amplitude) of ``x`` sampled at ``fs``, mean removed, DC set to 0."""
    x = np.asarray(x, dtype=float)
    n = x.size
    if n < 2:
        return np.zeros(1), np.zeros(1)
    spec = np.abs(np.fft.rfft(x - np.mean(x))) / n
    spec[1:] *= 2.0
    if n % 2 == 0:
        spec[-1] /= 2.0  # the Nyquist bin has no mirror image
    spec[0] = 0.0
    return np.asarray(np.fft.rfftfreq(n, 1.0 / fs), dtype=np.float64), spec


def dominant_frequency(freqs: Array, amp: Array) -> tuple[float, float]:
    """(frequency, amplitude) of the largest non-DC peak; (nan, 0) for a spectrum with no non-DC bin."""
    if amp.size < 2:
        return float("nan"), 0.0
    k = 1 + int(np.argmax(amp[1:]))
    return float(freqs[k]), float(amp[k])


def variance_spectrum(x: Array, fs: float) -> tuple[Array, Array]:
    """(frequencies, each bin's share of the variance): A²/2 per bin, A² at an even record's Nyquist bin."""
    freqs, amp = amplitude_spectrum(x, fs)
    power = amp**2 / 2.0
    if np.asarray(x).size % 2 == 0 and power.size > 1:
        power[-1] *= 2.0
    return freqs, power


def cumulative_rms(x: Array, fs: float) -> tuple[Array, Array]:
    """(frequencies, cumulative RMS up to each frequency); the last value is the signal's std (Parseval)."""
    freqs, power = variance_spectrum(x, fs)
    return freqs, np.asarray(np.sqrt(np.cumsum(power)), dtype=np.float64)


def spectrum_summary(x: Array, fs: float) -> dict[str, float]:
    """Dominant frequency and peak amplitude of one signal (one row of table 3.2)."""
    freqs, amp = amplitude_spectrum(x, fs)
    f, a = dominant_frequency(freqs, amp)
    return {"dominant_hz": f, "peak_amplitude": a}


def welch_segment(n: int, fs: float, seconds: float = 2.0) -> int:
    """Welch segment length: 2 s (0.5 Hz resolution, ~2 averages per 2 s of record, which keeps coherence
    estimates from the few-segment bias towards 1) where the record allows, never longer than it."""
    return int(max(8, min(n, round(seconds * fs))))


def cross_spectrum(x: Array, y: Array, fs: float) -> dict[str, Any]:
    """Cross-spectral density (Welch, Hann, 50 % overlap) and magnitude-squared coherence of two signals.

    |Pxy| says how strongly two errors co-vary at each frequency (fig. 3.11 / 3.12); coherence in [0, 1]
    normalises that by both auto-spectra, so 'strong' and 'weak' relationships are comparable across runs.
    """
    from scipy.signal import coherence, csd

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    nperseg = welch_segment(min(x.size, y.size), fs)
    f, pxy = csd(x, y, fs=fs, nperseg=nperseg, detrend="constant")
    with np.errstate(invalid="ignore", divide="ignore"):  # a constant signal has no coherence: 0, not a warning
        _, coh = coherence(x, y, fs=fs, nperseg=nperseg, detrend="constant")
    mag = np.abs(pxy)
    k = 1 + int(np.argmax(mag[1:])) if mag.size > 1 else 0
    coh = np.clip(np.nan_to_num(coh, nan=0.0), 0.0, 1.0)  # round-off can put it a hair above 1
    return {"f": f, "pxy": pxy, "coherence": coh, "peak_hz": float(f[k]), "peak_abs_pxy": float(mag[k]),
            "coherence_at_peak": float(coh[k]), "mean_coherence": float(np.mean(coh[1:])) if coh.size > 1 else 0.0,
            "segment_s": nperseg / fs}


def band_fraction(x: Array, fs: float, lo: float, hi: float) -> float:
    """Fraction of the signal's variance in [lo, hi) Hz (e.g. the thesis's 40–60 Hz angular-rate band)."""
    freqs, power = variance_spectrum(x, fs)
    total = float(np.sum(power))
    return float(np.sum(power[(freqs >= lo) & (freqs < hi)]) / total) if total > 0 else 0.0
