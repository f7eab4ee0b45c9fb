//! The posterior (module docs, point 2): the likelihood of a preflight's levels on the surrogate and its noise
//! model, and the sampler that explores it on the prior's box and summarises it as medians and intervals.
//!
//! The posterior can be multimodal or a long ridge where the precursors trade two faults; a quasi-random design
//! finds the likely regions and adaptive Metropolis chains from the best distinct ones sample them, with a fixed seed
//! so that the same preflight always gets the same estimate.

use super::noise::PreparedNoise;
use super::surrogate::design_row;
use super::{LevelEstimate, PlaneCorrection, INTERVAL_FLOOR, LEVEL_BOX_HIGH};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};
use std::borrow::Cow;

/// One posterior: the surrogate's prediction `coef * monomials(levels)` of the target `y`, residuals scaled by the
/// noise model's spread at the levels, then whitened.
///
/// Each of the ~10 000 evaluations of a chain is a few passes of multiply-adds into a scratch buffer, with no
/// allocation (see [`Likelihood::scratch`]).
pub(super) struct Likelihood<'a> {
    terms: &'a [[u8; 6]],
    /// `coef`, column-major: term `c`'s column is `a[c * k..(c + 1) * k]` (`k` precursors).
    a: Vec<f64>,
    y: Vec<f64>,
    noise: Cow<'a, PreparedNoise>,
    /// The relative model's grid correction of its mean, if any.
    pub(super) plane: Option<&'a PlaneCorrection>,
}

impl<'a> Likelihood<'a> {
    /// The likelihood of the levels given the scaled target `y`, with the mean `coef * design_row(levels)`.
    pub(super) fn new(
        terms: &'a [[u8; 6]],
        coef: &DMatrix<f64>,
        noise: Cow<'a, PreparedNoise>,
        y: &DVector<f64>,
    ) -> Self {
        Likelihood { terms, a: coef.as_slice().to_vec(), y: y.as_slice().to_vec(), noise, plane: None }
    }

    /// The residuals `y - prediction(l)` into `r`, the design row into `row`.
    fn residual(&self, l: &[f64; 6], row: &mut [f64], r: &mut [f64]) {
        let k = self.y.len();
        let warped = self.plane.map(|p| p.warp(l));
        design_row(self.terms, warped.as_ref().unwrap_or(l), row);
        r.copy_from_slice(&self.y);
        // Column by column: the inner loop runs over independent residuals, so it vectorises.
        for (&x, col) in row.iter().zip(self.a.chunks_exact(k)) {
            for (rj, aj) in r.iter_mut().zip(col) {
                *rj -= aj * x;
            }
        }
    }

    /// A buffer for [`Likelihood::log_lik`]: the design row, the residual, the log spreads.
    pub(super) fn scratch(&self) -> Vec<f64> {
        vec![0.0; self.terms.len() + 2 * self.y.len()]
    }

    /// Multivariate Student-t log-likelihood (nu = 4), scale `D(l) R D(l)` with `D(l)` the noise model's spreads:
    /// the surrogate's misfit is heavier-tailed than Gaussian where the physics turns sharply (a spool that starts to
    /// seize), and a Gaussian would be overconfident there.
    pub(super) fn log_lik(&self, l: &[f64; 6], scratch: &mut [f64]) -> f64 {
        const NU: f64 = 4.0;
        let k = self.y.len();
        let (row, rest) = scratch.split_at_mut(self.terms.len());
        let (r, ls) = rest.split_at_mut(k);
        self.residual(l, row, r);
        ls.fill(0.0);
        for (&pos, col) in self.noise.position.iter().zip(self.noise.g.chunks_exact(k)) {
            let x = row[pos];
            for (sj, gj) in ls.iter_mut().zip(col) {
                *sj += gj * x;
            }
        }
        let mut log_det = 0.0;
        for ((rj, sj), [lo, hi]) in r.iter_mut().zip(ls.iter()).zip(&self.noise.range) {
            let s = sj.clamp(*lo, *hi);
            log_det += s;
            *rj *= (-s).exp();
        }
        let mut m2 = 0.0;
        for (i, w) in self.noise.whiten.chunks_exact(k).enumerate() {
            let wi: f64 = w[..=i].iter().zip(&r[..=i]).map(|(a, b)| a * b).sum();
            m2 += wi * wi;
        }
        -0.5 * (NU + k as f64) * (1.0 + m2 / NU).ln() - log_det
    }
}

/// Halton radical inverse in base `b`.
fn halton(i: u64, b: u64) -> f64 {
    let (mut f, mut r, mut i) = (1.0, 0.0, i);
    while i > 0 {
        f /= b as f64;
        r += f * (i % b) as f64;
        i /= b;
    }
    r
}

/// Samples the posterior of `lik` and summarises it, intervals widened by `interval_scale`, the median clipped to 1
/// and the interval to [0, 1].
pub(super) fn posterior(lik: &Likelihood, interval_scale: &[f64; 6]) -> [LevelEstimate; 6] {
    let raw = posterior_raw(lik);
    let mut out = raw;
    for (d, o) in out.iter_mut().enumerate() {
        let c = interval_scale[d];
        let lo = o.level - c * (raw[d].level - raw[d].low + INTERVAL_FLOOR);
        let hi = o.level + c * (raw[d].high - raw[d].level + INTERVAL_FLOOR);
        o.level = o.level.min(1.0);
        o.low = lo.clamp(0.0, 1.0);
        o.high = hi.clamp(0.0, 1.0);
    }
    out
}

/// The posterior's median and 95 % credible interval, on the box [0, `LEVEL_BOX_HIGH`], neither widened nor
/// clipped.
pub(super) fn posterior_raw(lik: &Likelihood) -> [LevelEstimate; 6] {
    let mut scratch = lik.scratch();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(0xE57_1A7E);

    // Stage 1: a Halton design over the prior, plus the healthy corner.
    const PRIMES: [u64; 6] = [2, 3, 5, 7, 11, 13];
    let mut particles: Vec<([f64; 6], f64)> = (1..=2048u64)
        .map(|i| {
            let mut l = [0.0; 6];
            for d in 0..6 {
                l[d] = halton(i, PRIMES[d]) * LEVEL_BOX_HIGH;
            }
            l
        })
        .chain(std::iter::once([0.0; 6]))
        .map(|l| {
            let ll = lik.log_lik(&l, &mut scratch);
            (l, ll)
        })
        .collect();
    // Stage 2: adaptive random-walk Metropolis chains from the best distinct design points.
    particles.sort_by(|a, b| b.1.total_cmp(&a.1));
    let mut starts: Vec<[f64; 6]> = Vec::new();
    for (l, _) in &particles {
        if starts.iter().all(|s| (0..6).map(|d| (s[d] - l[d]).abs()).fold(0.0, f64::max) > 0.2) {
            starts.push(*l);
            if starts.len() == CHAINS {
                break;
            }
        }
    }
    let mut samples: Vec<[f64; 6]> = Vec::with_capacity(CHAINS * KEEP);
    for start in starts {
        chain(lik, start, &mut scratch, &mut rng, &mut samples);
    }
    tracing::debug!(samples = samples.len(), "posterior sample");
    posterior_summary(&samples)
}

/// Median and 2.5-97.5 % quantiles of posterior samples, per fault.
fn posterior_summary(samples: &[[f64; 6]]) -> [LevelEstimate; 6] {
    let mut out = [LevelEstimate { level: 0.0, low: 0.0, high: 1.0 }; 6];
    for (d, o) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = samples.iter().map(|l| l[d]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        *o = LevelEstimate { level: q(0.5), low: q(0.025), high: q(0.975) };
    }
    out
}

/// One adaptive Metropolis chain on the box [0, LEVEL_BOX_HIGH]^6 (reflecting proposals keep the proposal symmetric):
/// per-dimension step sizes follow the chain's own spread during burn-in, then stay fixed.
fn chain(lik: &Likelihood, start: [f64; 6], scratch: &mut [f64], rng: &mut impl Rng, out: &mut Vec<[f64; 6]>) {
    let mut x = start;
    let mut ll = lik.log_lik(&x, scratch);
    let mut sd = [0.05; 6];
    let mut scale = 1.0;
    let mut accepted = 0usize;
    let mut history: Vec<[f64; 6]> = Vec::with_capacity(BURN_IN);
    for it in 0..BURN_IN + KEEP * THIN {
        let mut prop = x;
        for d in 0..6 {
            let z: f64 = StandardNormal.sample(rng);
            let mut v = x[d] + scale * sd[d] * z;
            // Reflect into [0, LEVEL_BOX_HIGH].
            for _ in 0..4 {
                if v < 0.0 {
                    v = -v;
                } else if v > LEVEL_BOX_HIGH {
                    v = 2.0 * LEVEL_BOX_HIGH - v;
                } else {
                    break;
                }
            }
            prop[d] = v.clamp(0.0, LEVEL_BOX_HIGH);
        }
        let llp = lik.log_lik(&prop, scratch);
        if (rng.gen::<f64>()).ln() < llp - ll {
            x = prop;
            ll = llp;
            accepted += 1;
        }
        if it < BURN_IN {
            history.push(x);
            if (it + 1) % 100 == 0 {
                let rate = accepted as f64 / 100.0;
                accepted = 0;
                scale *= (rate - 0.25).exp();
                if it + 1 >= 300 {
                    let h = &history[history.len() / 2..];
                    for (d, s) in sd.iter_mut().enumerate() {
                        let m = h.iter().map(|p| p[d]).sum::<f64>() / h.len() as f64;
                        let v = h.iter().map(|p| (p[d] - m).powi(2)).sum::<f64>() / h.len() as f64;
                        *s = (2.4 / 6f64.sqrt() * v.sqrt()).clamp(0.003, 0.5);
                    }
                }
            }
        } else if (it - BURN_IN).is_multiple_of(THIN) {
            out.push(x);
        }
    }
}

/// Posterior sampling budget: chains, burn-in and kept samples per chain, thinning.
const CHAINS: usize = 3;
const BURN_IN: usize = 1200;
const KEEP: usize = 800;
const THIN: usize = 2;
