//! `eha sim`: run one test sequence and print the trace as CSV or JSON.

use anyhow::{bail, Context};
use clap::{Args, ValueEnum};
use eha_campaigns::trace_out;
use eha_model::{
    simulate, DetailedModel, Excitation, FaultLevels, FaultMapping, MonitorModel, Params, TestSequence, Tolerances,
};
use eha_model::{Conditions, Operating};
use std::io::{BufWriter, Write};

/// Which test to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TestKind {
    /// Closed-loop position step.
    Step,
    /// Closed-loop position ramp (slow: stick-slip; fast: speed limit).
    Ramp,
    /// Closed-loop position sine.
    Sine,
    /// Open-loop current step.
    OlStep,
    /// Open-loop current sine.
    OlSine,
}

/// Which model to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelKind {
    /// The detailed model with faults, friction, sensors.
    Detailed,
    /// The simplified nominal monitoring model.
    Monitor,
}

/// Output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Format {
    /// CSV with header `t,com,cor,xs,xj,...`.
    Csv,
    /// One JSON object: metadata and one array per column.
    Json,
}

/// Arguments of `eha sim`.
#[derive(Debug, Args)]
pub struct SimArgs {
    /// Test sequence.
    #[arg(long, value_enum, default_value = "step")]
    test: TestKind,
    /// Amplitude: metres for closed-loop tests, amperes for open-loop ones
    /// [defaults: step 0.005 m, ramp 0.0002 m, sine 0.001 m, ol-step 0.005 A, ol-sine 0.005 A].
    #[arg(long, allow_negative_numbers = true)]
    amplitude: Option<f64>,
    /// Frequency of the sine tests, Hz [defaults: sine 2, ol-sine 5].
    #[arg(long, allow_negative_numbers = true)]
    frequency: Option<f64>,
    /// Ramp rate, m/s [default 5e-5: slow enough for stick-slip; try 0.5 with --amplitude 0.02 for the speed limit].
    #[arg(long, allow_negative_numbers = true)]
    slope: Option<f64>,
    /// Simulated duration, s [defaults: 0.5; ramp: time to reach the amplitude plus 0.5 s; sines: 1].
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// Time at which the excitation starts, s.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    start: f64,
    /// External load on the jack, N (positive opposes positive motion).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    load: f64,
    /// Supply pressure as a fraction of the unit's nominal, dimensionless (the preflight's last ramp pair runs at 0.5).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    supply: f64,
    /// Oil temperature, °C [default: 40, the temperature the parameter file holds at; configs/conditions.toml].
    #[arg(long, allow_negative_numbers = true)]
    oil_temperature: Option<f64>,
    /// A fault and its severity in [0, 1], e.g. `--fault spool_friction=0.5`; repeatable.
    #[arg(long = "fault", value_name = "NAME=LEVEL")]
    faults: Vec<String>,
    /// Model to run.
    #[arg(long, value_enum, default_value = "detailed")]
    model: ModelKind,
    /// Seed of the sensor noise (and of the unit's variability with --unit-variability).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Draw this unit's manufacturing tolerances, supply and offsets from the seed (configs/variability.toml).
    #[arg(long)]
    unit_variability: bool,
    /// Output rate, Hz.
    #[arg(long, default_value_t = 2000.0, allow_negative_numbers = true)]
    rate: f64,
    /// Integration step of the detailed model, s [default from the parameter file: 1e-5].
    #[arg(long, allow_negative_numbers = true)]
    dt: Option<f64>,
    /// Nominal parameter file (format of configs/nominal.toml) instead of the built-in one.
    #[arg(long, value_name = "FILE")]
    params: Option<std::path::PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value = "csv")]
    format: Format,
}

fn positive(name: &str, v: f64) -> anyhow::Result<f64> {
    if !(v > 0.0 && v.is_finite()) {
        bail!("--{name} must be a positive number, got {v}");
    }
    Ok(v)
}

fn sequence(args: &SimArgs) -> anyhow::Result<TestSequence> {
    let frequency = args.frequency.map(|f| positive("frequency", f)).transpose()?;
    if let Some(s) = args.slope {
        if s == 0.0 || !s.is_finite() {
            bail!("--slope must be a non-zero number, got {s}");
        }
    }
    if let Some(a) = args.amplitude {
        if !a.is_finite() {
            bail!("--amplitude must be a finite number, got {a}");
        }
    }
    let (excitation, default_duration) = match args.test {
        TestKind::Step => (Excitation::Step { amplitude: args.amplitude.unwrap_or(5e-3) }, 0.5),
        TestKind::Ramp => {
            let amplitude = args.amplitude.unwrap_or(0.2e-3);
            let slope = args.slope.unwrap_or(5e-5);
            (Excitation::Ramp { slope, amplitude }, amplitude.abs() / slope.abs() + 0.5)
        }
        TestKind::Sine => {
            (Excitation::Sine { amplitude: args.amplitude.unwrap_or(1e-3), frequency: frequency.unwrap_or(2.0) }, 1.0)
        }
        TestKind::OlStep => (Excitation::OlStep { amplitude: args.amplitude.unwrap_or(5e-3) }, 0.5),
        TestKind::OlSine => {
            (Excitation::OlSine { amplitude: args.amplitude.unwrap_or(5e-3), frequency: frequency.unwrap_or(5.0) }, 1.0)
        }
    };
    let duration = positive("duration", args.duration.unwrap_or(default_duration))?;
    if !(args.start >= 0.0 && args.start.is_finite()) {
        bail!("--start must be >= 0, got {}", args.start);
    }
    if !args.load.is_finite() {
        bail!("--load must be a finite number, got {}", args.load);
    }
    let supply = positive("supply", args.supply)?;
    let mut seq = TestSequence::new(excitation, duration + args.start);
    seq.start = args.start;
    seq.load = args.load;
    seq.supply.mean = supply;
    seq.validate().context("invalid test sequence")?;
    Ok(seq)
}

/// Runs `eha sim`.
pub fn run(args: SimArgs) -> anyhow::Result<()> {
    let rate = positive("rate", args.rate)?;
    let mut faults = FaultLevels::NONE;
    for f in &args.faults {
        faults.apply_assignment(f).with_context(|| format!("invalid --fault `{f}`"))?;
    }
    let seq = sequence(&args)?;
    let mut params = match &args.params {
        None => Params::nominal(),
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading --params {}", path.display()))?;
            Params::from_toml_str(&text, FaultMapping::default())
                .with_context(|| format!("invalid --params {}", path.display()))?
        }
    };
    if let Some(dt) = args.dt {
        params.dt = positive("dt", dt)?;
        params.control_rate = params.control_rate.min(1.0 / params.dt);
        params.validate().context("invalid --dt")?;
    }
    if args.unit_variability {
        params = params.with_variability(&Tolerances::default(), args.seed);
    }
    let operating = Operating::default();
    let t = args.oil_temperature.unwrap_or(operating.fluid.reference_temperature_c);
    params = operating
        .params_at(&params, &Conditions { oil_temperature_c: t, supply_ratio: 1.0 })
        .context("--oil-temperature")?;
    // The check's supply is the sequence's (`--supply`).
    let conditions = Conditions { oil_temperature_c: t, supply_ratio: seq.supply.mean };
    let max_rate = match args.model {
        ModelKind::Detailed => 1.0 / params.dt,
        ModelKind::Monitor => 1.0 / eha_model::monitor::MONITOR_DT,
    };
    if rate > max_rate * (1.0 + 1e-9) {
        bail!("--rate {rate} Hz exceeds the model's integration rate {max_rate} Hz");
    }
    tracing::info!(test = ?args.test, model = ?args.model, ?faults, seed = args.seed, "simulating");
    let trace = match args.model {
        ModelKind::Detailed => {
            let mut m = DetailedModel::new(&params, &faults, args.seed).context("building the detailed model")?;
            simulate(&mut m, &seq, rate)
        }
        ModelKind::Monitor => simulate(&mut MonitorModel::nominal(&params), &seq, rate),
    }
    .context("simulation failed")?;
    let stdout = std::io::stdout().lock();
    let mut out = BufWriter::new(stdout);
    match args.format {
        Format::Csv => trace_out::write_csv(&mut out, &trace)?,
        Format::Json => {
            let (test, model) = (format!("{:?}", args.test).to_lowercase(), format!("{:?}", args.model).to_lowercase());
            let info = trace_out::TraceInfo {
                test: &test,
                model: &model,
                seed: args.seed,
                rate_hz: args.rate,
                duration_s: seq.duration,
                faults: &faults,
                conditions,
            };
            trace_out::write_json(&mut out, &trace, &info)?
        }
    }
    out.flush()?;
    Ok(())
}
