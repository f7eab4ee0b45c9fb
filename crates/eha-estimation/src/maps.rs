//! Failure maps (paper section 9): for a pair of faults (G1, G2), curves P = f(G1) parameterised by G2, one map per
//! precursor, from the detailed model over a grid; their usability; and the paper's map-intersection identification.

use crate::error::EstimationError;
use crate::precursors::{self, Precursors};
use crate::preflight::{self, PreflightTraces};
use eha_model::{Fault, FaultLevels, Params, Preflight, Tolerances};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// All 15 unordered pairs of the six faults, in canonical order.
pub fn all_pairs() -> Vec<(Fault, Fault)> {
    let mut v = Vec::new();
    for (i, a) in Fault::ALL.iter().enumerate() {
        for b in &Fault::ALL[i + 1..] {
            v.push((*a, *b));
        }
    }
    v
}

/// One pair's maps: `values[k][i][j]` is precursor `k` at G1 = `levels[i]`, G2 = `levels[j]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FailureMap {
    /// Fault on the x axis (public name).
    pub g1: String,
    /// Fault parameterising the curves (public name).
    pub g2: String,
    /// Grid levels, severity in [0, 1], shared by both axes.
    pub levels: Vec<f64>,
    /// Precursor values, `[precursor][g1 index][g2 index]`, dimensionless.
    pub values: Vec<Vec<Vec<f64>>>,
    /// Usability of each precursor's map, same order as `MapSet::precursors`.
    pub usability: Vec<Usability>,
    /// The independent usable maps chosen for identification, best first (indices into `MapSet::precursors`).
    pub chosen: Vec<usize>,
}

/// Whether one precursor's map can serve the map-intersection method, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Usability {
    /// Every curve P = f(G1) is monotonic (within the healthy scatter).
    pub monotonic_g1: bool,
    /// The curves do not intersect: P is monotonic in G2 at every G1 (within the healthy scatter).
    pub non_intersecting: bool,
    /// Largest variation between curves (max over G1 of the spread over G2), in units of the healthy scatter.
    pub separation_sigma: f64,
    /// Range of P over the map in units of the healthy scatter.
    pub range_sigma: f64,
    /// Usable: monotonic, non-intersecting, and moving at least 3 sigma along both axes.
    pub usable: bool,
}

/// Every pair's maps, with what they were built from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapSet {
    /// Format version of this structure (bumped on incompatible change).
    pub format: u32,
    /// Hash of the inputs (parameters, preflight, resolution, code version) the maps were built from.
    pub key: String,
    /// Precursor names, the order of `values`' first index.
    pub precursors: Vec<String>,
    /// Healthy-unit mean of each precursor (variability and noise).
    pub healthy_mean: Vec<f64>,
    /// Healthy-unit standard deviation of each precursor.
    pub healthy_sd: Vec<f64>,
    /// The 15 pairs.
    pub maps: Vec<FailureMap>,
}

/// Current [`MapSet::format`].
pub const MAP_FORMAT: u32 = 1;

/// Precursor names with their healthy-unit mean and standard deviation.
pub type Scatter = (Vec<String>, Vec<f64>, Vec<f64>);

/// Healthy-unit statistics (mean, sd) of each precursor over `n` units drawn from `seed`.
pub fn healthy_scatter(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    expected: &PreflightTraces,
    n: usize,
    seed: u64,
) -> Result<Scatter, EstimationError> {
    let runs: Vec<Precursors> = (0..n as u64)
        .into_par_iter()
        .map(|i| {
            let unit = nominal.with_variability(tol, seed.wrapping_add(i));
            let tr = preflight::run_unit(&unit, &FaultLevels::NONE, seed.wrapping_add(i), preflight)?;
            precursors::compute(&tr, expected)
        })
        .collect::<Result<_, _>>()?;
    let names = runs[0].names.clone();
    let k = names.len();
    let mean: Vec<f64> = (0..k).map(|j| runs.iter().map(|r| r.values[j]).sum::<f64>() / n as f64).collect();
    let sd: Vec<f64> = (0..k)
        .map(|j| {
            let v = runs.iter().map(|r| (r.values[j] - mean[j]).powi(2)).sum::<f64>() / (n as f64 - 1.0).max(1.0);
            v.sqrt().max(1e-9)
        })
        .collect();
    Ok((names, mean, sd))
}

/// The nominal unit the maps are drawn for: noise-free sensors (the curves are the deterministic physics; scatter
/// enters through the dispersion band).
pub fn map_unit(nominal: &Params) -> Params {
    let mut p = nominal.clone();
    p.lvdt_noise = 0.0;
    p.jack_noise = 0.0;
    p
}

/// Builds the maps of all 15 pairs on a `resolution` x `resolution` grid, on all cores; `progress` is called once
/// per finished simulation (from worker threads).
#[allow(clippy::too_many_arguments)]
pub fn build(
    nominal: &Params,
    tol: &Tolerances,
    preflight: &Preflight,
    resolution: usize,
    healthy_units: usize,
    key: String,
    progress: &(dyn Fn() + Sync),
) -> Result<MapSet, EstimationError> {
    if resolution < 3 {
        return Err(EstimationError::OutOfRange {
            field: "resolution".into(),
            value: resolution as f64,
            reason: "at least 3 grid levels".into(),
        });
    }
    let expected = preflight::run_monitor(nominal, preflight)?;
    let (names, healthy_mean, healthy_sd) = healthy_scatter(nominal, tol, preflight, &expected, healthy_units, 7_000)?;
    let levels: Vec<f64> = (0..resolution).map(|i| i as f64 / (resolution - 1) as f64).collect();
    let unit = map_unit(nominal);
    let pairs = all_pairs();
    let jobs: Vec<(usize, usize, usize)> = (0..pairs.len())
        .flat_map(|p| (0..resolution).flat_map(move |i| (0..resolution).map(move |j| (p, i, j))))
        .collect();
    let results: Vec<Vec<f64>> = jobs
        .par_iter()
        .map(|&(p, i, j)| {
            let (f1, f2) = pairs[p];
            let faults = FaultLevels::NONE.with(f1, levels[i])?.with(f2, levels[j])?;
            let tr = preflight::run_unit(&unit, &faults, 1, preflight)?;
            let v = precursors::compute(&tr, &expected)?.values;
            progress();
            Ok(v)
        })
        .collect::<Result<_, EstimationError>>()?;
    let k = names.len();
    let n = resolution;
    let maps = pairs
        .iter()
        .enumerate()
        .map(|(p, (f1, f2))| {
            let mut values = vec![vec![vec![0.0; n]; n]; k];
            for i in 0..n {
                for j in 0..n {
                    let r = &results[(p * n + i) * n + j];
                    for (kk, v) in r.iter().enumerate() {
                        values[kk][i][j] = *v;
                    }
                }
            }
            let usability: Vec<Usability> = (0..k).map(|kk| usability(&values[kk], healthy_sd[kk])).collect();
            let chosen = choose_independent(&values, &usability, &healthy_sd, 3);
            FailureMap {
                g1: f1.as_str().into(),
                g2: f2.as_str().into(),
                levels: levels.clone(),
                values,
                usability,
                chosen,
            }
        })
        .collect();
    Ok(MapSet { format: MAP_FORMAT, key, precursors: names, healthy_mean, healthy_sd, maps })
}

fn monotonic(v: impl Iterator<Item = f64> + Clone, tol: f64) -> bool {
    let xs: Vec<f64> = v.collect();
    let up = xs.windows(2).all(|w| w[1] >= w[0] - tol);
    let down = xs.windows(2).all(|w| w[1] <= w[0] + tol);
    up || down
}

/// Usability of one map (`m[i][j]`, G1 index i, G2 index j) given the healthy scatter `sd`.
pub fn usability(m: &[Vec<f64>], sd: f64) -> Usability {
    let n = m.len();
    let tol = 0.5 * sd;
    let monotonic_g1 = (0..n).all(|j| monotonic((0..n).map(|i| m[i][j]), tol));
    let non_intersecting = (0..n).all(|i| monotonic((0..n).map(|j| m[i][j]), tol));
    let spread = |it: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = it.collect();
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    let separation = (0..n).map(|i| spread(&mut (0..n).map(|j| m[i][j]))).fold(0.0, f64::max);
    let along_g1 = (0..n).map(|j| spread(&mut (0..n).map(|i| m[i][j]))).fold(0.0, f64::max);
    let range = spread(&mut m.iter().flatten().cloned());
    Usability {
        monotonic_g1,
        non_intersecting,
        separation_sigma: separation / sd,
        range_sigma: range / sd,
        usable: monotonic_g1 && non_intersecting && separation / sd >= 3.0 && along_g1 / sd >= 3.0,
    }
}

/// Mean gradient direction of a map, normalised by the healthy scatter: (dP/dG1, dP/dG2) per grid cell.
fn gradients(m: &[Vec<f64>], sd: f64) -> Vec<(f64, f64)> {
    let n = m.len();
    let mut g = Vec::new();
    for i in 0..n - 1 {
        for j in 0..n - 1 {
            g.push(((m[i + 1][j] - m[i][j]) / sd, (m[i][j + 1] - m[i][j]) / sd));
        }
    }
    g
}

/// Greedy choice of up to `max` usable maps, most separating first, each independent of those already chosen:
/// two maps are independent when their gradient directions differ (mean |cos| < 0.95 over the grid), so that their
/// iso-lines cross instead of running parallel.
fn choose_independent(values: &[Vec<Vec<f64>>], usab: &[Usability], sd: &[f64], max: usize) -> Vec<usize> {
    let mut candidates: Vec<usize> = (0..values.len()).filter(|k| usab[*k].usable).collect();
    candidates.sort_by(|a, b| usab[*b].separation_sigma.total_cmp(&usab[*a].separation_sigma));
    let mut chosen: Vec<usize> = Vec::new();
    for k in candidates {
        let gk = gradients(&values[k], sd[k]);
        let independent = chosen.iter().all(|c| {
            let gc = gradients(&values[*c], sd[*c]);
            let mut cos_sum = 0.0;
            let mut cnt = 0.0;
            for (a, b) in gk.iter().zip(&gc) {
                let na = (a.0 * a.0 + a.1 * a.1).sqrt();
                let nb = (b.0 * b.0 + b.1 * b.1).sqrt();
                if na > 1e-9 && nb > 1e-9 {
                    cos_sum += ((a.0 * b.0 + a.1 * b.1) / (na * nb)).abs();
                    cnt += 1.0;
                }
            }
            cnt == 0.0 || cos_sum / cnt < 0.95
        });
        if independent {
            chosen.push(k);
            if chosen.len() == max {
                break;
            }
        }
    }
    chosen
}

impl MapSet {
    /// The map of the pair (a, b) in either order, with a flag telling whether the axes are swapped.
    pub fn pair(&self, a: Fault, b: Fault) -> Option<(&FailureMap, bool)> {
        self.maps.iter().find_map(|m| {
            if m.g1 == a.as_str() && m.g2 == b.as_str() {
                Some((m, false))
            } else if m.g1 == b.as_str() && m.g2 == a.as_str() {
                Some((m, true))
            } else {
                None
            }
        })
    }
}

/// Result of the paper's map-intersection identification for one pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairEstimate {
    /// Point estimates (G1, G2), severity.
    pub level: (f64, f64),
    /// Intervals [low, high] for G1 and G2.
    pub interval: ((f64, f64), (f64, f64)),
    /// Names of the maps used, in the order they were applied.
    pub maps_used: Vec<String>,
    /// How many times the dispersion band had to be widened to find a non-empty region.
    pub widenings: u32,
}

/// Bilinear interpolation of a map at (g1, g2) on a uniform grid over [0, 1].
fn interp(m: &[Vec<f64>], g1: f64, g2: f64) -> f64 {
    let n = m.len() - 1;
    let x = (g1 * n as f64).clamp(0.0, n as f64);
    let y = (g2 * n as f64).clamp(0.0, n as f64);
    let (i, j) = ((x.floor() as usize).min(n - 1), (y.floor() as usize).min(n - 1));
    let (fx, fy) = (x - i as f64, y - j as f64);
    m[i][j] * (1.0 - fx) * (1.0 - fy)
        + m[i + 1][j] * fx * (1.0 - fy)
        + m[i][j + 1] * (1.0 - fx) * fy
        + m[i + 1][j + 1] * fx * fy
}

/// Width of the dispersion band of one map: `pct` of the largest variation between its curves (the paper's rule),
/// never less than `floor_sigma` healthy standard deviations (so that healthy scatter stays inside the band).
pub fn band(map: &FailureMap, k: usize, sd: f64, pct: f64, floor_sigma: f64) -> f64 {
    (pct * map.usability[k].separation_sigma * sd).max(floor_sigma * sd)
}

impl FailureMap {
    /// The paper's procedure: the measured P1 with its dispersion band gives a region of (G1, G2); it is narrowed on
    /// map 2, then map 3. Evaluated on a `fine` x `fine` grid interpolated from the map. `p` are the measured
    /// precursors in the order of `MapSet::precursors`.
    pub fn identify(
        &self,
        set: &MapSet,
        p: &[f64],
        pct: f64,
        floor_sigma: f64,
        fine: usize,
    ) -> Result<PairEstimate, EstimationError> {
        if self.chosen.is_empty() {
            return Err(EstimationError::Incompatible {
                what: "failure map",
                reason: format!("no usable map for the pair {} x {}", self.g1, self.g2),
            });
        }
        let grid: Vec<f64> = (0..fine).map(|i| i as f64 / (fine - 1) as f64).collect();
        let mut widen = 1.0;
        for widenings in 0..6 {
            let bands: Vec<f64> =
                self.chosen.iter().map(|&k| widen * band(self, k, set.healthy_sd[k], pct, floor_sigma)).collect();
            let mut region: Vec<(f64, f64, f64)> = Vec::new();
            for &g1 in &grid {
                for &g2 in &grid {
                    let mut cost = 0.0;
                    let inside = self.chosen.iter().zip(&bands).all(|(&k, b)| {
                        let r = (interp(&self.values[k], g1, g2) - p[k]) / b;
                        cost += r * r;
                        r.abs() <= 1.0
                    });
                    if inside {
                        region.push((g1, g2, cost));
                    }
                }
            }
            if !region.is_empty() {
                let best = region.iter().min_by(|a, b| a.2.total_cmp(&b.2)).unwrap();
                let lo1 = region.iter().map(|r| r.0).fold(1.0, f64::min);
                let hi1 = region.iter().map(|r| r.0).fold(0.0, f64::max);
                let lo2 = region.iter().map(|r| r.1).fold(1.0, f64::min);
                let hi2 = region.iter().map(|r| r.1).fold(0.0, f64::max);
                return Ok(PairEstimate {
                    level: (best.0, best.1),
                    interval: ((lo1, hi1), (lo2, hi2)),
                    maps_used: self.chosen.iter().map(|&k| set.precursors[k].clone()).collect(),
                    widenings,
                });
            }
            widen *= 1.5;
        }
        // Inconsistent with every point of the map: say so with the widest interval.
        Ok(PairEstimate {
            level: (0.5, 0.5),
            interval: ((0.0, 1.0), (0.0, 1.0)),
            maps_used: self.chosen.iter().map(|&k| set.precursors[k].clone()).collect(),
            widenings: 6,
        })
    }
}
