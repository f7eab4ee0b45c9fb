//! The lab: what the diagnostic probes (`examples/`) share. The probes measure why the estimator and the
//! remaining-life chain read as they do; their findings are in `docs/validation/` and `docs/decisions/`. Nothing
//! in the product depends on this crate.

pub mod bench;
pub mod trend_args;
