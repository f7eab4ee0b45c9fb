//! Speed of the models: detailed vs monitoring model, scaling with dt and duration, batch throughput.
//!
//! `cargo bench -p eha-model --bench step`. The figure of merit is "simulated seconds per wall second" of
//! the detailed model with every effect on at dt = 1e-5 s on one core (target >= 300x real time).
#![allow(missing_docs)]

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use eha_model::{
    simulate, simulate_batch, Actuator, DetailedModel, FaultLevels, MonitorModel, Params, RunSpec, TestSequence,
    Tolerances, Which,
};
use std::hint::black_box;

/// Every effect on: all six faults at mid level, variability, noise, backlash, a load, supply ripple.
fn every_effect() -> (Params, FaultLevels, TestSequence) {
    let p = Params::nominal().with_variability(&Tolerances::default(), 7);
    let faults = FaultLevels::from_array([0.5; 6]).unwrap();
    let mut seq = TestSequence::new(eha_model::Excitation::Sine { amplitude: 2e-3, frequency: 2.0 }, 1.0);
    seq.load = 2000.0;
    seq.supply.ripple = 0.02;
    seq.supply.ripple_frequency = 400.0;
    (p, faults, seq)
}

/// Runs `duration` s of `seq`, recording only 10 samples per second (the cost is the stepping itself).
fn run_steps(m: &mut impl Actuator, seq: &TestSequence, duration: f64) {
    let mut seq = *seq;
    seq.duration = duration;
    black_box(simulate(m, &seq, 10.0).unwrap());
}

fn models(c: &mut Criterion) {
    let (p, faults, seq) = every_effect();
    let mut g = c.benchmark_group("one_simulated_second");
    g.sample_size(20);
    g.bench_function("detailed_dt1e-5", |b| {
        b.iter(|| {
            let mut m = DetailedModel::new(&p, &faults, 1).unwrap();
            run_steps(&mut m, &seq, 1.0);
        })
    });
    g.bench_function("detailed_dt1e-5_with_trace_2kHz", |b| {
        b.iter(|| {
            let mut m = DetailedModel::new(&p, &faults, 1).unwrap();
            black_box(simulate(&mut m, &seq, 2000.0).unwrap());
        })
    });
    g.bench_function("monitor_dt1e-4", |b| {
        b.iter(|| {
            let mut m = MonitorModel::nominal(&p);
            run_steps(&mut m, &seq, 1.0);
        })
    });
    g.finish();

    let mut g = c.benchmark_group("detailed_dt_scaling_1s");
    g.sample_size(10);
    for dt in [5e-6, 1e-5, 2e-5] {
        let mut pd = p.clone();
        pd.dt = dt;
        g.bench_with_input(BenchmarkId::from_parameter(dt), &pd, |b, pd| {
            b.iter(|| {
                let mut m = DetailedModel::new(pd, &faults, 1).unwrap();
                run_steps(&mut m, &seq, 1.0);
            })
        });
    }
    g.finish();

    let mut g = c.benchmark_group("detailed_duration_scaling");
    g.sample_size(10);
    for d in [0.1, 1.0, 4.0] {
        g.throughput(Throughput::Elements((d / 1e-5) as u64));
        g.bench_with_input(BenchmarkId::from_parameter(d), &d, |b, &d| {
            b.iter(|| {
                let mut m = DetailedModel::new(&p, &faults, 1).unwrap();
                run_steps(&mut m, &seq, d);
            })
        });
    }
    g.finish();

    // Many parameter sets at once: 32 preflight steps (0.5 s each) on all cores vs one core.
    let runs: Vec<RunSpec> = (0..32)
        .map(|i| RunSpec {
            params: Params::nominal().with_variability(&Tolerances::default(), i),
            faults: FaultLevels::from_array([(i % 5) as f64 / 4.0; 6]).unwrap(),
            noise_seed: i,
            model: Which::Detailed,
            sequence: TestSequence::default_step(),
            rate: 2000.0,
        })
        .collect();
    let mut g = c.benchmark_group("batch_32_steps");
    g.sample_size(10);
    g.throughput(Throughput::Elements(runs.len() as u64));
    g.bench_function("simulate_batch_all_cores", |b| b.iter(|| black_box(simulate_batch(&runs))));
    g.bench_function("sequential_one_core", |b| {
        b.iter(|| {
            for r in &runs {
                let mut m = DetailedModel::new(&r.params, &r.faults, r.noise_seed).unwrap();
                black_box(simulate(&mut m, &r.sequence, r.rate).unwrap());
            }
        })
    });
    g.finish();
}

criterion_group!(benches, models);
criterion_main!(benches);
