//! The plant simulator's durable state: each unit's flight cycles, fault levels and growth rates in
//! `<data_dir>/plant-state.json`, so that a restarted plant resumes its fleet where it was instead of bringing every
//! unit back new at cycle 0 (which the prognostics node would have to report as a cycle count gone back).
//!
//! The file is rewritten whole after every flight cycle and before a fault command is acknowledged: written to a
//! temporary file, synced, then renamed over the old one, so a crash (even `kill -9`) leaves the old state or the
//! new one, never half of one. One plant per directory: [`PlantState::open`] takes an exclusive advisory lock on
//! `<dir>/plant.lock`, which the operating system releases when the process dies.
//!
//! A file that does not parse, or holds a value out of range, stops the start with an error naming the file and the
//! field: the operator decides (fix it, or move it away to start the fleet new); it is never overwritten silently.

use crate::plant::Unit;
use eha_model::{Fault, FaultLevels};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The state file's name inside the data directory.
pub const STATE_FILE_NAME: &str = "plant-state.json";
/// The lock file's name inside the data directory.
pub const LOCK_FILE_NAME: &str = "plant.lock";
/// The state file's format version.
const VERSION: u32 = 1;

/// Why the plant's state could not be opened, read or written.
#[derive(Debug, thiserror::Error)]
pub enum PlantStateError {
    /// A file of the data directory could not be created, read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// Another plant holds the directory's lock.
    #[error("{} is locked by another plant node: one plant per data directory", path.display())]
    Locked {
        /// The lock file.
        path: PathBuf,
    },
    /// The state file does not parse, or a value in it is out of range.
    #[error("{}: `{field}`: {reason} (fix the file, or move it away to start the fleet new)", path.display())]
    Invalid {
        /// The state file.
        path: PathBuf,
        /// The offending field, as a path into the file (`units.u1.levels.spool_friction`).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// One unit as the state file holds it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SavedUnit {
    /// The unit's noise and variability seed when it was saved: a unit whose seed the fleet file has changed is a
    /// different build, and starts new.
    pub seed: u64,
    /// Flight cycles flown.
    pub cycle: u64,
    /// Fault levels, by public fault name, each in [0, 1].
    pub levels: BTreeMap<String, f64>,
    /// Growth per flight cycle, by public fault name, each in [0, 1].
    pub growth: BTreeMap<String, f64>,
    /// The operating conditions of its checks (a state saved before they existed: the fleet file's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub conditions: Option<eha_proto::Weather>,
}

#[derive(Debug, Serialize, Deserialize)]
struct File_ {
    version: u32,
    units: BTreeMap<String, SavedUnit>,
}

/// The plant's state file, locked for this process.
#[derive(Debug)]
pub struct PlantState {
    path: PathBuf,
    _lock: File,
}

impl PlantState {
    /// Locks `dir` (creating it if needed) and reads the saved units, if a state file is there.
    pub fn open(dir: &Path) -> Result<(PlantState, BTreeMap<String, SavedUnit>), PlantStateError> {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let lock_path = dir.join(LOCK_FILE_NAME);
        let lock = crate::try_lock_file(&lock_path)
            .map_err(io(&lock_path))?
            .ok_or_else(|| PlantStateError::Locked { path: lock_path.clone() })?;
        let path = dir.join(STATE_FILE_NAME);
        let saved = match std::fs::read(&path) {
            Ok(bytes) => parse(&path, &bytes)?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => BTreeMap::new(),
            Err(e) => return Err(io(&path)(e)),
        };
        Ok((PlantState { path, _lock: lock }, saved))
    }

    /// The state file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Writes the fleet's state: a temporary file, synced, renamed over the old one.
    pub fn save<'a>(&self, units: impl IntoIterator<Item = (&'a String, &'a Unit)>) -> Result<(), PlantStateError> {
        let file = File_ { version: VERSION, units: units.into_iter().map(|(id, u)| (id.clone(), saved(u))).collect() };
        let bytes = serde_json::to_vec_pretty(&file).expect("the plant state serializes");
        let tmp = self.path.with_extension("json.tmp");
        let mut f = File::create(&tmp).map_err(io(&tmp))?;
        f.write_all(&bytes).and_then(|()| f.sync_all()).map_err(io(&tmp))?;
        drop(f);
        std::fs::rename(&tmp, &self.path).map_err(io(&self.path))?;
        // The rename itself durable: sync the directory (not possible on every platform; the data is synced).
        if let Some(dir) = self.path.parent() {
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(())
    }
}

/// The error of an I/O operation on `path`.
fn io(path: &Path) -> impl FnOnce(std::io::Error) -> PlantStateError {
    let path = path.to_path_buf();
    move |source| PlantStateError::Io { path, source }
}

fn saved(u: &Unit) -> SavedUnit {
    let map = |v: &dyn Fn(Fault) -> f64| Fault::ALL.iter().map(|f| (f.as_str().to_owned(), v(*f))).collect();
    SavedUnit {
        seed: u.seed,
        cycle: u.cycle,
        levels: map(&|f| u.faults.get(f)),
        growth: map(&|f| u.growth[f.index()]),
        conditions: Some(u.weather),
    }
}

fn parse(path: &Path, bytes: &[u8]) -> Result<BTreeMap<String, SavedUnit>, PlantStateError> {
    let invalid = |field: String, reason: String| PlantStateError::Invalid { path: path.to_path_buf(), field, reason };
    let file: File_ = serde_json::from_slice(bytes).map_err(|e| invalid("(file)".into(), e.to_string()))?;
    if file.version != VERSION {
        return Err(invalid(
            "version".into(),
            format!("{} is not {VERSION}, the version this build reads", file.version),
        ));
    }
    for (id, u) in &file.units {
        for (what, map) in [("levels", &u.levels), ("growth", &u.growth)] {
            for (name, v) in map {
                let field = format!("units.{id}.{what}.{name}");
                name.parse::<Fault>().map_err(|e| invalid(field.clone(), e.to_string()))?;
                if !(0.0..=1.0).contains(v) {
                    return Err(invalid(field, format!("{v} is outside [0, 1]")));
                }
            }
        }
        if let Some(w) = &u.conditions {
            crate::weather::validate(&format!("units.{id}.conditions"), w).map_err(|e| invalid(e.clone(), e))?;
        }
    }
    Ok(file.units)
}

/// Applies a saved unit onto `unit` (built from the fleet file): its cycles, levels and growth. A saved unit of
/// another seed is not applied (`false`): the fleet file now describes another build.
pub fn resume(unit: &mut Unit, saved: &SavedUnit) -> bool {
    if saved.seed != unit.seed {
        return false;
    }
    let mut faults = FaultLevels::default();
    let mut growth = [0.0; 6];
    for f in Fault::ALL {
        if let Some(v) = saved.levels.get(f.as_str()) {
            faults.set(f, *v).expect("validated at parse");
        }
        growth[f.index()] = saved.growth.get(f.as_str()).copied().unwrap_or(0.0);
    }
    (unit.cycle, unit.faults, unit.growth) = (saved.cycle, faults, growth);
    if let Some(w) = saved.conditions {
        unit.weather = w;
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use eha_model::Params;

    fn unit(seed: u64) -> Unit {
        Unit {
            params: Params::nominal(),
            seed,
            faults: FaultLevels::default(),
            growth: [0.0; 6],
            cycle: 0,
            replay: None,
            weather: crate::weather::reference(),
        }
    }

    #[test]
    fn a_saved_fleet_is_resumed_with_its_cycles_levels_and_growth() {
        let dir = tempfile::tempdir().unwrap();
        let (state, saved) = PlantState::open(dir.path()).unwrap();
        assert!(saved.is_empty());
        let mut u = unit(7);
        u.cycle = 42;
        u.faults.set(Fault::SpoolFriction, 0.3).unwrap();
        u.growth[Fault::FilterClogging.index()] = 0.01;
        let units: BTreeMap<String, Unit> = [("u1".to_owned(), u)].into();
        state.save(&units).unwrap();
        drop(state);
        let (_state, saved) = PlantState::open(dir.path()).unwrap();
        let mut fresh = unit(7);
        assert!(resume(&mut fresh, &saved["u1"]));
        assert_eq!((fresh.cycle, fresh.faults.get(Fault::SpoolFriction)), (42, 0.3));
        assert_eq!(fresh.growth[Fault::FilterClogging.index()], 0.01);
        // Another seed: another build, not resumed.
        let mut other = unit(8);
        assert!(!resume(&mut other, &saved["u1"]));
        assert_eq!(other.cycle, 0);
    }

    #[test]
    fn one_plant_per_directory() {
        let dir = tempfile::tempdir().unwrap();
        let _held = PlantState::open(dir.path()).unwrap();
        assert!(matches!(PlantState::open(dir.path()), Err(PlantStateError::Locked { .. })));
    }

    #[test]
    fn a_bad_state_file_is_refused_with_the_field_and_left_in_place() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(STATE_FILE_NAME);
        let text = r#"{"version":1,"units":{"u1":{"seed":1,"cycle":3,"levels":{"spool_friction":1.5},"growth":{}}}}"#;
        std::fs::write(&path, text).unwrap();
        let err = PlantState::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains("units.u1.levels.spool_friction") && err.contains("outside [0, 1]"), "{err}");
        std::fs::write(&path, "{not json").unwrap();
        let err = PlantState::open(dir.path()).unwrap_err().to_string();
        assert!(err.contains(STATE_FILE_NAME), "{err}");
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{not json");
    }
}
