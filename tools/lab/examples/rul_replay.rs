//! Replays the estimates of an `eha evaluate-rul --trace FILE` through the trend and remaining-life chain with other
//! settings, and scores it as `evaluate-rul` does (α = 0.2, β = 0.5): the trend settings can be compared on the same
//! estimates without simulating the preflights again (seconds instead of minutes).
//!
//! `cargo run --release -p eha-lab --example rul_replay -- TRACE [FIELD=VALUE]...`
//!
//! FIELD is `interval_scale` or `interval_scale_population` (the remaining life's widening against a baseline and
//! against the population), a `TrendConfig` field (`at_limit_high_quantile`, `memory`, `systematic_scale`, `rate_prior_sd`, `level_prior_sd`, `sigma_floor`,
//! `noise_shape`, `noise_scale`, `change_latest`, `change_min_obs`, `change_grid`, `exp_grid`, `exp_shape_max`,
//! `rate_change_prior`, `error_correlation`, `error_correlation_length`), `models` (`+`-separated, e.g.
//! `models=stationary+linear+rate_change`) or `min_reports`. The trace keeps the estimator's own estimates and the
//! mean-error table the chain corrected some of them by before the trend (each line's `level_bias` and
//! `bias_corrected`); the replay applies it as the chain did. `debias_faults=a+b` corrects those faults instead
//! (`none`: none, the chain without correction). `debias=REPORT` takes the table from another run's `--format json`
//! report instead (`estimate_error_by_level`, linear between the tenths' centres; with it the faults default to all).
//! Each check goes through the product's chain (`eha_prognostics::Unit`) as a record of its estimates, reference and
//! baseline, so with no FIELD it reproduces `evaluate-rul`'s figures from the trace. It also scores the
//! trajectories by their first fault to fail and by its growth law (a change of rate also by where it falls against the
//! check tested at λ = 0.5: after it, or before it with fewer or more than `change_min_obs` checks after it), counts
//! the misses at λ = 0.5 predicted early and late with the quartiles of the signed relative error, and counts the
//! healthy checks whose remaining life comes within the caution threshold. By trajectory class it prints α-λ, the
//! interval coverage, the peers' α-λ at the same checks (`eha_rul::peers`) and the estimator's error on the growing
//! faults split into each unit's offset and the scatter about it. With `RUL_REPLAY_DETAIL=FILE` it
//! also writes one JSON line per failing trajectory: its growth laws and, at λ = 0.5 and 0.75, the prediction tested
//! with every fault's median remaining life, model weights and fitted level now. Diagnostics of where the misses come
//! from: `truth=a+b` replaces those faults' estimates by their true level (interval ±0.02; `truth=all`: every fault's,
//! the trend on perfect estimates), and `only=growing` makes the unit's remaining life from its growing faults' trends
//! alone. The trend's input takes each line's cross-talk corrections (`cross_talk`, as the chain did);
//! `cross_talk=FAULT:OTHER:SLOPE[+...]` or `none` replaces them.
use eha_estimation::alerts::Alert;
use eha_estimation::estimator::{LevelEstimate, Reference};
use eha_model::Fault;
use eha_prognostics::{BaselinePolicy, BiasCurves, CheckRecord, Prognosis, Unit};
use eha_rul::metrics::{Prediction, Profile};
use eha_rul::peers::Peer;
use eha_rul::UnitConfig;
use std::io::BufRead;

use eha_lab::trend_args as common;

fn main() {
    let mut args = Args::parse();
    let report_table = args.debias_report.as_deref().map(Debias::from_report);
    let path = &args.path;
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let lines: Vec<String> = std::io::BufReader::new(file).lines().map(|l| l.expect("reading the trace")).collect();
    let mut tally = Tally::default();
    // With `RUL_REPLAY_DETAIL=FILE`: one JSON line per failing trajectory, its laws and, at each λ, the prediction
    // tested with every fault's remaining life and model weights (what a miss is made of).
    let mut detail = std::env::var_os("RUL_REPLAY_DETAIL")
        .map(|p| std::io::BufWriter::new(std::fs::File::create(&p).expect("creating the detail file")));
    for (index, line) in lines.iter().enumerate() {
        let r: serde_json::Value = serde_json::from_str(line).expect("a trace line");
        if !args.cross_talk_given {
            args.cfg.cross_talk = serde_json::from_value(r["cross_talk"].clone()).unwrap_or_default();
        }
        let eol = r["eol"].as_f64();
        let prognosis = prognosis(&r, eol, &args, report_table.as_ref());
        let replayed = replay_checks(&r, eol, &prognosis, &args, detail.is_some(), &mut tally);
        let Some(eol) = eol else { continue };
        tally.score(index, &r, eol, replayed, args.cfg.trend.change_min_obs, detail.as_mut());
    }
    tally.print();
}

/// The command line: the trace, the chain's settings and what the replay changes of the trace.
struct Args {
    /// The trace, `eha evaluate-rul --trace FILE`.
    path: String,
    /// The remaining-life settings (the trend's FIELD=VALUE, `models`, `min_reports`, `cross_talk`,
    /// `interval_scale`).
    cfg: UnitConfig,
    /// `interval_scale_population`: the widening of remaining lives from estimates against the population.
    population_scale: f64,
    /// `cross_talk=` given: those corrections for every line; else each line's own (the chain's).
    cross_talk_given: bool,
    /// `debias=REPORT`: the mean-error table of another run's report.
    debias_report: Option<String>,
    /// `debias_faults=a+b`: the faults corrected (`none`: none); else the trace's, or all with `debias`.
    debias_faults: Option<Vec<String>>,
    /// `truth=a+b`: faults whose estimates are replaced by their true level.
    truth_faults: Vec<String>,
    /// `only=growing`: only the growing faults' trends make the unit's remaining life.
    only_growing: bool,
}

impl Args {
    /// Reads the command line (a usage error panics), the settings checked.
    fn parse() -> Args {
        let usage = "usage: rul_replay TRACE [FIELD=VALUE]...";
        let path = std::env::args().nth(1).expect(usage);
        let chain = eha_prognostics::RulSettings::default();
        let mut cfg = UnitConfig { interval_scale: chain.interval_scale, ..UnitConfig::default() };
        let mut population_scale = chain.interval_scale_population;
        // `cross_talk=` given: those corrections for every line; else each line's own (the chain's).
        let mut cross_talk_given = false;
        let (mut debias_report, mut debias_faults): (Option<String>, Option<Vec<String>>) = (None, None);
        // Diagnostics: faults whose estimates are replaced by their true level (`truth=a+b`), and whether only the
        // growing faults' trends make the unit's remaining life (`only=growing`).
        let (mut truth_faults, mut only_growing): (Vec<String>, bool) = (Vec::new(), false);
        for kv in std::env::args().skip(2) {
            let (k, v) = kv.split_once('=').expect(usage);
            if k == "truth" {
                truth_faults = if v == "all" {
                    faults().iter().map(|f| f.to_string()).collect()
                } else {
                    v.split('+').map(str::to_string).collect()
                };
                continue;
            }
            if k == "only" {
                assert_eq!(v, "growing", "only=growing is the one choice");
                only_growing = true;
                continue;
            }
            if k == "debias" {
                debias_report = Some(v.to_string());
                continue;
            }
            if k == "debias_faults" {
                debias_faults = Some(if v == "none" { Vec::new() } else { v.split('+').map(str::to_string).collect() });
                continue;
            }
            if k == "cross_talk" {
                cross_talk_given = true;
                cfg.cross_talk = if v == "none" {
                    Vec::new()
                } else {
                    v.split('+')
                        .map(|e| {
                            let p: Vec<&str> = e.split(':').collect();
                            assert_eq!(p.len(), 3, "cross_talk=FAULT:OTHER:SLOPE[+...], not `{e}`");
                            eha_rul::CrossTalk {
                                fault: p[0].into(),
                                other: p[1].into(),
                                slope: p[2].parse().expect("cross_talk slope"),
                            }
                        })
                        .collect()
                };
                continue;
            }
            if k == "interval_scale" {
                cfg.interval_scale = v.parse().unwrap_or_else(|_| panic!("interval_scale: `{v}` is not a number"));
                continue;
            }
            if k == "interval_scale_population" {
                population_scale = v.parse().unwrap_or_else(|_| panic!("interval_scale_population: `{v}`"));
                continue;
            }
            if k == "min_reports" {
                cfg.min_reports = v.parse().unwrap_or_else(|_| panic!("min_reports: `{v}` is not a count"));
                continue;
            }
            common::set_trend_field(&mut cfg.trend, k, v).unwrap_or_else(|e| panic!("{e}"));
        }
        cfg.validate().expect("settings");
        Args { path, cfg, population_scale, cross_talk_given, debias_report, debias_faults, truth_faults, only_growing }
    }
}

/// The chain's settings for trace line `r`: its mean-error correction (the report's table, else the trace's, on the
/// faults chosen), the faults it follows (only the growing ones with `only=growing` on a failing trajectory), the
/// cross-talk corrections and the remaining-life settings.
fn prognosis(r: &serde_json::Value, eol: Option<f64>, args: &Args, report_table: Option<&Debias>) -> Prognosis {
    // This trajectory's correction: the table (the report's, else the trace's) and the faults it applies to.
    let debias = report_table.cloned().or_else(|| Debias::from_trace(r)).map(|mut d| {
        let faults = match (&args.debias_faults, report_table.is_some()) {
            (Some(f), _) => f.clone(),
            (None, true) => d.curves.keys().cloned().collect(),
            (None, false) => r["bias_corrected"]
                .as_array()
                .map(|a| a.iter().filter_map(|f| f.as_str().map(str::to_string)).collect())
                .unwrap_or_default(),
        };
        d.curves.retain(|f, _| faults.contains(f));
        d
    });
    let growing: Vec<&str> =
        r["growing"].as_array().map(|a| a.iter().filter_map(|g| g["fault"].as_str()).collect()).unwrap_or_default();
    // The faults the chain followed (each check's estimates; the check that became a baseline has none).
    let mut followed: Vec<Fault> = r["checks"]
        .as_array()
        .expect("checks")
        .iter()
        .filter_map(|c| c["estimates"].as_object().filter(|e| !e.is_empty()))
        .map(|e| e.keys().map(|k| k.parse::<Fault>().expect("a fault name")).collect())
        .next()
        .unwrap_or_default();
    if args.only_growing && eol.is_some() {
        followed.retain(|f| growing.contains(&f.as_str()));
    }
    Prognosis {
        trended_population: followed.clone(),
        trended_baseline: followed,
        level_bias: debias.map(Debias::curves),
        cross_talk: args.cfg.cross_talk.clone(),
        unit: args.cfg.clone(),
        caution_cycles: CAUTION_CYCLES,
        warning_cycles: WARNING_CYCLES,
        interval_scale_population: args.population_scale,
    }
}

/// Replays the checks of trace line `r` through the chain: the predictions of a failing trajectory, once the trend
/// has `min_reports` checks, with each one's faults for the detail file (`detail`); a healthy one's checks are
/// counted in `tally` instead.
fn replay_checks(
    r: &serde_json::Value,
    eol: Option<f64>,
    prognosis: &Prognosis,
    args: &Args,
    detail: bool,
    tally: &mut Tally,
) -> Replayed {
    // The trace keeps no alerts: the replay's records read nominal, so its remaining lives raise none.
    let mut unit = Unit::new(BaselinePolicy::None, None);
    let mut predictions = Vec::new();
    // The class's scoring start (the jump, the repair) and a recorded repair's cycle, in traces that have them.
    let score_from = r["score_from"].as_f64().unwrap_or(0.0);
    let repair = r["repair"].as_f64();
    let class = r["class"].as_str().unwrap_or("smooth").to_owned();
    // Each prediction's faults (name, median remaining life, model weights), for the detail file only.
    let mut fault_lives: Vec<serde_json::Value> = Vec::new();
    let mut peers: Vec<Vec<Prediction>> = vec![Vec::new(); Peer::ALL.len()];
    for (i, c) in r["checks"].as_array().expect("checks").iter().enumerate() {
        let t = c["cycle"].as_f64().expect("cycle");
        let mut estimates = [LevelEstimate { level: 0.0, low: 0.0, high: 0.0 }; 6];
        for (k, v) in c["estimates"].as_object().expect("estimates") {
            let f: Fault = k.parse().expect("a fault name");
            let mut v: Vec<f64> = v.as_array().expect("estimate").iter().map(|x| x.as_f64().expect("number")).collect();
            if args.truth_faults.contains(k) {
                let t = c["truth"][f.index()].as_f64().expect("truth");
                v[..3].copy_from_slice(&[t, t - 0.02, t + 0.02]);
            }
            estimates[f.index()] = LevelEstimate { level: v[0], low: v[1], high: v[2] };
        }
        let reference = match c["reference"].as_str() {
            Some("population") => Reference::Population,
            _ => Reference::Baseline,
        };
        let record = CheckRecord {
            check: i as u64 + 1,
            cycle: t as u64,
            life: u32::from(repair.is_some_and(|c| t >= c)),
            reference,
            baseline_check: c["baseline_check"].as_u64(),
            estimates,
            alerts: [Alert::Nominal; 6],
            alert: Alert::Nominal,
            outside_envelope: false,
        };
        let assessment = unit.push(record, prognosis);
        let s = assessment.series;
        let life = assessment.life.expect("assess");
        if eol.is_none() {
            tally.healthy_checks += 1;
            tally.healthy_low += usize::from(life.life.is_some_and(|l| l.low <= CAUTION_CYCLES));
            continue;
        }
        let started = s.first().is_some_and(|f| f.obs.len() >= args.cfg.min_reports);
        if started && t >= score_from && (life.life.is_some() || !predictions.is_empty()) {
            if let (Some(l), Some(eol)) = (&life.life, eol) {
                let c = tally.by_class.entry(class.clone()).or_default();
                c.predictions += 1;
                c.covered += usize::from(l.low <= eol - t && eol - t <= l.high);
            }
            if detail {
                fault_lives.push(serde_json::json!(life
                .faults
                .iter()
                .map(|f| serde_json::json!({
                    "fault": f.name,
                    "median": f.life.median.is_finite().then_some(f.life.median),
                    "models": f.life.models.iter().map(|(k, w)| (k.as_str(), *w)).collect::<std::collections::BTreeMap<_, _>>(),
                    "level_now": f.trend.mean_level(0.0),
                }))
                .collect::<Vec<_>>()));
            }
            predictions.push(Prediction { t, draws: if life.life.is_some() { life.draws } else { Vec::new() } });
            // The peers on the trend's own input, as `evaluate-rul` scores them.
            for (preds, p) in peers.iter_mut().zip(eha_rul::peers::predictions(&s, args.cfg.trend.limit, t)) {
                preds.push(p);
            }
        }
    }
    (predictions, fault_lives, peers)
}

/// The scores over the trajectories, as `evaluate-rul` scores them, and the diagnostics of the misses.
#[derive(Default)]
struct Tally {
    /// Failing trajectories scored.
    n: usize,
    /// Those whose median passes α-λ at λ = 0.5 and 0.75.
    pass5: usize,
    /// See `pass5`.
    pass75: usize,
    /// Each trajectory's prognostic horizon over its life.
    ph: Vec<f64>,
    /// By first fault to fail: (count, passes at 0.5, passes at 0.75).
    by_fault: std::collections::BTreeMap<&'static str, (usize, usize, usize)>,
    /// By the first fault's growth law: (count, passes at 0.5, passes at 0.75).
    by_law: std::collections::BTreeMap<String, (usize, usize, usize)>,
    /// First faults whose rate changes, by where the change falls against the check tested at λ = 0.5: (count, passes).
    by_change: std::collections::BTreeMap<String, (usize, usize)>,
    /// At λ = 0.5: each trajectory's signed relative error `(median − r*)/r*` (+∞ without a prediction), and its misses
    /// predicted early and late: whether a chain runs early or late.
    signed5: Vec<f64>,
    /// See `signed5`.
    early5: usize,
    /// See `signed5`.
    late5: usize,
    /// Healthy trajectories (no end of life): their checks, and those whose remaining life's 5 % quantile is within
    /// the default caution threshold (an upper bound on the RUL false alarms: the node also gates them by the
    /// fault's alert, which the trace does not keep).
    healthy_checks: usize,
    /// See `healthy_checks`.
    healthy_low: usize,
    /// By trajectory class (the trace's `class`).
    by_class: std::collections::BTreeMap<String, ClassTally>,
}

/// A trajectory's replayed predictions, each one's faults (for the detail file) and each peer's predictions at the
/// same checks ([`Peer::ALL`] order).
type Replayed = (Vec<Prediction>, Vec<serde_json::Value>, Vec<Vec<Prediction>>);

/// One class's scores in the replay.
#[derive(Default)]
struct ClassTally {
    /// Trajectories, and those passing α-λ at λ = 0.5 and 0.75.
    n: usize,
    pass5: usize,
    pass75: usize,
    /// Scored predictions with a remaining life, and those whose 90 % interval holds the true one.
    predictions: usize,
    covered: usize,
    /// Each peer's passes at λ = 0.5 and 0.75 ([`Peer::ALL`] order).
    peers: [(usize, usize); 3],
    /// Each growing fault's mean estimate error over its trajectory (severity), and each estimate's error about it.
    offsets: Vec<f64>,
    scatter: Vec<f64>,
}

impl Tally {
    /// Scores a failing trajectory (trace line `index`, `r`; end of life at `eol`) by its `predictions` (with each
    /// one's faults, for the detail file): α-λ at 0.5 and 0.75, the horizon, by first fault, by law and by change of
    /// rate; its detail line if asked.
    fn score(
        &mut self,
        index: usize,
        r: &serde_json::Value,
        eol: f64,
        (predictions, fault_lives, peers): Replayed,
        change_min_obs: usize,
        detail: Option<&mut std::io::BufWriter<std::fs::File>>,
    ) {
        let p = Profile { t_eol: eol, predictions };
        self.n += 1;
        let at_half = p.alpha_lambda(0.5, 0.2, 0.5);
        let (a5, a75) = (
            usize::from(at_half.is_some_and(|a| a.pass_median)),
            usize::from(p.alpha_lambda(0.75, 0.2, 0.5).is_some_and(|a| a.pass_median)),
        );
        if let Some(w) = detail {
            use std::io::Write;
            let at = |lambda: f64| {
                p.alpha_lambda(lambda, 0.2, 0.5).map(|a| {
                    let i = p.predictions.iter().position(|q| q.t == a.t).expect("the tested prediction");
                    serde_json::json!({"t": a.t, "true_rul": a.true_rul, "median": a.median.is_finite().then_some(a.median),
                        "pass": a.pass_median, "faults": fault_lives[i]})
                })
            };
            let row = serde_json::json!({"index": index, "eol": eol, "growing": r["growing"], "lambda_0.5": at(0.5),
                "lambda_0.75": at(0.75)});
            writeln!(w, "{row}").expect("writing the detail file");
        }
        self.pass5 += a5;
        let c = self.by_class.entry(r["class"].as_str().unwrap_or("smooth").to_owned()).or_default();
        (c.n, c.pass5, c.pass75) = (c.n + 1, c.pass5 + a5, c.pass75 + a75);
        // The estimator's error on each growing fault over the trajectory: its mean (the unit's offset, which a
        // trend cannot see) and the spread about it.
        for g in r["growing"].as_array().expect("growing") {
            let Some(f) = g["fault"].as_str().and_then(|f| f.parse::<Fault>().ok()) else { continue };
            let errors: Vec<f64> = r["checks"]
                .as_array()
                .expect("checks")
                .iter()
                .filter_map(|k| Some(k["estimates"][f.as_str()][0].as_f64()? - k["truth"][f.index()].as_f64()?))
                .collect();
            if errors.len() > 5 {
                let mean = errors.iter().sum::<f64>() / errors.len() as f64;
                c.offsets.push(mean);
                c.scatter.extend(errors.iter().map(|e| e - mean));
            }
        }
        for (k, preds) in peers.into_iter().enumerate() {
            let q = Profile { t_eol: eol, predictions: preds };
            let pass = |l: f64| usize::from(q.alpha_lambda(l, 0.2, 0.5).is_some_and(|a| a.pass_median));
            c.peers[k] = (c.peers[k].0 + pass(0.5), c.peers[k].1 + pass(0.75));
        }
        if let Some(a) = at_half {
            self.signed5.push((a.median - a.true_rul) / a.true_rul);
            if !a.pass_median {
                *(if a.median < a.true_rul { &mut self.early5 } else { &mut self.late5 }) += 1;
            }
        }
        self.pass75 += a75;
        self.ph.push(p.horizon(0.2).first / eol);
        // The first fault to fail: the highest true level at the last check.
        let last = &r["checks"].as_array().expect("checks").last().expect("a check")["truth"];
        let first = (0..6).max_by(|&i, &j| last[i].as_f64().unwrap().total_cmp(&last[j].as_f64().unwrap()));
        let e = self.by_fault.entry(faults()[first.expect("six levels")]).or_insert((0, 0, 0));
        *e = (e.0 + 1, e.1 + a5, e.2 + a75);
        // The first fault to fail by its law: the growing fault of shortest life.
        let first_growth = r["growing"]
            .as_array()
            .expect("growing")
            .iter()
            .min_by(|a, b| a["life"].as_f64().unwrap().total_cmp(&b["life"].as_f64().unwrap()));
        let law_of = first_growth.map(|g| &g["law"]);
        let law = law_of.and_then(|l| l["kind"].as_str()).unwrap_or("?").to_string();
        let e = self.by_law.entry(law).or_insert((0, 0, 0));
        *e = (e.0 + 1, e.1 + a5, e.2 + a75);
        // A first fault whose rate changes: where the change falls against the check tested at λ = 0.5 (after it,
        // nothing can foresee it; with fewer than `change_min_obs` checks after it, the trend's change-of-rate model
        // cannot place it there).
        if let (Some(g), Some(at), Some(a)) = (first_growth, law_of.and_then(change_fraction), at_half) {
            let change = at * g["life"].as_f64().expect("life");
            let after = r["checks"]
                .as_array()
                .expect("checks")
                .iter()
                .filter(|c| c["cycle"].as_f64().is_some_and(|t| t > change && t <= a.t))
                .count();
            let min = change_min_obs;
            let bucket = if change >= a.t {
                "after the check".to_string()
            } else if after >= min {
                format!("before, >= {min} checks after it")
            } else {
                format!("before, < {min} checks after it")
            };
            let e = self.by_change.entry(bucket).or_insert((0, 0));
            *e = (e.0 + 1, e.1 + a5);
        }
    }

    /// Prints the scores.
    fn print(mut self) {
        self.ph.sort_by(f64::total_cmp);
        println!(
            "{} trajectories: alpha-lambda 0.5 {:.3}, 0.75 {:.3}, horizon/life median {:.3}",
            self.n,
            self.pass5 as f64 / self.n.max(1) as f64,
            self.pass75 as f64 / self.n.max(1) as f64,
            self.ph.get(self.ph.len() / 2).copied().unwrap_or(f64::NAN)
        );
        self.signed5.sort_by(f64::total_cmp);
        println!(
            "  lambda 0.5: {} misses early, {} late; signed relative error quartiles {:+.3} / {:+.3} / {:+.3}",
            self.early5,
            self.late5,
            eha_rul::trend::quantile(&self.signed5, 0.25),
            eha_rul::trend::quantile(&self.signed5, 0.5),
            eha_rul::trend::quantile(&self.signed5, 0.75)
        );
        for (f, (k, a5, a75)) in self.by_fault {
            println!("  first to fail {f} ({k}): {:.3} / {:.3}", a5 as f64 / k as f64, a75 as f64 / k as f64);
        }
        for (law, (k, a5, a75)) in self.by_law {
            println!("  law {law} ({k}): {:.3} / {:.3}", a5 as f64 / k as f64, a75 as f64 / k as f64);
        }
        for (bucket, (k, a5)) in self.by_change {
            println!("  rate change {bucket} tested at lambda 0.5 ({k}): {a5} pass");
        }
        for (class, c) in &self.by_class {
            let share = |k: usize, n: usize| k as f64 / n.max(1) as f64;
            let peers: Vec<String> = Peer::ALL
                .iter()
                .zip(&c.peers)
                .map(|(p, (a, b))| format!("{} {:.3} / {:.3}", p.as_str(), share(*a, c.n), share(*b, c.n)))
                .collect();
            println!(
                "  class {class} ({}): {:.3} / {:.3}, coverage {:.3} of {} predictions; peers {}",
                c.n,
                share(c.pass5, c.n),
                share(c.pass75, c.n),
                share(c.covered, c.predictions),
                c.predictions,
                peers.join(", ")
            );
            let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
            println!(
                "    estimate error of the growing faults: per-unit offset sd {:.3}, about it sd {:.3}",
                rms(&c.offsets),
                rms(&c.scatter)
            );
        }
        println!(
            "healthy: {} of {} checks with a 5 % remaining life within {CAUTION_CYCLES} cycles \
             (ungated by the alerts)",
            self.healthy_low, self.healthy_checks
        );
    }
}

/// A mean error by level to subtract from some faults' estimates: the trace's own table, or one read from another
/// `eha evaluate-rul --format json` report (`estimate_error_by_level`).
#[derive(Clone)]
struct Debias {
    /// Per fault: (bin centre, mean error), severity, in level order.
    curves: std::collections::BTreeMap<String, Vec<(f64, f64)>>,
    /// The reference of the estimates the table was measured on (`baseline`, `population`); a check's estimates
    /// against another are left alone. None: every check's.
    reference: Option<String>,
}

impl Debias {
    /// The table a trace line carries (`level_bias`), when it has one.
    fn from_trace(line: &serde_json::Value) -> Option<Debias> {
        let t = line["level_bias"].as_object()?;
        let curves = t["faults"]
            .as_object()
            .expect("level_bias.faults")
            .iter()
            .map(|(f, pts)| {
                let c = pts
                    .as_array()
                    .expect("points")
                    .iter()
                    .map(|p| (p[0].as_f64().expect("centre"), p[1].as_f64().expect("mean")))
                    .collect();
                (f.clone(), c)
            })
            .collect();
        Some(Debias { curves, reference: t["reference"].as_str().map(str::to_string) })
    }

    fn from_report(path: &str) -> Debias {
        let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let report: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"));
        let table = report["estimate_error_by_level"].as_object().expect("estimate_error_by_level in the report");
        let curves = table
            .iter()
            .map(|(f, bins)| {
                let c = bins
                    .as_array()
                    .expect("bins")
                    .iter()
                    .filter(|b| b["n"].as_u64().unwrap_or(0) > 0)
                    .map(|b| {
                        let (lo, hi) = (b["level"][0].as_f64().expect("level"), b["level"][1].as_f64().expect("level"));
                        (0.5 * (lo + hi), b["mean"].as_f64().expect("mean"))
                    })
                    .collect();
                (f.clone(), c)
            })
            .collect();
        Debias { curves, reference: None }
    }

    /// The table as the chain takes it.
    fn curves(self) -> BiasCurves {
        BiasCurves {
            reference: self.reference.map(|r| match r.as_str() {
                "population" => Reference::Population,
                _ => Reference::Baseline,
            }),
            curves: self.curves.into_iter().map(|(f, c)| (f.parse().expect("a fault name"), c)).collect(),
        }
    }
}

/// The fraction of the life at which a `rate_change` law changes (None for another law).
fn change_fraction(law: &serde_json::Value) -> Option<f64> {
    (law["kind"] == "rate_change").then(|| law["at"].as_f64()).flatten()
}

/// The prognostics node's default `rul.caution_cycles` (flight cycles).
const CAUTION_CYCLES: f64 = 30.0;
/// The prognostics node's default `rul.warning_cycles` (flight cycles).
const WARNING_CYCLES: f64 = 10.0;

/// The six faults in the order of the trace's `truth` arrays (the model's canonical order).
fn faults() -> [&'static str; 6] {
    eha_model::Fault::ALL.map(eha_model::Fault::as_str)
}
