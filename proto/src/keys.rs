//! Every key expression of the product. `<prefix>` is configurable (default `eha`); `<unit>` is a unit id.
//!
//! | key | payload | publisher / server | plane |
//! |---|---|---|---|
//! | `<prefix>/<unit>/telemetry/plant` | [`crate::TelemetryBatch`] (postcard) | plant node | data |
//! | `<prefix>/<unit>/telemetry/monitor` | [`crate::TelemetryBatch`] (postcard) | monitor node | data |
//! | `<prefix>/<unit>/check/request` | [`crate::CheckRequest`] (postcard) | prognostics node | control |
//! | `<prefix>/<unit>/check/conditions` | [`crate::CheckConditions`] (postcard) | plant node | control |
//! | `<prefix>/<unit>/fault` | queryable: [`crate::FaultCommand`] in, [`crate::FaultState`] out (JSON) | plant node | operator |
//! | `<prefix>/<unit>/health` | [`crate::HealthReport`] (JSON) | prognostics node | health |
//! | `<prefix>/<unit>/health/history` | queryable: selector parameters ([`crate::HistoryQuery`]) in, JSON array of [`crate::HealthReport`] out, oldest first | prognostics node | operator |
//! | `<prefix>/<unit>/preflight` | queryable: no payload in, [`crate::HealthReport`] out (JSON) | prognostics node | operator |
//! | `<prefix>/<unit>/maintenance` | queryable: [`crate::MaintenanceCommand`] in, the new [`crate::MaintenanceRecord`] out; no payload: the unit's records as a JSON array, oldest first | prognostics node | operator |
//! | `<prefix>/<unit>/alert` | [`crate::AlertEvent`] (JSON), on each change of the unit's alert level or status | prognostics node | health |
//! | `<prefix>/<unit>/alerts` | queryable: no payload in, JSON array of [`crate::AlertRecord`] out (the latest, oldest first); [`crate::AlertCommand`] in, the updated [`crate::AlertRecord`] out | prognostics node | operator |
//! | `<prefix>/alive/node/<name>` | liveliness token | each node | presence, once ready |
//! | `<prefix>/alive/unit/<unit>` | liveliness token | plant node | presence, once it answers checks |
//! | `<prefix>/status/<node>` | queryable: no payload in, JSON [`crate::NodeStatus`] out | each node | operator |

use crate::ProtoError;

/// The default key prefix.
pub const DEFAULT_PREFIX: &str = "eha";

/// Checks a unit id or prefix chunk: non-empty, ASCII letters, digits, `_` and `-` only (no wildcard, no `/`).
pub fn validate_id(field: &str, id: &str) -> Result<(), ProtoError> {
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') {
        return Err(ProtoError::Invalid {
            field: field.into(),
            reason: format!("`{id}` must be non-empty ASCII letters, digits, `_` or `-`"),
        });
    }
    Ok(())
}

/// Words a unit id cannot be: they are the second chunk of the nodes' own keys (`<prefix>/alive/...`,
/// `<prefix>/status/...`).
pub const RESERVED_UNIT_IDS: [&str; 2] = ["alive", "status"];

/// Checks a unit id: [`validate_id`], and not one of [`RESERVED_UNIT_IDS`].
pub fn validate_unit(field: &str, id: &str) -> Result<(), ProtoError> {
    validate_id(field, id)?;
    if RESERVED_UNIT_IDS.contains(&id) {
        return Err(ProtoError::Invalid {
            field: field.into(),
            reason: format!("`{id}` is reserved (the nodes' own keys use {})", RESERVED_UNIT_IDS.join(", ")),
        });
    }
    Ok(())
}

/// Which side of the comparison a telemetry stream carries.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// The actuator (plant simulator): the detailed model with its faults.
    Plant,
    /// The monitoring model.
    Monitor,
}

impl Source {
    fn chunk(self) -> &'static str {
        match self {
            Source::Plant => "plant",
            Source::Monitor => "monitor",
        }
    }
}

/// `<prefix>/<unit>/telemetry/<plant|monitor>`.
pub fn telemetry(prefix: &str, unit: &str, source: Source) -> String {
    format!("{prefix}/{unit}/telemetry/{}", source.chunk())
}

/// `<prefix>/*/telemetry/<plant|monitor>`: every unit's stream.
pub fn telemetry_all(prefix: &str, source: Source) -> String {
    format!("{prefix}/*/telemetry/{}", source.chunk())
}

/// `<prefix>/<unit>/check/request`.
pub fn check_request(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/check/request")
}

/// `<prefix>/*/check/request`.
pub fn check_request_all(prefix: &str) -> String {
    format!("{prefix}/*/check/request")
}

/// `<prefix>/<unit>/check/conditions`.
pub fn check_conditions(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/check/conditions")
}

/// `<prefix>/*/check/conditions`.
pub fn check_conditions_all(prefix: &str) -> String {
    format!("{prefix}/*/check/conditions")
}

/// `<prefix>/<unit>/fault`.
pub fn fault(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/fault")
}

/// `<prefix>/*/fault`.
pub fn fault_all(prefix: &str) -> String {
    format!("{prefix}/*/fault")
}

/// `<prefix>/<unit>/health`.
pub fn health(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/health")
}

/// `<prefix>/*/health`.
pub fn health_all(prefix: &str) -> String {
    format!("{prefix}/*/health")
}

/// `<prefix>/<unit>/health/history`.
pub fn health_history(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/health/history")
}

/// `<prefix>/*/health/history`.
pub fn health_history_all(prefix: &str) -> String {
    format!("{prefix}/*/health/history")
}

/// `<prefix>/<unit>/preflight`.
pub fn preflight(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/preflight")
}

/// `<prefix>/*/preflight`.
pub fn preflight_all(prefix: &str) -> String {
    format!("{prefix}/*/preflight")
}

/// `<prefix>/<unit>/maintenance`.
pub fn maintenance(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/maintenance")
}

/// `<prefix>/*/maintenance`.
pub fn maintenance_all(prefix: &str) -> String {
    format!("{prefix}/*/maintenance")
}

/// `<prefix>/<unit>/alert`: the unit's alert events.
pub fn alert(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/alert")
}

/// `<prefix>/*/alert`.
pub fn alert_all(prefix: &str) -> String {
    format!("{prefix}/*/alert")
}

/// `<prefix>/<unit>/alerts`: the unit's alerts (queryable, read only).
pub fn alerts(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/alerts")
}

/// `<prefix>/*/alerts`.
pub fn alerts_all(prefix: &str) -> String {
    format!("{prefix}/*/alerts")
}

/// `<prefix>/<unit>/alerts/command`: acknowledge or shelve one of the unit's alerts (queryable, an `AlertCommand`
/// payload). A key of its own, so that access control can let a role read the alerts and not act on them.
pub fn alert_command(prefix: &str, unit: &str) -> String {
    format!("{prefix}/{unit}/alerts/command")
}

/// `<prefix>/*/alerts/command`.
pub fn alert_command_all(prefix: &str) -> String {
    format!("{prefix}/*/alerts/command")
}

/// `<prefix>/alive/node/<name>`.
pub fn node_token(prefix: &str, name: &str) -> String {
    format!("{prefix}/alive/node/{name}")
}

/// `<prefix>/alive/unit/<unit>`.
pub fn unit_token(prefix: &str, unit: &str) -> String {
    format!("{prefix}/alive/unit/{unit}")
}

/// `<prefix>/status`: the fleet's status ([`crate::FleetStatus`]), served and published by the prognostics node.
pub fn fleet_status(prefix: &str) -> String {
    format!("{prefix}/status")
}

/// `<prefix>/alive/node/*`: every node's liveliness token.
pub fn node_token_all(prefix: &str) -> String {
    format!("{prefix}/alive/node/*")
}

/// `<prefix>/status/<node>`.
pub fn status(prefix: &str, node: &str) -> String {
    format!("{prefix}/status/{node}")
}

/// The id of a liveliness token key `<prefix>/alive/<kind>/<id>`, validated by `validate`.
fn id_of_token(
    prefix: &str,
    kind: &str,
    key: &str,
    validate: fn(&str, &str) -> Result<(), ProtoError>,
) -> Result<String, ProtoError> {
    let head = format!("{prefix}/alive/{kind}/");
    let id = key.strip_prefix(&head).ok_or_else(|| ProtoError::Invalid {
        field: "key".into(),
        reason: format!("`{key}` is not a {kind} token `{head}<{kind}>`"),
    })?;
    validate(kind, id)?;
    Ok(id.to_owned())
}

/// The unit id of a unit's liveliness token key `<prefix>/alive/unit/<unit>`, validated.
pub fn unit_of_token(prefix: &str, key: &str) -> Result<String, ProtoError> {
    id_of_token(prefix, "unit", key, validate_unit)
}

/// The node name of a node's liveliness token key `<prefix>/alive/node/<node>`, validated.
pub fn node_of_token(prefix: &str, key: &str) -> Result<String, ProtoError> {
    id_of_token(prefix, "node", key, validate_id)
}

/// The unit id of a per-unit key `<prefix>/<unit>/...`, validated.
pub fn unit_of(prefix: &str, key: &str) -> Result<String, ProtoError> {
    let rest = key.strip_prefix(prefix).and_then(|r| r.strip_prefix('/')).ok_or_else(|| ProtoError::Invalid {
        field: "key".into(),
        reason: format!("`{key}` is not under `{prefix}/`"),
    })?;
    let unit = rest.split('/').next().unwrap_or("");
    validate_unit("unit", unit)?;
    Ok(unit.to_owned())
}
