//! Failure precursors computed from preflight responses (paper section 8). Pure functions on sampled signals.
//!
//! - [`correlation_coefficient`]: eq. (1), `C = int x_T x_M dt / int x_T^2 dt`, actual vs monitoring model;
//! - [`correlation_function`]: eq. (2), `E(tau) = 1/T int x_T(t + tau) y(t) dt`, `tau = pi/(2 omega)`, spool LVDT vs
//!   jack position on the open-loop current sine;
//! - [`Spectrum`]: the one-sided amplitude spectrum (realfft) and band energies, for the FFT spectral analysis of
//!   the step response.
//!
//! All signals are uniformly sampled with step `dt` s; integrals are rectangle sums (the ratios of eq. 1 are
//! independent of `dt`).

use realfft::RealFftPlanner;
use thiserror::Error;

/// Why a precursor could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum DspError {
    /// Two signals that must be sampled together have different lengths.
    #[error("signals `{what}` have different lengths ({a} and {b} samples)")]
    LengthMismatch {
        /// Which signals.
        what: &'static str,
        /// First length.
        a: usize,
        /// Second length.
        b: usize,
    },
    /// The signal is too short for the computation (e.g. shorter than the lag tau).
    #[error("signal `{what}` too short: {len} samples, need at least {needed}")]
    TooShort {
        /// Which signal.
        what: &'static str,
        /// Its length.
        len: usize,
        /// The minimum.
        needed: usize,
    },
    /// The denominator of eq. (1) is zero: the actual response did not move.
    #[error("signal `{what}` has zero energy")]
    ZeroEnergy {
        /// Which signal.
        what: &'static str,
    },
    /// A non-finite sample or parameter.
    #[error("`{what}` is not finite or not positive")]
    NonFinite {
        /// Which value.
        what: &'static str,
    },
}

fn check_finite(what: &'static str, x: &[f64]) -> Result<(), DspError> {
    if x.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(DspError::NonFinite { what })
    }
}

/// Paper eq. (1): `C = int x_T x_M dt / int x_T^2 dt`, `x_T` the observed (actual) response, `x_M` the theoretical
/// (monitoring-model) one. 1 when they coincide; > 1 when the actual response is smaller than expected.
pub fn correlation_coefficient(x_t: &[f64], x_m: &[f64]) -> Result<f64, DspError> {
    if x_t.len() != x_m.len() {
        return Err(DspError::LengthMismatch { what: "x_T, x_M", a: x_t.len(), b: x_m.len() });
    }
    check_finite("x_T", x_t)?;
    check_finite("x_M", x_m)?;
    let num: f64 = x_t.iter().zip(x_m).map(|(a, b)| a * b).sum();
    let den: f64 = x_t.iter().map(|a| a * a).sum();
    if den == 0.0 {
        return Err(DspError::ZeroEnergy { what: "x_T" });
    }
    Ok(num / den)
}

/// Paper eq. (2): `E(tau) = 1/T int_0^T x_T(t + tau) y(t) dt` with `tau = pi/(2 omega) = 1/(4 f)`, `x_T` the spool
/// LVDT position, `y` the jack position, on an open-loop current sine of `frequency` Hz; unit m^2.
///
/// `T` is the record length minus `tau`, so that `x_T(t + tau)` stays inside the record. The record should cover
/// whole periods of the excitation.
pub fn correlation_function(x_t: &[f64], y: &[f64], dt: f64, frequency: f64) -> Result<f64, DspError> {
    if x_t.len() != y.len() {
        return Err(DspError::LengthMismatch { what: "x_T, y", a: x_t.len(), b: y.len() });
    }
    if !(dt > 0.0 && dt.is_finite()) {
        return Err(DspError::NonFinite { what: "dt" });
    }
    if !(frequency > 0.0 && frequency.is_finite()) {
        return Err(DspError::NonFinite { what: "frequency" });
    }
    check_finite("x_T", x_t)?;
    check_finite("y", y)?;
    // Compared before the cast: a tiny frequency or step gives a lag beyond any usize, where the saturating cast
    // would make `lag + 2` overflow.
    let lag = (1.0 / (4.0 * frequency) / dt).round();
    let fits = lag + 2.0 <= x_t.len() as f64;
    if !fits {
        return Err(DspError::TooShort { what: "x_T", len: x_t.len(), needed: (lag as usize).saturating_add(2) });
    }
    let lag = lag as usize;
    let n = x_t.len() - lag;
    Ok((0..n).map(|i| x_t[i + lag] * y[i]).sum::<f64>() / n as f64)
}

/// One-sided amplitude spectrum of a real signal.
#[derive(Debug, Clone, PartialEq)]
pub struct Spectrum {
    /// Frequency resolution, Hz.
    pub df: f64,
    /// Amplitude per bin (signal unit), bin `k` at `k*df` Hz.
    pub amplitude: Vec<f64>,
}

impl Spectrum {
    /// The amplitude spectrum of `x` sampled every `dt` s, with the mean removed and no window: the step responses
    /// analysed here are transients that decay inside the record, for which a window would only blur the modes.
    /// Zero-padded to the next power of two.
    pub fn of(x: &[f64], dt: f64) -> Result<Self, DspError> {
        if x.len() < 8 {
            return Err(DspError::TooShort { what: "x", len: x.len(), needed: 8 });
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(DspError::NonFinite { what: "dt" });
        }
        check_finite("x", x)?;
        let n = x.len().next_power_of_two();
        let mean = x.iter().sum::<f64>() / x.len() as f64;
        let mut input: Vec<f64> = x.iter().map(|v| v - mean).collect();
        input.resize(n, 0.0);
        let fft = RealFftPlanner::<f64>::new().plan_fft_forward(n);
        let mut out = fft.make_output_vec();
        fft.process(&mut input, &mut out).expect("buffer sizes come from the plan");
        let scale = 2.0 / x.len() as f64;
        Ok(Spectrum { df: 1.0 / (n as f64 * dt), amplitude: out.iter().map(|c| c.norm() * scale).collect() })
    }

    /// Energy (sum of squared amplitudes) of the bins in `[lo, hi)` Hz.
    pub fn band_energy(&self, lo: f64, hi: f64) -> f64 {
        self.amplitude
            .iter()
            .enumerate()
            .filter(|(k, _)| {
                let f = *k as f64 * self.df;
                f >= lo && f < hi
            })
            .map(|(_, a)| a * a)
            .sum()
    }

    /// Frequency of the largest amplitude above `lo` Hz, Hz.
    pub fn peak_frequency(&self, lo: f64) -> f64 {
        let k0 = (lo / self.df).ceil() as usize;
        let (k, _) = self.amplitude.iter().enumerate().skip(k0.max(1)).fold((k0, f64::MIN), |best, (k, a)| {
            if *a > best.1 {
                (k, *a)
            } else {
                best
            }
        });
        k as f64 * self.df
    }

    /// Relative spectral distance to `reference` over `[lo, hi)` Hz:
    /// `sqrt(sum (|A| - |R|)^2 / sum |R|^2)`, dimensionless; both spectra must have the same bins.
    pub fn distance(&self, reference: &Spectrum, lo: f64, hi: f64) -> Result<f64, DspError> {
        if self.amplitude.len() != reference.amplitude.len() {
            return Err(DspError::LengthMismatch {
                what: "spectra",
                a: self.amplitude.len(),
                b: reference.amplitude.len(),
            });
        }
        let (mut num, mut den) = (0.0, 0.0);
        for (k, (a, r)) in self.amplitude.iter().zip(&reference.amplitude).enumerate() {
            let f = k as f64 * self.df;
            if f >= lo && f < hi {
                num += (a - r) * (a - r);
                den += r * r;
            }
        }
        if den == 0.0 {
            return Err(DspError::ZeroEnergy { what: "reference spectrum" });
        }
        Ok((num / den).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn correlation_coefficient_of_scaled_signals_is_the_inverse_scale() {
        let m: Vec<f64> = (0..100).map(|i| (i as f64 * 0.1).sin() + 1.0).collect();
        let t: Vec<f64> = m.iter().map(|v| 0.5 * v).collect();
        assert!((correlation_coefficient(&m, &m).unwrap() - 1.0).abs() < 1e-12);
        assert!((correlation_coefficient(&t, &m).unwrap() - 2.0).abs() < 1e-12);
        assert!(matches!(correlation_coefficient(&[0.0; 4], &[1.0; 4]), Err(DspError::ZeroEnergy { .. })));
        assert!(matches!(correlation_coefficient(&[1.0; 4], &[1.0; 3]), Err(DspError::LengthMismatch { .. })));
    }

    #[test]
    fn correlation_function_of_a_sine_and_its_lagging_integral() {
        // x = A sin(wt), y = -B cos(wt) (a position lagging a velocity ~ x): x(t + tau) = A cos(wt), so
        // E = -A*B/2 over whole periods.
        let (f, dt) = (5.0, 1e-4);
        let n = (2.0 / f / dt) as usize + (0.25 / f / dt) as usize;
        let x: Vec<f64> = (0..n).map(|i| 2.0 * (TAU * f * i as f64 * dt).sin()).collect();
        let y: Vec<f64> = (0..n).map(|i| -3.0 * (TAU * f * i as f64 * dt).cos()).collect();
        let e = correlation_function(&x, &y, dt, f).unwrap();
        assert!((e + 3.0).abs() < 1e-3, "E = {e}");
        assert!(matches!(correlation_function(&x[..10], &y[..10], dt, f), Err(DspError::TooShort { .. })));
    }

    #[test]
    fn correlation_function_with_a_lag_beyond_any_length_is_too_short_not_an_overflow() {
        let x = [1.0; 16];
        for (dt, f) in [(1e-4, 1e-30), (1e-4, f64::MIN_POSITIVE), (1e-320, 5.0), (f64::MIN_POSITIVE, 1e-300)] {
            assert!(
                matches!(correlation_function(&x, &x, dt, f), Err(DspError::TooShort { needed, .. }) if needed > 16),
                "dt {dt}, f {f}"
            );
        }
        // A lag of zero (a frequency so high that 1/(4f) rounds to no sample) still correlates the samples in place.
        assert_eq!(correlation_function(&x, &x, 1e-4, 1e300), Ok(1.0));
    }

    #[test]
    fn spectrum_finds_a_tone_and_its_amplitude() {
        let dt = 1.0 / 1024.0;
        let x: Vec<f64> = (0..1024).map(|i| 0.7 * (TAU * 64.0 * i as f64 * dt).sin()).collect();
        let s = Spectrum::of(&x, dt).unwrap();
        assert_eq!(s.df, 1.0);
        assert_eq!(s.peak_frequency(1.0), 64.0);
        assert!((s.amplitude[64] - 0.7).abs() < 1e-9);
        assert!((s.band_energy(60.0, 70.0) - 0.49).abs() < 1e-9);
        assert!(s.distance(&s, 0.0, 500.0).unwrap() < 1e-15);
    }
}
