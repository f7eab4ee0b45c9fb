//! `eha`: the command-line entry point of the EHA health-monitoring product.
//!
//! Only argument parsing, logging set-up and output formatting live here; the physics is in `eha-model`.

mod artifacts;
mod evaluate;
mod identify;
mod maps_cmd;
mod plot;
mod sim;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Health monitoring and prognostics for electrohydraulic flight-control actuators.
#[derive(Debug, Parser)]
#[command(name = "eha", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Simulate one test sequence on the detailed or the monitoring model and print the response.
    Sim(sim::SimArgs),
    /// Failure maps of the 15 fault pairs: build, inspect, plot; and the precursors' sensitivity study.
    Maps(maps_cmd::MapsArgs),
    /// Simulate one preflight on a unit with the given faults and identify them.
    Identify(identify::IdentifyArgs),
    /// Identification campaign: accuracy, interval coverage, alarms and speed of both methods.
    Evaluate(evaluate::EvaluateArgs),
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()))
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Cmd::Sim(args) => sim::run(args),
        Cmd::Maps(args) => maps_cmd::run(args),
        Cmd::Identify(args) => identify::run(args),
        Cmd::Evaluate(args) => evaluate::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            // A closed stdout (e.g. `| head`) is not an error.
            if err
                .chain()
                .any(|c| c.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe))
            {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {err:#}");
            ExitCode::from(2)
        }
    }
}
