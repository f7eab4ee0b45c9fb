//! The identification campaign across the operating envelope (`eha evaluate --conditions`): healthy units and
//! fault cases (random pairs, random six-fault combinations) checked at an oil temperature and a supply drawn
//! uniformly over the envelope of `configs/conditions.toml`, scored per band of temperature and of supply, against
//! the population and against each unit's own baseline taken at `baseline_temperature_c`.
//!
//! Each check is what the nodes do: the plant runs at the true conditions, its sensors read them with their stated
//! accuracy, the monitoring model runs at what they read and the estimate is told it (or, with
//! `monitor_at_reference`, the monitoring model at the reference conditions and the estimate told nothing, as the
//! product did before it knew the conditions: the figure that shows what ignoring them costs).

use crate::CampaignError;
use eha_estimation::alerts::{Alert, AlertThresholds};
use eha_estimation::estimator::{check_at_conditions, At, Estimator, Reference};
use eha_estimation::{identify_at, precursors, preflight, Identification};
use eha_model::{Conditions, Fault, FaultLevels, Operating, Params, Preflight, Tolerances};
use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde_json::{json, Map, Value};
use std::io::Write;

/// What the campaign simulates (the `eha evaluate --conditions` options).
#[derive(Debug, Clone, PartialEq)]
pub struct ConditionsCampaign {
    /// Faulty cases, half random pairs, half random six-fault combinations.
    pub cases: usize,
    /// Healthy units.
    pub healthy: usize,
    /// Seed of the campaign (units, faults, conditions, noise).
    pub seed: u64,
    /// Every check at this oil temperature, °C, instead of drawn over the envelope.
    pub oil_temperature_c: Option<f64>,
    /// The oil temperature of each unit's baseline (its acceptance preflight), °C.
    pub baseline_temperature_c: f64,
    /// The monitoring model at the reference conditions instead of the measured ones.
    pub monitor_at_reference: bool,
}

/// Width of a temperature band of the report, K.
pub const BAND_K: f64 = 20.0;

#[derive(Clone, Copy, PartialEq)]
enum Kind {
    Pair(Fault, Fault),
    Six,
    Healthy,
}

struct Outcome {
    /// Time of the identification against the population, ms.
    ms: f64,
    kind: Kind,
    truth: [f64; 6],
    /// The true conditions of the check.
    at: Conditions,
    population: Identification,
    baseline: Option<Identification>,
}

/// The precursors of `unit` with `faults` checked at the true conditions `at`, and the conditions the estimate is
/// told: what the sensors read (the monitoring model runs there), or nothing with `monitor_at_reference` (the
/// monitoring model at the reference, the estimate told nothing: the product before it knew the conditions).
#[allow(clippy::too_many_arguments)]
fn check(
    o: &Operating,
    nominal: &Params,
    pf: &Preflight,
    unit: &Params,
    faults: &FaultLevels,
    at: &Conditions,
    seed: u64,
    monitor_at_reference: bool,
) -> Result<(precursors::Precursors, Option<Conditions>), CampaignError> {
    if monitor_at_reference {
        let traces = preflight::run_unit(&o.params_at(unit, at)?, faults, seed, pf)?;
        let expected = preflight::run_monitor(nominal, pf)?;
        return Ok((precursors::compute(&traces, &expected)?, None));
    }
    let (p, read) = check_at_conditions(o, nominal, unit, faults, at, seed, pf)?;
    Ok((p, Some(read)))
}

/// Runs the campaign on all cores; `tick` is called once per unit done.
pub fn run(c: &ConditionsCampaign, est: &Estimator, tick: &(dyn Fn() + Sync)) -> Result<Value, CampaignError> {
    if c.cases < 2 && c.healthy == 0 {
        return Err(CampaignError::Option { option: "--cases", reason: "nothing to evaluate".into() });
    }
    let o = Operating::default();
    let env = o.envelope;
    if let Some(t) = c.oil_temperature_c {
        Conditions { oil_temperature_c: t, supply_ratio: 1.0 }.validate()?;
    }
    let nominal = Params::nominal();
    let pf = Preflight::default();
    let pairs = eha_estimation::maps::all_pairs();
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(c.seed ^ 0xC0D1_7105);
    let mut jobs = Vec::new();
    for i in 0..c.cases + c.healthy {
        let mut truth = [0.0; 6];
        let kind = if i >= c.cases {
            Kind::Healthy
        } else if i % 2 == 0 {
            let (a, b) = pairs[rng.gen_range(0..pairs.len())];
            truth[a.index()] = rng.gen();
            truth[b.index()] = rng.gen();
            Kind::Pair(a, b)
        } else {
            truth.iter_mut().for_each(|t| *t = rng.gen());
            Kind::Six
        };
        let at = Conditions {
            oil_temperature_c: c
                .oil_temperature_c
                .unwrap_or_else(|| rng.gen_range(env.oil_temperature_min_c..=env.oil_temperature_max_c)),
            supply_ratio: rng.gen_range(env.supply_min..=env.supply_max),
        };
        jobs.push((kind, truth, at, rng.gen::<u64>()));
    }
    let base_at = Conditions { oil_temperature_c: c.baseline_temperature_c, supply_ratio: 1.0 };
    base_at.validate()?;
    let outcomes: Vec<Outcome> = jobs
        .par_iter()
        .map(|(kind, truth, at, seed)| {
            let unit = nominal.with_variability(&Tolerances::default(), *seed);
            let faults = FaultLevels::from_array(*truth)?;
            let (p, read) = check(&o, &nominal, &pf, &unit, &faults, at, *seed, c.monitor_at_reference)?;
            let th = AlertThresholds::default();
            let told = read.map(|check| At { check, baseline: None });
            let t0 = std::time::Instant::now();
            let population = identify_at(est, &th, &p, None, told.as_ref())?;
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let baseline = if est.has_relative() {
                let noise = seed ^ 0xACCE_97ED;
                let (b, read_b) =
                    check(&o, &nominal, &pf, &unit, &FaultLevels::NONE, &base_at, noise, c.monitor_at_reference)?;
                let told = read.map(|check| At { check, baseline: read_b });
                Some(identify_at(est, &th, &p, Some(&b), told.as_ref())?)
            } else {
                None
            };
            tick();
            Ok(Outcome { ms, kind: *kind, truth: *truth, at: *at, population, baseline })
        })
        .collect::<Result<_, CampaignError>>()?;
    Ok(summarise(c, &o, est, &outcomes))
}

#[derive(Default, Clone)]
struct Band {
    healthy: usize,
    advisory: usize,
    caution: usize,
    pairs: (usize, usize, usize),
    six: (usize, usize, usize),
}

impl Band {
    fn add(&mut self, est: &Estimator, reference: Reference, o: &Outcome, id: &Identification) {
        let score = |acc: &mut (usize, usize, usize), f: Fault, tol: f64| {
            let e = id.estimate[f.index()];
            let t = o.truth[f.index()];
            acc.0 += 1;
            acc.1 += usize::from((e.level - t).abs() <= tol);
            acc.2 += usize::from(e.low <= t && t <= e.high);
        };
        match o.kind {
            Kind::Healthy => {
                self.healthy += 1;
                self.advisory += usize::from(id.alert == Alert::Advisory);
                self.caution += usize::from(id.alert >= Alert::Caution);
            }
            Kind::Pair(a, b) => {
                for f in [a, b].into_iter().filter(|f| est.identifiable_with(*f, reference)) {
                    score(&mut self.pairs, f, 0.1);
                }
            }
            Kind::Six => {
                for f in Fault::ALL.into_iter().filter(|f| est.identifiable_with(*f, reference)) {
                    score(&mut self.six, f, 0.15);
                }
            }
        }
    }

    fn json(&self) -> Value {
        let frac = |k: usize, n: usize| if n == 0 { Value::Null } else { json!(k as f64 / n as f64) };
        json!({
            "healthy": self.healthy,
            "healthy_advisory": frac(self.advisory, self.healthy),
            "healthy_caution_or_warning": frac(self.caution, self.healthy),
            "pairs_n": self.pairs.0,
            "pairs_within_0.1": frac(self.pairs.1, self.pairs.0),
            "pairs_coverage": frac(self.pairs.2, self.pairs.0),
            "six_n": self.six.0,
            "six_within_0.15": frac(self.six.1, self.six.0),
            "six_coverage": frac(self.six.2, self.six.0),
        })
    }
}

fn summarise(c: &ConditionsCampaign, o: &Operating, est: &Estimator, outcomes: &[Outcome]) -> Value {
    let env = o.envelope;
    let lo = env.oil_temperature_min_c;
    let n_bands = ((env.oil_temperature_max_c - lo) / BAND_K).ceil().max(1.0) as usize;
    let band_of = |t: f64| (((t - lo) / BAND_K).floor().max(0.0) as usize).min(n_bands - 1);
    let mid_supply = 0.5 * (env.supply_min + env.supply_max);
    let mut out = Map::new();
    for (name, reference) in [("population", Reference::Population), ("baseline", Reference::Baseline)] {
        let mut bands = vec![Band::default(); n_bands];
        let mut supply = [Band::default(), Band::default()];
        let mut all = Band::default();
        for oc in outcomes {
            let id = if reference == Reference::Population { Some(&oc.population) } else { oc.baseline.as_ref() };
            let Some(id) = id else { continue };
            bands[band_of(oc.at.oil_temperature_c)].add(est, reference, oc, id);
            supply[usize::from(oc.at.supply_ratio >= mid_supply)].add(est, reference, oc, id);
            all.add(est, reference, oc, id);
        }
        let by_band: Vec<Value> = bands
            .iter()
            .enumerate()
            .map(|(i, b)| {
                let from = lo + BAND_K * i as f64;
                let mut v = b.json();
                v["oil_temperature_c"] = json!([from, (from + BAND_K).min(env.oil_temperature_max_c)]);
                v
            })
            .collect();
        let by_supply: Vec<Value> = supply
            .iter()
            .zip([[env.supply_min, mid_supply], [mid_supply, env.supply_max]])
            .map(|(b, range)| {
                let mut v = b.json();
                v["supply_ratio"] = json!(range);
                v
            })
            .collect();
        out.insert(name.into(), json!({"all": all.json(), "by_temperature": by_band, "by_supply": by_supply}));
    }
    let mut ms: Vec<f64> = outcomes.iter().map(|o| o.ms).collect();
    json!({
        "identification_ms": {"p50": crate::percentile(&mut ms.clone(), 0.5), "p95": crate::percentile(&mut ms, 0.95)},
        "cases": c.cases,
        "healthy": c.healthy,
        "seed": c.seed,
        "oil_temperature_c": c.oil_temperature_c,
        "baseline_temperature_c": c.baseline_temperature_c,
        "monitor_at": if c.monitor_at_reference { "reference" } else { "measured" },
        "envelope": env,
        "population": out["population"],
        "baseline": out["baseline"],
    })
}

/// Writes the report `r` of [`run`] as one table per reference.
pub fn write_text(r: &Value, w: &mut dyn Write) -> std::io::Result<()> {
    let f = |v: &Value| v.as_f64().map(|x| format!("{x:.3}")).unwrap_or_else(|| "-".into());
    writeln!(
        w,
        "{} fault cases and {} healthy units across the envelope (monitor at the {} conditions, baseline at {} degC)",
        r["cases"],
        r["healthy"],
        r["monitor_at"].as_str().unwrap_or("?"),
        r["baseline_temperature_c"]
    )?;
    writeln!(
        w,
        "identification against the population: p50 {} ms, p95 {} ms",
        f(&r["identification_ms"]["p50"]),
        f(&r["identification_ms"]["p95"])
    )?;
    for reference in ["population", "baseline"] {
        writeln!(w, "\nagainst the {reference}:")?;
        writeln!(
            w,
            "{:>16} {:>7} {:>8} {:>8} | {:>5} {:>7} {:>7} | {:>5} {:>8} {:>7}",
            "band", "healthy", "advisory", "caution+", "pairs", "<=0.1", "cov", "six", "<=0.15", "cov"
        )?;
        let r = &r[reference];
        let rows =
            r["by_temperature"].as_array().into_iter().flatten().chain(r["by_supply"].as_array().into_iter().flatten());
        for b in rows.chain(std::iter::once(&r["all"])) {
            let band = match (b["oil_temperature_c"].as_array(), b["supply_ratio"].as_array()) {
                (Some(t), _) => format!("{} to {} degC", t[0], t[1]),
                (_, Some(s)) => {
                    format!("supply {:.2}-{:.2}", s[0].as_f64().unwrap_or(0.0), s[1].as_f64().unwrap_or(0.0))
                }
                _ => "all".into(),
            };
            writeln!(
                w,
                "{band:>16} {:>7} {:>8} {:>8} | {:>5} {:>7} {:>7} | {:>5} {:>8} {:>7}",
                b["healthy"].to_string(),
                f(&b["healthy_advisory"]),
                f(&b["healthy_caution_or_warning"]),
                b["pairs_n"].to_string(),
                f(&b["pairs_within_0.1"]),
                f(&b["pairs_coverage"]),
                b["six_n"].to_string(),
                f(&b["six_within_0.15"]),
                f(&b["six_coverage"]),
            )?;
        }
    }
    Ok(())
}
