//! Node configurations (TOML, `deny_unknown_fields`) and the built-in default fleet (`configs/nodes/fleet.toml`).

use eha_model::{Fault, FaultLevels};
use serde::Deserialize;
use std::collections::BTreeMap;

/// The largest `batch_samples`: a batch of it stays well under the nodes' largest message
/// ([`crate::MAX_MESSAGE_BYTES`]).
pub const MAX_BATCH_SAMPLES: usize = 100_000;

/// The embedded default fleet.
pub const FLEET_TOML: &str = include_str!("../../../configs/nodes/fleet.toml");

/// One unit of the fleet.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UnitConfig {
    /// Unit id (`u1`, ...): ASCII letters, digits, `_`, `-`.
    pub id: String,
    /// Seed of the unit's manufacturing variability and sensor noise.
    pub seed: u64,
    /// Initial fault levels, in [0, 1].
    #[serde(default)]
    pub faults: BTreeMap<String, f64>,
    /// Fault growth per flight cycle, in [0, 1].
    #[serde(default)]
    pub growth: BTreeMap<String, f64>,
    /// This unit's baseline policy, overriding the fleet's `baseline`.
    #[serde(default)]
    pub baseline: Option<BaselinePolicy>,
    /// A folder of this unit's recorded checks (`eha record`, `docs/recording.md`) that the plant replays instead
    /// of simulating the unit: one recording per check request, in (cycle, check) order; once they are used up the
    /// unit stops answering and its token goes. Fault commands on it are refused. Relative to the working directory.
    #[serde(default)]
    pub replay: Option<std::path::PathBuf>,
    /// The operating conditions of the unit's checks ([`eha_proto::Weather`]: a mean oil temperature and supply,
    /// a daily and a seasonal cycle, a random spread); by default fixed at the reference conditions
    /// (configs/conditions.toml). A replayed unit's are its recordings'.
    #[serde(default)]
    pub conditions: Option<eha_proto::Weather>,
}

pub use eha_prognostics::{BaselinePolicy, RulSettings};

/// The whole configuration of the three nodes (each reads the parts it needs).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FleetConfig {
    /// Key prefix.
    #[serde(default = "default_prefix")]
    pub prefix: String,
    /// Wall-clock seconds per flight cycle (accelerated: a cycle every second by default).
    pub cycle_period_s: f64,
    /// Samples per telemetry batch.
    pub batch_samples: usize,
    /// Pacing of the plant's telemetry: 0 publishes a check as fast as it is simulated (accelerated); a positive
    /// value publishes each batch when its last sample is due at that many simulated seconds per wall second
    /// (1 = real time).
    #[serde(default)]
    pub time_scale: f64,
    /// Seconds the prognostics node waits for a check's telemetry before reporting it incomplete.
    pub check_timeout_s: f64,
    /// Incomplete checks in a row after which the prognostics node reports a unit `stale` (its health and remaining
    /// life are then those of its last complete check, and say since when).
    #[serde(default = "default_stale_after_checks")]
    pub stale_after_checks: u32,
    /// Directory of the prognostics node's health history (`health.sqlite`); `--data-dir` overrides it. Relative
    /// paths are relative to the working directory.
    #[serde(default)]
    pub data_dir: Option<std::path::PathBuf>,
    /// Remaining-useful-life settings of the prognostics node.
    #[serde(default)]
    pub rul: RulSettings,
    /// The prognostics node's baseline policy for every unit (`first_healthy_check`, `first_check` or `none`); a unit's own
    /// `baseline` overrides it. Units not listed here (discovered on the bus) follow this one.
    #[serde(default)]
    pub baseline: BaselinePolicy,
    /// The units. The prognostics node checks these only (a liveliness token or telemetry of any other unit id is
    /// refused and counted), unless `discover` is on.
    pub units: Vec<UnitConfig>,
    /// Whether the prognostics node also checks units it discovers on the bus (their liveliness tokens) that are
    /// not in `units`, up to `max_units` units in all. Off by default: on a shared bus anyone can declare a token.
    #[serde(default)]
    pub discover: bool,
    /// The most units the prognostics node monitors (listed and discovered), bounding its memory and work.
    #[serde(default = "default_max_units")]
    pub max_units: usize,
    /// Bounds on what peers can make the nodes hold or do.
    #[serde(default)]
    pub limits: Limits,
    /// Whether the plant node serves fault commands (`<prefix>/<unit>/fault`). A simulator feature, on by default; a
    /// site that feeds real telemetry turns it off, and the queryable is not declared.
    #[serde(default = "yes")]
    pub fault_injection: bool,
}

fn default_stale_after_checks() -> u32 {
    3
}

fn yes() -> bool {
    true
}

/// Bounds on what peers on the bus can make the nodes hold or do (`[limits]`); every queue and reply is bounded.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Limits {
    /// Preflight queries that may wait on one unit's check in flight; one more gets a `busy` error reply naming the
    /// check.
    pub max_queued_queries: usize,
    /// History and maintenance queries served at once by the prognostics node; one more gets a `busy` error reply.
    pub max_concurrent_reads: usize,
    /// Telemetry batches queued per stream (plant, monitor) before the node drops new ones (counted as
    /// `queue_full`); zenoh's reception never waits on the node.
    pub telemetry_queue: usize,
    /// Writes queued for the history store before writers wait (back-pressure).
    pub store_queue: usize,
    /// Largest size of the history store, bytes (SQLite's page limit); none by default. When full, the node keeps
    /// serving reads, publishes nothing it could not store and says so in its status.
    pub store_max_bytes: Option<u64>,
    /// How many flight cycles a check's cycle count may run ahead of the unit's last one (or, for a unit without
    /// one, the fleet's highest), plus the cycles the elapsed time allows at `cycle_period_s`; a batch beyond is
    /// refused.
    pub max_cycle_lead: u64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_queued_queries: 16,
            max_concurrent_reads: 16,
            telemetry_queue: 1 << 16,
            store_queue: 1024,
            store_max_bytes: None,
            max_cycle_lead: 100,
        }
    }
}

impl Limits {
    fn validate(&self) -> Result<(), ConfigError> {
        for (name, v) in [
            ("limits.max_queued_queries", self.max_queued_queries),
            ("limits.max_concurrent_reads", self.max_concurrent_reads),
            ("limits.telemetry_queue", self.telemetry_queue),
            ("limits.store_queue", self.store_queue),
        ] {
            if v == 0 {
                return Err(ConfigError(format!("{name} must be > 0")));
            }
        }
        if let Some(b) = self.store_max_bytes {
            if b < 1 << 16 {
                return Err(ConfigError(format!("limits.store_max_bytes = {b} must be at least 65536")));
            }
        }
        Ok(())
    }
}

fn default_max_units() -> usize {
    256
}

fn default_prefix() -> String {
    eha_proto::keys::DEFAULT_PREFIX.into()
}

/// A configuration error, naming the field.
#[derive(Debug, thiserror::Error)]
#[error("invalid fleet configuration: {0}")]
pub struct ConfigError(pub String);

/// Levels from a name -> value map, validated.
pub fn levels(field: &str, map: &BTreeMap<String, f64>) -> Result<FaultLevels, ConfigError> {
    let mut l = FaultLevels::NONE;
    for (name, v) in map {
        let f: Fault = name.parse().map_err(|e| ConfigError(format!("{field}: {e}")))?;
        l.set(f, *v).map_err(|e| ConfigError(format!("{field}: {e}")))?;
    }
    Ok(l)
}

impl FleetConfig {
    /// The history store's options (`limits.store_queue`, `limits.store_max_bytes`).
    pub fn store_options(&self) -> crate::store::StoreOptions {
        crate::store::StoreOptions { queue_capacity: self.limits.store_queue, max_bytes: self.limits.store_max_bytes }
    }

    /// Whether unit `id` is one of the fleet's listed units.
    pub fn lists(&self, id: &str) -> bool {
        self.units.iter().any(|u| u.id == id)
    }

    /// The baseline policy of unit `id`.
    pub fn baseline_policy(&self, id: &str) -> BaselinePolicy {
        self.units.iter().find(|u| u.id == id).and_then(|u| u.baseline).unwrap_or(self.baseline)
    }

    /// The fleet file at `path` (format of configs/nodes/fleet.toml), or the built-in fleet without one. Errors name
    /// the file.
    pub fn load(path: Option<&std::path::Path>) -> anyhow::Result<Self> {
        use anyhow::Context;
        let Some(p) = path else { return Ok(FleetConfig::default()) };
        let text = std::fs::read_to_string(p).with_context(|| format!("reading --config {}", p.display()))?;
        FleetConfig::from_toml_str(&text).with_context(|| format!("--config {}", p.display()))
    }

    /// Parses and validates a fleet file.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let c: FleetConfig = toml::from_str(text).map_err(|e| ConfigError(e.to_string()))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        eha_proto::keys::validate_id("prefix", &self.prefix).map_err(|e| ConfigError(e.to_string()))?;
        if !(self.cycle_period_s > 0.0 && self.cycle_period_s.is_finite()) {
            return Err(ConfigError(format!("cycle_period_s = {} must be > 0", self.cycle_period_s)));
        }
        if !(self.check_timeout_s > 0.0 && self.check_timeout_s.is_finite()) {
            return Err(ConfigError(format!("check_timeout_s = {} must be > 0", self.check_timeout_s)));
        }
        if self.stale_after_checks == 0 {
            return Err(ConfigError(format!("stale_after_checks = {} must be >= 1", self.stale_after_checks)));
        }
        if !(self.time_scale >= 0.0 && self.time_scale.is_finite()) {
            return Err(ConfigError(format!("time_scale = {} must be >= 0", self.time_scale)));
        }
        self.rul.validate().map_err(|e| ConfigError(e.to_string()))?;
        self.limits.validate()?;
        if self.max_units == 0 || self.max_units < self.units.len() {
            return Err(ConfigError(format!(
                "max_units = {} must be > 0 and at least the {} listed units",
                self.max_units,
                self.units.len()
            )));
        }
        if self.batch_samples == 0 || self.batch_samples > MAX_BATCH_SAMPLES {
            return Err(ConfigError(format!(
                "batch_samples = {} must be in 1..={MAX_BATCH_SAMPLES}",
                self.batch_samples
            )));
        }
        let mut seen = std::collections::BTreeSet::new();
        for u in &self.units {
            eha_proto::keys::validate_unit("units.id", &u.id).map_err(|e| ConfigError(e.to_string()))?;
            if !seen.insert(&u.id) {
                return Err(ConfigError(format!("units.id `{}` appears twice", u.id)));
            }
            levels(&format!("units.{}.faults", u.id), &u.faults)?;
            levels(&format!("units.{}.growth", u.id), &u.growth)?;
            if let Some(w) = &u.conditions {
                crate::weather::validate(&format!("units.{}.conditions", u.id), w).map_err(ConfigError)?;
            }
            if u.replay.is_some() && (!u.faults.is_empty() || !u.growth.is_empty() || u.conditions.is_some()) {
                return Err(ConfigError(format!(
                    "units.{}.replay: a replayed unit's faults and conditions are in its recordings (no `faults`, \
                     `growth` or `conditions`)",
                    u.id
                )));
            }
        }
        Ok(())
    }
}

impl Default for FleetConfig {
    fn default() -> Self {
        FleetConfig::from_toml_str(FLEET_TOML).expect("embedded configs/nodes/fleet.toml is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_fleet_file_in_configs_nodes_and_deploy_loads() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let mut n = 0;
        for dir in ["configs/nodes", "deploy"] {
            for e in std::fs::read_dir(root.join(dir)).unwrap() {
                let p = e.unwrap().path();
                if p.extension().and_then(|e| e.to_str()) == Some("toml") {
                    FleetConfig::from_toml_str(&std::fs::read_to_string(&p).unwrap())
                        .unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                    n += 1;
                }
            }
        }
        assert!(n >= 2, "configs/nodes/fleet.toml and deploy/fleet.toml");
        assert!(FleetConfig::default().units.len() >= 4);
    }

    #[test]
    fn the_fleet_file_switches_the_trends_cross_talk_correction() {
        assert!(FleetConfig::from_toml_str(FLEET_TOML).unwrap().rul.cross_talk);
        let toml = FLEET_TOML.replace("cross_talk = true", "cross_talk = false");
        assert_ne!(toml, FLEET_TOML, "the fleet file sets rul.cross_talk");
        assert!(!FleetConfig::from_toml_str(&toml).unwrap().rul.cross_talk);
    }

    #[test]
    fn baseline_policy_per_unit_overrides_the_fleets() {
        let text = FLEET_TOML
            .replace("baseline = \"first_healthy_check\"", "baseline = \"none\"")
            .replace("baseline = \"first_check\"\n", "")
            .replacen("seed = 102", "seed = 102\nbaseline = \"first_healthy_check\"", 1)
            .replacen("seed = 104", "seed = 104\nbaseline = \"first_check\"", 1);
        let c = FleetConfig::from_toml_str(&text).unwrap();
        assert_eq!(c.baseline_policy("u1"), BaselinePolicy::None);
        assert_eq!(c.baseline_policy("u2"), BaselinePolicy::FirstHealthyCheck);
        assert_eq!(c.baseline_policy("u4"), BaselinePolicy::FirstCheck);
        assert_eq!(c.baseline_policy("not-listed"), BaselinePolicy::None);
        // The built-in fleet: its simulated units are new when first monitored, except the already-worn u3,
        // estimated against the population; units discovered on the bus get the cross-checked policy.
        let d = FleetConfig::default();
        assert_eq!(d.baseline_policy("u1"), BaselinePolicy::FirstCheck);
        assert_eq!(d.baseline_policy("u4"), BaselinePolicy::FirstCheck);
        assert_eq!(d.baseline_policy("u3"), BaselinePolicy::None);
        assert_eq!(d.baseline_policy("not-listed"), BaselinePolicy::FirstHealthyCheck);
    }

    #[test]
    fn bad_fleet_files_are_rejected_by_field() {
        let bad = FLEET_TOML.replace("cycle_period_s = 1.0", "cycle_period_s = -1.0");
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("cycle_period_s"));
        let bad = FLEET_TOML.replacen("growth = { filter_clogging", "growth = { filter_cloging", 1);
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("filter_cloging"));
        let bad = FLEET_TOML.replace("warning_cycles = 10.0", "warning_cycles = 50.0");
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("rul.warning_cycles"));
        let bad = FLEET_TOML.replace("min_reports = 6", "min_reports = 1");
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("min_reports"));
        let bad = FLEET_TOML.replace("baseline = \"first_healthy_check\"", "baseline = \"sometimes\"");
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("baseline"));
        let bad = FLEET_TOML.replacen("baseline = \"first_check\"", "baseline = \"always\"", 1);
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("baseline"));
        let bad = FLEET_TOML.replace("bias_corrected = [\"spool_friction\"]", "bias_corrected = [\"spool_frcition\"]");
        let e = FleetConfig::from_toml_str(&bad).unwrap_err().to_string();
        assert!(e.contains("rul.bias_corrected[0]") && e.contains("spool_frcition"), "{e}");
        let none = FLEET_TOML.replace("bias_corrected = [\"spool_friction\"]", "bias_corrected = []");
        assert!(FleetConfig::from_toml_str(&none).unwrap().rul.bias_corrected_faults().is_empty());
        let bad = format!("{FLEET_TOML}\nsurprise = 1\n");
        assert!(FleetConfig::from_toml_str(&bad).unwrap_err().to_string().contains("surprise"));
    }
}
