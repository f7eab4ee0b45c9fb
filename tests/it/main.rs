//! System tests: the real `eha` binary as a separate process, as a user runs it.

mod cli_identify;
mod cli_recording;
mod cli_sim;
mod cli_train;
mod conditions;
mod dashboard;
mod hostile;
mod invariants;
mod metrics;
mod nodes;
mod operations;
mod processes;
mod replay;
mod secure;
mod util;
