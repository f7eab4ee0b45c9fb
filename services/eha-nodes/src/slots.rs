//! Check requests per unit on the plant and monitor nodes: one check running and one waiting at most.
//!
//! A request that arrives while the unit's check is running waits for it to end instead of being dropped: a
//! genuine prognostics node that asks just after someone else did (a second operator, a peer replaying requests)
//! still gets its telemetry. A newer request replaces the waiting one (a preflight command supersedes the one
//! before it, as on the aircraft), so a flood of requests costs one running and one waiting check, whatever its
//! length, and the last request of the flood is the one served.

use crate::{lock, Counters};
use eha_proto::{CheckConditions, CheckRequest};
use std::collections::BTreeMap;
use std::future::Future;
use std::sync::{Arc, Mutex};

/// What [`Slots::offer`] made of a request.
#[derive(Debug, PartialEq)]
pub enum Offer<T = CheckRequest> {
    /// No check was running for the unit: the caller runs this one now, then asks [`Slots::finish`] for the next.
    Start(T),
    /// A check is running: the request waits.
    Waiting {
        /// The waiting request it replaced, if any.
        superseded: Option<T>,
    },
    /// The unit is new and `max_units` units already have a check: the request, given back, is dropped.
    Full(T),
}

/// The running and waiting checks of each unit (no I/O, no clock: the node owns the tasks).
#[derive(Debug)]
pub struct Slots<T = CheckRequest> {
    max_units: usize,
    /// Unit → its waiting request (None: only the running one).
    units: BTreeMap<String, Option<T>>,
}

impl<T: Slotted> Slots<T> {
    /// At most `max_units` units with a check running at a time.
    pub fn new(max_units: usize) -> Self {
        Self { max_units, units: BTreeMap::new() }
    }

    /// Takes a request for its unit.
    pub fn offer(&mut self, req: T) -> Offer<T> {
        if let Some(waiting) = self.units.get_mut(req.unit()) {
            return Offer::Waiting { superseded: waiting.replace(req) };
        }
        if self.units.len() >= self.max_units {
            return Offer::Full(req);
        }
        self.units.insert(req.unit().to_owned(), None);
        Offer::Start(req)
    }

    /// The unit's running check has ended: its waiting request, which the caller runs next, or None (the unit is
    /// then idle).
    pub fn finish(&mut self, unit: &str) -> Option<T> {
        match self.units.get_mut(unit) {
            Some(waiting) => {
                let next = waiting.take();
                if next.is_none() {
                    self.units.remove(unit);
                }
                next
            }
            None => None,
        }
    }

    /// Units with a check running, in order.
    pub fn running(&self) -> Vec<String> {
        self.units.keys().cloned().collect()
    }
}

/// Takes a request the node accepted into `slots`, counting what does not start now: the waiting request it
/// replaced (`superseded`), or the request itself when every unit slot is taken (`busy`). Some(request) when it is
/// to run now, through [`run_in_turn`].
pub(crate) fn admit<T: Slotted>(slots: &Mutex<Slots<T>>, counters: &Counters, req: T) -> Option<T> {
    let mut s = lock(slots);
    match s.offer(req) {
        Offer::Start(req) => Some(req),
        Offer::Waiting { superseded: Some(old) } => {
            counters.refuse(
                "superseded",
                format_args!("check request {} of `{}`: a newer one waits", old.check(), old.unit()),
            );
            None
        }
        Offer::Waiting { superseded: None } => None,
        Offer::Full(req) => {
            let max = s.max_units;
            counters.refuse(
                "busy",
                format_args!("check request {} of `{}`: {max} units have a check", req.check(), req.unit()),
            );
            None
        }
    }
}

/// Runs `first`, then each request that waited for the unit meanwhile, until none waits.
pub(crate) async fn run_in_turn<T: Slotted, F, Fut>(slots: Arc<Mutex<Slots<T>>>, first: T, mut run: F)
where
    F: FnMut(T) -> Fut,
    Fut: Future<Output = ()>,
{
    let mut next = Some(first);
    while let Some(req) = next {
        let unit = req.unit().to_owned();
        run(req).await;
        next = lock(&slots).finish(&unit);
    }
}

/// What a slot holds: a check of a unit (the plant's and the monitor's requests, the monitor's conditions).
pub trait Slotted {
    /// The unit.
    fn unit(&self) -> &str;
    /// The check id.
    fn check(&self) -> u64;
}

impl Slotted for CheckRequest {
    fn unit(&self) -> &str {
        &self.unit
    }
    fn check(&self) -> u64 {
        self.check
    }
}

impl Slotted for CheckConditions {
    fn unit(&self) -> &str {
        &self.unit
    }
    fn check(&self) -> u64 {
        self.check
    }
}

/// The message of a sample on a unit's key (`what`: `check request`, `check conditions`, for the refusals), or None
/// once it is refused and counted: it must decode, and name the unit of its key.
pub(crate) fn unit_message<T>(
    prefix: &str,
    counters: &Counters,
    sample: &zenoh::sample::Sample,
    what: &str,
) -> Option<T>
where
    T: for<'de> serde::Deserialize<'de> + eha_proto::Versioned + Slotted,
{
    let key = sample.key_expr().as_str();
    let m: T = match eha_proto::decode(&sample.payload().to_bytes()) {
        Ok(m) => m,
        Err(e) => {
            counters.refuse("malformed", format_args!("{what} on `{key}`: {e}"));
            return None;
        }
    };
    match eha_proto::keys::unit_of(prefix, key) {
        Ok(u) if u == m.unit() => Some(m),
        Ok(u) => {
            counters.refuse("unit_mismatch", format_args!("{what} on `{key}`: `unit` = `{}` is not `{u}`", m.unit()));
            None
        }
        Err(e) => {
            counters.refuse("malformed", format_args!("{what} on `{key}`: {e}"));
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(unit: &str, check: u64) -> CheckRequest {
        CheckRequest::new(unit, check)
    }

    #[test]
    fn a_flood_keeps_one_running_and_the_last_waiting() {
        let mut s = Slots::new(8);
        assert_eq!(s.offer(req("u1", 1)), Offer::Start(req("u1", 1)));
        assert_eq!(s.offer(req("u1", 2)), Offer::Waiting { superseded: None });
        for c in 3..200 {
            assert_eq!(s.offer(req("u1", c)), Offer::Waiting { superseded: Some(req("u1", c - 1)) });
        }
        assert_eq!(s.running(), ["u1"]);
        assert_eq!(s.finish("u1"), Some(req("u1", 199)));
        assert_eq!(s.running(), ["u1"], "the waiting check runs: the unit stays busy");
        assert_eq!(s.finish("u1"), None);
        assert!(s.running().is_empty());
        assert_eq!(s.offer(req("u1", 200)), Offer::Start(req("u1", 200)));
    }

    #[test]
    fn units_are_independent_and_bounded_in_number() {
        let mut s = Slots::new(2);
        assert!(matches!(s.offer(req("a", 1)), Offer::Start(_)));
        assert!(matches!(s.offer(req("b", 1)), Offer::Start(_)));
        assert_eq!(s.offer(req("c", 1)), Offer::Full(req("c", 1)));
        assert_eq!(s.offer(req("a", 2)), Offer::Waiting { superseded: None }, "a known unit still queues");
        assert_eq!(s.finish("b"), None);
        assert!(matches!(s.offer(req("c", 1)), Offer::Start(_)));
        assert_eq!(s.finish("nobody"), None);
        assert_eq!(s.running(), ["a", "c"]);
    }
}
