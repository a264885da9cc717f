//! The control law's cost, in ns: each stage, the supervisor, the velocity estimator, and a
//! whole `Controller::step`, on states along a real swing-up (so every branch is exercised
//! as it is in the loop). `cargo bench -p bench --bench control_law`.

use std::hint::black_box;

use controller::closed_loop::{RunConfig, run};
use controller::estimator::Estimator;
use controller::laws::{self, Stage1State, Stage2State};
use controller::supervisor::Supervisor;
use controller::{Config, Controller, Measurement};
use criterion::measurement::WallTime;
use criterion::{BatchSize, BenchmarkGroup, Criterion, criterion_group, criterion_main};
use plant::{Model, StateVector};

/// States of a nominal in-process swing-up, every 10th step, angles wrapped as the law sees them.
fn trajectory_states() -> (Vec<f64>, Vec<StateVector>) {
    let config = Config::load("default").expect("default preset");
    let mut cfg = RunConfig::new(config);
    cfg.record = true;
    let result = run(&cfg).expect("closed loop runs");
    let mut times = Vec::new();
    let mut states = Vec::new();
    for row in result.trajectory.iter().step_by(10) {
        let mut s = StateVector::from_column_slice(&row.x);
        s[2] = plant::model::wrap_angle(s[2]);
        s[4] = plant::model::wrap_angle(s[4]);
        times.push(row.t);
        states.push(s);
    }
    (times, states)
}

fn benches(c: &mut Criterion) {
    let config = Config::load("default").expect("default preset");
    let (times, states) = trajectory_states();
    let mut group = c.benchmark_group("control_law");
    bench_stages(&mut group, &config, &times, &states);
    bench_controller(&mut group, &config, &times, &states);
    group.finish();
}

/// Each stage's law, the supervisor and the estimator alone, on states along the swing-up.
fn bench_stages(
    group: &mut BenchmarkGroup<'_, WallTime>,
    config: &Config,
    times: &[f64],
    states: &[StateVector],
) {
    let model = Model::new(config.model);
    let lqr = *controller::Controller::new(config.clone())
        .expect("LQR gain")
        .lqr_gain();
    let n = states.len();
    let mut i = 0usize;
    let mut st1 = Stage1State::default();
    group.bench_function("stage1_energy_relay", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            black_box(laws::stage1(
                &model,
                &config.stage1,
                &mut st1,
                black_box(&states[i]),
            ))
        })
    });
    let mut st2 = Stage2State::default();
    group.bench_function("stage2_hold_and_quasi_car", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            black_box(
                laws::stage2(
                    &model,
                    &config.stage2,
                    config.supervisor.sigma,
                    &mut st2,
                    black_box(&states[i]),
                    config.period_s,
                )
                .u,
            )
        })
    });
    group.bench_function("stage3_lqr", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            black_box(laws::stage3(
                &config.stage3,
                &lqr,
                black_box(&states[i]),
                0.0,
            ))
        })
    });
    group.bench_function("supervisor_decide", |b| {
        b.iter_batched_ref(
            || Supervisor::new(config.supervisor),
            |sup| {
                i = (i + 1) % n;
                black_box(sup.decide(times[i], black_box(&states[i])))
            },
            BatchSize::SmallInput,
        )
    });
    let mut est = Estimator::new(model, config.period_s, &config.estimator);
    group.bench_function("estimator_update", |b| {
        b.iter(|| {
            i = (i + 1) % n;
            let s = &states[i];
            black_box(est.update(black_box([s[0], s[2], s[4]]), 1.0))
        })
    });
}

/// A whole step along the swing-up, in order (the supervisor sees a consistent history), with
/// measured and with estimated velocities.
fn bench_controller(
    group: &mut BenchmarkGroup<'_, WallTime>,
    config: &Config,
    times: &[f64],
    states: &[StateVector],
) {
    let n = states.len();
    let measurements: Vec<Measurement> = times
        .iter()
        .zip(states)
        .map(|(t, s)| Measurement {
            t: *t,
            x: [s[0], s[1], s[2], s[3], s[4], s[5]],
            velocities_valid: true,
        })
        .collect();
    let mut ctl = Controller::new(config.clone()).expect("controller");
    let mut k = 0usize;
    group.bench_function("controller_step", |b| {
        b.iter(|| {
            if k == n {
                k = 0;
                ctl.reset();
            }
            let out = ctl.step(black_box(&measurements[k]));
            k += 1;
            black_box(out)
        })
    });
    let mut ctl_est = Controller::new(config.clone()).expect("controller");
    let mut k = 0usize;
    group.bench_function("controller_step_estimated_velocities", |b| {
        b.iter(|| {
            if k == n {
                k = 0;
                ctl_est.reset();
            }
            let mut m = measurements[k];
            m.velocities_valid = false;
            let out = ctl_est.step(black_box(&m));
            k += 1;
            black_box(out)
        })
    });
}

criterion_group!(control_law, benches);
criterion_main!(control_law);
