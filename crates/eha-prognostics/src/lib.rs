//! A unit's prognostics chain, written once: pure code, no I/O, no clock.
//!
//! Every consumer of a unit's checks (the prognostics node, `eha demo`'s plots, `eha evaluate-rul`'s scoring, the
//! lab's trace replay) runs the same two steps, so that what is validated is what runs:
//!
//! 1. [`identify`]: one check's precursors to its estimates, against the unit's baseline when it has one it can
//!    trust (the [`BaselinePolicy`], the baseline's cross-check against the population, a replaced unit's stale
//!    baseline), and whether this check drops the baseline or becomes it ([`BaselineChange`]). The caller keeps the
//!    baseline and the [`CheckRecord`]s: where and how is its business (a store, a vector).
//! 2. [`assess`]: the unit's records to its remaining life and alerts. The trend takes the records of the
//!    unit's current *segment*: the latest record's life, reference and baseline, after the last decrease of the
//!    flight-cycle counter (a replaced or reset unit), back to the first record that differs (a dropped or a new
//!    baseline restarts the trend: estimates against different references are not one series). Its input is
//!    corrected by the estimator's mean error by level and its cross-talk ([`Prognosis`]); the remaining life
//!    raises the alerts of [`rul_alert`].
//!
//! [`Unit`] runs both over a unit's checks in order, holding its baseline and records in memory: what a
//! simulation or a replay needs. The prognostics node holds them in its store instead and calls the two steps.

pub mod scenario;
mod settings;
#[cfg(test)]
mod tests;

pub use settings::{rul_alert, BaselinePolicy, RulSettings, SettingsError};

use eha_estimation::alerts::{Alert, AlertThresholds};
use eha_estimation::estimator::{correct_by_curve, At, Estimator, LevelEstimate, Reference};
use eha_estimation::precursors::Precursors;
use eha_estimation::{BaselineTrust, EstimationError, Identification};
use eha_model::{Conditions, Fault};
use eha_rul::unit::current_life_start;
use eha_rul::{FaultSeries, Observation, RulError, UnitConfig, UnitLife};

/// A unit's baseline: the check whose precursors its later checks are estimated relative to.
#[derive(Debug, Clone, PartialEq)]
pub struct Baseline {
    /// The check's id.
    pub check: u64,
    /// The unit's flight cycle at that check.
    pub cycle: u64,
    /// Its precursors.
    pub precursors: Precursors,
    /// The conditions it was measured at (None: unknown, taken as the reference).
    pub conditions: Option<Conditions>,
}

/// What the chain keeps of a complete check: what the trend and the alert rule read.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckRecord {
    /// The check's id (increasing over the unit's checks).
    pub check: u64,
    /// The unit's flight cycle at the check.
    pub cycle: u64,
    /// The unit's life (a maintenance record starts a new one).
    pub life: u32,
    /// What the estimates are relative to.
    pub reference: Reference,
    /// The check the estimates are relative to (against a baseline), or that became the baseline at this check.
    pub baseline_check: Option<u64>,
    /// Each fault's estimate, canonical order (severity).
    pub estimates: [LevelEstimate; 6],
    /// Each fault's alert from its estimate, canonical order.
    pub alerts: [Alert; 6],
    /// The unit's alert from its estimates.
    pub alert: Alert,
    /// The check was measured outside the estimator's operating envelope: its estimates are extrapolated, it
    /// raises no alert and the trend leaves it out.
    pub outside_envelope: bool,
}

/// One check to identify, and the unit's state it meets.
#[derive(Debug, Clone, Copy)]
pub struct CheckInput<'a> {
    /// The check's id.
    pub check: u64,
    /// The unit's flight cycle at the check.
    pub cycle: u64,
    /// The life the check belongs to.
    pub life: u32,
    /// Whether the check was started before the unit's latest maintenance (it belongs to the old life and never
    /// becomes the new baseline).
    pub before_maintenance: bool,
    /// The unit's baseline policy.
    pub policy: BaselinePolicy,
    /// The unit's baseline, if it has one.
    pub baseline: Option<&'a Baseline>,
    /// The check's measured operating conditions (None: unknown, taken as the reference).
    pub conditions: Option<Conditions>,
}

/// What a check does to the unit's baseline.
#[derive(Debug, Clone, PartialEq)]
pub enum BaselineChange {
    /// Nothing.
    Unchanged,
    /// The baseline is distrusted (its estimates disagree with the population's, or it cannot be used): the unit
    /// has none from now on.
    Dropped,
    /// This check becomes the unit's baseline.
    Taken(Baseline),
}

/// A check identified.
#[derive(Debug, Clone)]
pub struct Identified {
    /// The estimates and alerts.
    pub id: Identification,
    /// What the chain keeps of the check.
    pub record: CheckRecord,
    /// What the check does to the unit's baseline.
    pub change: BaselineChange,
    /// Why this check, which the policy would have made the unit's baseline, was refused as one ([`baseline_guard`]).
    pub baseline_refused: Option<String>,
    /// Why the check is outside the estimator's operating envelope, if it is ([`CheckRecord::outside_envelope`]).
    pub outside_envelope: Option<String>,
}

/// Why a check, read against the population (`id`), cannot be a unit's baseline whatever the policy says: a fault
/// the checks resolve whose estimate is above the highest that healthy units' intervals reach
/// ([`Estimator::healthy_reach`]). A new unit's own build never reads that high; a worn unit taken as its own
/// reference would read its wear as zero at every later check. None: nothing against it.
pub fn baseline_guard(est: &Estimator, id: &Identification) -> Option<String> {
    let worn: Vec<String> = Fault::ALL
        .iter()
        .filter(|f| est.identifiable_with(**f, Reference::Population))
        .filter_map(|f| {
            let (e, reach) = (id.estimate[f.index()], est.healthy_reach(*f, Reference::Population));
            (e.level > reach).then(|| {
                format!("`{f}` reads {:.2} against the population, above the {reach:.2} healthy units reach", e.level)
            })
        })
        .collect();
    (!worn.is_empty()).then(|| format!("not taken as the unit's baseline: {}", worn.join(", ")))
}

/// The operating envelope of `configs/conditions.toml` (embedded): where checks are qualified when the estimator
/// has no conditions' model of its own (which would carry the envelope it was fitted over).
fn configured_envelope() -> eha_model::Envelope {
    static ENVELOPE: std::sync::OnceLock<eha_model::Envelope> = std::sync::OnceLock::new();
    *ENVELOPE.get_or_init(|| eha_model::Operating::default().envelope)
}

/// Why a check that the `first_healthy_check` policy considered does not qualify as the baseline
/// (`eha_estimation::qualifies_as_baseline`'s conditions, the first that fails).
fn not_healthy_enough(est: &Estimator, id: &Identification) -> String {
    if let Some(f) = Fault::ALL.iter().find(|f| id.alerts[f.index()] != Alert::Nominal) {
        return format!("not taken as the unit's baseline: `{f}` raises {}", id.alerts[f.index()].as_str());
    }
    let wide: Vec<String> = Fault::ALL
        .iter()
        .filter(|f| est.identifiable(**f))
        .filter_map(|f| {
            let (high, limit) = (id.estimate[f.index()].high, eha_estimation::baseline_limit(est, *f));
            (high > limit).then(|| format!("`{f}`'s interval reaches {high:.2}, above {limit:.2}"))
        })
        .collect();
    format!("not taken as the unit's baseline: {}", wide.join(", "))
}

/// Step 1: the check's precursors `p` to its estimates, relative to the unit's baseline unless the policy is
/// `none`, the unit's cycle counter went back below the baseline's (a replaced unit), or the baseline is distrusted
/// (`eha_estimation::identify_checked`; an asserted baseline, policy `first_check`, is not cross-checked). A
/// check without a usable baseline becomes the unit's baseline when the policy says so: `first_healthy_check`, when
/// it qualifies (`eha_estimation::qualifies_as_baseline`); `first_check`, when it is the unit's first complete
/// check of its life (`earlier`: the unit's earlier records) and the estimator has a baseline-relative model. A
/// check that drops the baseline, or was started before the latest maintenance, does not become one.
pub fn identify(
    est: &Estimator,
    thresholds: &AlertThresholds,
    p: &Precursors,
    input: &CheckInput,
    earlier: &[&CheckRecord],
) -> Result<Identified, EstimationError> {
    let base = input.baseline.filter(|b| input.cycle >= b.cycle && input.policy != BaselinePolicy::None);
    let trust = match input.policy {
        BaselinePolicy::FirstCheck => BaselineTrust::Asserted,
        _ => BaselineTrust::CrossChecked,
    };
    let at = input.conditions.map(|check| At { check, baseline: base.and_then(|b| b.conditions) });
    let envelope = est.envelope().unwrap_or_else(configured_envelope);
    let outside_envelope = input.conditions.and_then(|c| envelope.outside(&c));
    let (mut id, distrusted) =
        eha_estimation::identify_checked_at(est, thresholds, p, base.map(|b| (&b.precursors, trust)), at.as_ref())?;
    if outside_envelope.is_some() {
        // Extrapolated estimates raise nothing.
        id.alerts = [Alert::Nominal; 6];
        id.alert = Alert::Nominal;
    }
    let mut change = if distrusted { BaselineChange::Dropped } else { BaselineChange::Unchanged };
    let mut baseline_check =
        if distrusted { None } else { base.filter(|_| id.reference == Reference::Baseline).map(|b| b.check) };
    let first = !earlier.iter().any(|r| r.life == input.life && r.check < input.check && r.cycle <= input.cycle);
    // Whether the policy would make this check the baseline, and if so whether the guard (or, for
    // `first_healthy_check`, the check's own health) refuses it.
    let candidate = baseline_check.is_none()
        && !distrusted
        && outside_envelope.is_none()
        && !input.before_maintenance
        && est.has_relative()
        && id.reference == Reference::Population
        && match input.policy {
            BaselinePolicy::FirstHealthyCheck => true,
            BaselinePolicy::FirstCheck => first,
            BaselinePolicy::None => false,
        };
    let cold_or_hot = input.conditions.and_then(|c| envelope.not_a_baseline(&c));
    let baseline_refused = candidate
        .then(|| match input.policy {
            _ if cold_or_hot.is_some() => cold_or_hot.map(|why| format!("not taken as the unit's baseline: {why}")),
            BaselinePolicy::FirstHealthyCheck if !eha_estimation::qualifies_as_baseline(est, &id) => {
                Some(not_healthy_enough(est, &id))
            }
            _ => baseline_guard(est, &id),
        })
        .flatten();
    let takes = candidate && baseline_refused.is_none();
    if takes {
        change = BaselineChange::Taken(Baseline {
            check: input.check,
            cycle: input.cycle,
            precursors: p.clone(),
            conditions: input.conditions,
        });
        baseline_check = Some(input.check);
    }
    let record = CheckRecord {
        check: input.check,
        cycle: input.cycle,
        life: input.life,
        reference: id.reference,
        baseline_check,
        estimates: id.estimate,
        alerts: id.alerts,
        alert: id.alert,
        outside_envelope: outside_envelope.is_some(),
    };
    Ok(Identified { id, record, change, baseline_refused, outside_envelope })
}

/// A mean-error table the trend's input is corrected by: per fault, the estimator's mean error by level (bin
/// centre, mean error; severity), subtracted from each estimate at its level (`correct_by_curve`).
#[derive(Debug, Clone, PartialEq)]
pub struct BiasCurves {
    /// The reference the table was measured against: it corrects only estimates against it (None: any).
    pub reference: Option<Reference>,
    /// The corrected faults and their curves.
    pub curves: Vec<(Fault, Vec<(f64, f64)>)>,
}

/// Everything [`assess`] needs beyond a unit's records: which faults the trend follows, what its input is
/// corrected by, the trend's settings and the alert thresholds. Plain data, from an estimator and the settings
/// ([`Prognosis::new`]) or from elsewhere (a trace, a diagnostic).
#[derive(Debug, Clone, PartialEq)]
pub struct Prognosis {
    /// The faults the checks resolve against the population: the trend follows these on such estimates.
    pub trended_population: Vec<Fault>,
    /// The faults the checks resolve against a unit's baseline.
    pub trended_baseline: Vec<Fault>,
    /// The mean-error table of the corrected faults, if any.
    pub level_bias: Option<BiasCurves>,
    /// Cross-talk corrections, for estimates against a baseline (where they were measured) only.
    pub cross_talk: Vec<eha_rul::CrossTalk>,
    /// The trend's settings (their own `cross_talk` is ignored: the field above applies).
    pub unit: UnitConfig,
    /// `caution` when the lower end of a remaining life's 90 % interval is at or under this, flight cycles.
    pub caution_cycles: f64,
    /// `warning` when it is at or under this, flight cycles.
    pub warning_cycles: f64,
    /// The remaining life's widening for estimates against the population (`unit.interval_scale` is for those
    /// against a baseline).
    pub interval_scale_population: f64,
}

impl Prognosis {
    /// The chain as `settings` configure it with `est`: the faults it resolves, its mean-error table for the
    /// faults of `settings.bias_corrected`, and its cross-talk slopes when `settings.cross_talk`.
    pub fn new(est: &Estimator, settings: &RulSettings) -> Self {
        let resolved = |r: Reference| Fault::ALL.iter().copied().filter(|f| est.identifiable_with(*f, r)).collect();
        let corrected = settings.bias_corrected_faults();
        let level_bias = est.level_bias().filter(|_| !corrected.is_empty()).map(|b| BiasCurves {
            reference: Some(b.reference),
            curves: corrected.iter().map(|f| (*f, b.curve(*f))).collect(),
        });
        let cross_talk = if settings.cross_talk {
            est.cross_talk()
                .unwrap_or_default()
                .iter()
                .map(|c| eha_rul::CrossTalk { fault: c.fault.clone(), other: c.other.clone(), slope: c.slope })
                .collect()
        } else {
            Vec::new()
        };
        Prognosis {
            trended_population: resolved(Reference::Population),
            trended_baseline: resolved(Reference::Baseline),
            level_bias,
            cross_talk,
            unit: settings.unit_config(),
            caution_cycles: settings.caution_cycles,
            warning_cycles: settings.warning_cycles,
            interval_scale_population: settings.interval_scale_population,
        }
    }

    /// The faults the trend follows on estimates against `reference`.
    pub fn trended(&self, reference: Reference) -> &[Fault] {
        match reference {
            Reference::Population => &self.trended_population,
            Reference::Baseline => &self.trended_baseline,
        }
    }

    /// The alert a remaining life down to `low_cycles` raises for a fault whose estimate raises `fault_alert`
    /// ([`rul_alert`] with these thresholds).
    pub fn alert(&self, low_cycles: f64, fault_alert: Alert) -> Option<Alert> {
        rul_alert(low_cycles, fault_alert, self.caution_cycles, self.warning_cycles)
    }
}

/// A unit's assessment from its records.
#[derive(Debug, Clone)]
pub struct Assessment {
    /// The trend's input: each followed fault's estimates over the current segment, the mean error subtracted
    /// for the faults of [`Assessment::bias_corrected`] (before the cross-talk correction, which `life` applies).
    pub series: Vec<FaultSeries>,
    /// The faults whose series were corrected by the mean-error table.
    pub bias_corrected: Vec<Fault>,
    /// The cross-talk corrections the trend applied.
    pub cross_talk: Vec<eha_rul::CrossTalk>,
    /// The remaining life, or why it could not be computed.
    pub life: Result<UnitLife, RulError>,
    /// Each fault's alert: the latest record's, raised by that fault's remaining life.
    pub alerts: [Alert; 6],
    /// The unit's alert: the latest record's, raised by the unit's remaining life.
    pub alert: Alert,
    /// What the unit's remaining life raised on its own (None: nothing).
    pub rul_alert: Option<Alert>,
    /// The fault that drives the unit's remaining life.
    pub driver: Option<Fault>,
    /// Each fault's latest change of level in the segment, where its trend restarts ([`eha_rul::breaks`]).
    pub breaks: Vec<FaultBreak>,
    /// The faults at their limit: the latest estimate's interval reaches it, so the remaining life is 0
    /// ([`eha_rul::trend::at_limit`]).
    pub at_limit: Vec<Fault>,
}

/// A fault's change of level, located at a check of the unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultBreak {
    /// The fault.
    pub fault: Fault,
    /// The check of the first estimate at the new level.
    pub check: u64,
    /// The break (its flight cycle, size and the levels either side, severity).
    pub at: eha_rul::LevelBreak,
}

/// The records of the unit's current segment in `records` (complete checks, in check order, the latest last):
/// the latest record's life, reference and baseline, after the last decrease of the cycle counter, back to the
/// first that differs.
pub fn current_segment<'a>(records: &[&'a CheckRecord]) -> Vec<&'a CheckRecord> {
    let cycles: Vec<u64> = records.iter().map(|r| r.cycle).collect();
    let life = &records[current_life_start(&cycles)..];
    let Some(last) = life.last() else { return Vec::new() };
    let same = |r: &&CheckRecord| {
        r.life == last.life && r.reference == last.reference && r.baseline_check == last.baseline_check
    };
    let start = life.iter().rposition(|r| !same(r)).map_or(0, |i| i + 1);
    life[start..].to_vec()
}

/// Step 2: the unit's remaining life and alerts from its `records` (complete checks, in check order, the latest
/// last: the one being reported). Checks outside the operating envelope are left out: the assessment of a latest
/// check outside it is that of the unit's last check inside.
pub fn assess(records: &[&CheckRecord], prog: &Prognosis) -> Assessment {
    let inside: Vec<&CheckRecord> = records.iter().copied().filter(|r| !r.outside_envelope).collect();
    let segment = current_segment(&inside);
    let latest = segment.last().copied();
    let reference = latest.map_or(Reference::Population, |r| r.reference);
    let bias = prog.level_bias.as_ref().filter(|b| b.reference.is_none_or(|r| r == reference));
    let curve = |f: Fault| bias.and_then(|b| b.curves.iter().find(|(g, _)| *g == f)).map(|(_, c)| c.as_slice());
    let series: Vec<FaultSeries> = prog
        .trended(reference)
        .iter()
        .map(|f| FaultSeries {
            name: f.as_str().to_owned(),
            obs: segment
                .iter()
                .map(|r| {
                    let mut e = r.estimates[f.index()];
                    if let Some(c) = curve(*f) {
                        e = correct_by_curve(c, e);
                    }
                    Observation { cycle: r.cycle as f64, level: e.level, low: e.low, high: e.high }
                })
                .collect(),
        })
        .collect();
    let bias_corrected = prog.trended(reference).iter().copied().filter(|f| curve(*f).is_some()).collect();
    let cross_talk = if reference == Reference::Baseline { prog.cross_talk.clone() } else { Vec::new() };
    let interval_scale =
        if reference == Reference::Population { prog.interval_scale_population } else { prog.unit.interval_scale };
    let unit = UnitConfig { cross_talk: cross_talk.clone(), interval_scale, ..prog.unit.clone() };
    let life = eha_rul::unit::assess(&series, &unit);
    let own = latest.map_or([Alert::Nominal; 6], |r| r.alerts);
    let (mut alerts, mut alert) = (own, latest.map_or(Alert::Nominal, |r| r.alert));
    let (mut rul_alert, mut driver) = (None, None);
    if let Ok(l) = &life {
        for f in &l.faults {
            let Ok(fault) = f.name.parse::<Fault>() else { continue };
            if let Some(a) = prog.alert(f.life.low, own[fault.index()]) {
                alerts[fault.index()] = alerts[fault.index()].max(a);
            }
        }
        if let Some(u) = &l.life {
            driver = u.driver.parse::<Fault>().ok();
            rul_alert = driver.and_then(|d| prog.alert(u.low, own[d.index()]));
            if let Some(a) = rul_alert {
                alert = alert.max(a);
            }
        }
    }
    let (mut breaks, mut at_limit) = (Vec::new(), Vec::new());
    if let Ok(l) = &life {
        for (name, b) in &l.breaks {
            // The series' observations are the segment's records, in check order.
            let (Ok(fault), Some(r)) = (name.parse::<Fault>(), segment.get(b.index)) else { continue };
            breaks.push(FaultBreak { fault, check: r.check, at: *b });
        }
        at_limit = l.at_limit.iter().filter_map(|n| n.parse::<Fault>().ok()).collect();
    }
    Assessment { series, bias_corrected, cross_talk, life, alerts, alert, rul_alert, driver, breaks, at_limit }
}

/// A unit's checks through the chain, in order, with its baseline and records held here (in memory, unbounded:
/// for simulations and replays of one life; the prognostics node keeps its own, bounded and stored).
#[derive(Debug, Clone)]
pub struct Unit {
    /// The unit's baseline policy.
    pub policy: BaselinePolicy,
    /// Its baseline, if it has one.
    pub baseline: Option<Baseline>,
    /// Its complete checks so far, in check order.
    pub records: Vec<CheckRecord>,
}

impl Unit {
    /// A unit with no check yet, under `policy`, with a `baseline` known beforehand (its acceptance preflight) or
    /// none.
    pub fn new(policy: BaselinePolicy, baseline: Option<Baseline>) -> Self {
        Unit { policy, baseline, records: Vec::new() }
    }

    /// Runs one complete check of the unit (`check` above every earlier one) through both steps:
    /// [`Unit::identify`], then [`Unit::apply`].
    pub fn check(
        &mut self,
        est: &Estimator,
        thresholds: &AlertThresholds,
        prog: &Prognosis,
        p: &Precursors,
        (check, cycle, life): (u64, u64, u32),
        before_maintenance: bool,
    ) -> Result<(Identified, Assessment), EstimationError> {
        self.check_at(est, thresholds, prog, p, (check, cycle, life), before_maintenance, None)
    }

    /// [`Unit::check`] of a check measured at `conditions` (None: the reference).
    #[allow(clippy::too_many_arguments)]
    pub fn check_at(
        &mut self,
        est: &Estimator,
        thresholds: &AlertThresholds,
        prog: &Prognosis,
        p: &Precursors,
        (check, cycle, life): (u64, u64, u32),
        before_maintenance: bool,
        conditions: Option<Conditions>,
    ) -> Result<(Identified, Assessment), EstimationError> {
        let step = self.identify_at(est, thresholds, p, (check, cycle, life), before_maintenance, conditions)?;
        let assessment = self.apply(&step, prog);
        Ok((step, assessment))
    }

    /// Step 1 for a check of this unit ([`identify`] with its baseline, policy and records); changes nothing.
    pub fn identify(
        &self,
        est: &Estimator,
        thresholds: &AlertThresholds,
        p: &Precursors,
        (check, cycle, life): (u64, u64, u32),
        before_maintenance: bool,
    ) -> Result<Identified, EstimationError> {
        self.identify_at(est, thresholds, p, (check, cycle, life), before_maintenance, None)
    }

    /// [`Unit::identify`] of a check measured at `conditions` (None: the reference).
    pub fn identify_at(
        &self,
        est: &Estimator,
        thresholds: &AlertThresholds,
        p: &Precursors,
        (check, cycle, life): (u64, u64, u32),
        before_maintenance: bool,
        conditions: Option<Conditions>,
    ) -> Result<Identified, EstimationError> {
        let earlier: Vec<&CheckRecord> = self.records.iter().collect();
        let input = CheckInput {
            check,
            cycle,
            life,
            before_maintenance,
            policy: self.policy,
            baseline: self.baseline.as_ref(),
            conditions,
        };
        identify(est, thresholds, p, &input, &earlier)
    }

    /// Applies what an identified check does to the baseline, keeps its record and assesses the unit (step 2).
    pub fn apply(&mut self, step: &Identified, prog: &Prognosis) -> Assessment {
        match &step.change {
            BaselineChange::Unchanged => {}
            BaselineChange::Dropped => self.baseline = None,
            BaselineChange::Taken(b) => self.baseline = Some(b.clone()),
        }
        self.push(step.record.clone(), prog)
    }

    /// Keeps a record made elsewhere (estimates that did not come from the estimator: a diagnostic's) and assesses
    /// the unit.
    pub fn push(&mut self, record: CheckRecord, prog: &Prognosis) -> Assessment {
        self.records.push(record);
        let refs: Vec<&CheckRecord> = self.records.iter().collect();
        assess(&refs, prog)
    }
}
