//! `bench transports`: what shared memory buys. The same two-process lockstep loop (the
//! plant's State out, the real control law, the Command back; [`peer`]) over iceoryx2
//! zero-copy publish-subscribe ([`iox_link`]), a Unix domain socket and UDP on loopback
//! ([`socket_link`]), and the physical floor, a spin flag in a shared mapping ([`shm_floor`]),
//! in both wake-up modes where the transport has them; then the frame grows by a payload the
//! plant writes in place each step, read whole or as a region of interest ([`link`]); then
//! iceoryx2 loops side by side. Every loop must reproduce the in-process closed loop bit for
//! bit. Then the real-time part ([`realtime_runs`]): the same loops paced by the clock
//! ([`paced`]), side by side, and a rate sweep. `orchestrate` starts the peers, `report` is
//! the JSON's schema, `render` and `realtime_render` the tables and plots.

pub mod iox_link;
pub mod link;
pub mod orchestrate;
pub mod paced;
pub mod peer;
pub mod realtime_render;
pub mod realtime_runs;
pub mod render;
pub mod report;
pub mod shm_floor;
pub mod socket_link;

use std::process::ExitCode;

use plant::runtime::flags::within;

use crate::WaitMode;
use crate::outputs::{OutputArgs, PlotArgs};
use crate::stats::Ratios;
use link::{ReadMode, Transport};
use orchestrate::{LoopOutcome, LoopSpec, RunSettings};
use report::{CaseReport, CaseRounds, Reference, ScaleLoop, ScaleReport, TransportsReport};

/// Arguments of `bench transports`.
#[derive(Debug, clap::Args)]
#[command(mut_arg("out_dir", |a| a.help(
    "Directory of `report.json` and the plots (default `out/transports-<UTC stamp>`)"
)))]
pub struct TransportsArgs {
    /// Lockstep steps of every loop [10, 10000000].
    #[arg(long, default_value_t = 5000, value_parser = within(10u64, 10_000_000))]
    pub steps: u64,
    /// Rounds of the lockstep cases [1, 100]: each round runs every case once, the floor of
    /// each payload first, and a case's ratio to the floor is taken against its own round's.
    #[arg(long, default_value_t = 1, value_parser = within(1usize, 100))]
    pub rounds: usize,
    /// Transports to compare.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "shm,iox,uds,udp"
    )]
    pub transports: Vec<Transport>,
    /// Wake-up modes (the floor only spins).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "spin,event")]
    pub waits: Vec<WaitMode>,
    /// Extra payload sizes, bytes, each [0, 67108864].
    #[arg(long, value_delimiter = ',', default_value = "0,1024,65536,1048576,4194304",
          value_parser = within(0usize, 64 << 20))]
    pub payloads: Vec<usize>,
    /// How the controller reads the payload.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "full,roi")]
    pub reads: Vec<ReadMode>,
    /// Numbers of iceoryx2 loops side by side, each [0, 64] (0: no side-by-side runs).
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8",
          value_parser = within(0usize, 64))]
    pub loops: Vec<usize>,
    /// Wake-up of the side-by-side loops (more loops than cores want blocking).
    #[arg(long, value_enum, default_value_t = WaitMode::Event)]
    pub scale_wait: WaitMode,
    /// CPU of every plant [0, 1023].
    #[arg(long, default_value_t = 0, value_parser = within(0usize, 1023))]
    pub plant_cpu: usize,
    /// CPU of every controller [0, 1023].
    #[arg(long, default_value_t = 1, value_parser = within(0usize, 1023))]
    pub controller_cpu: usize,
    #[command(flatten)]
    pub realtime: realtime_runs::RealtimeArgs,
    #[command(flatten)]
    pub outputs: OutputArgs,
    #[command(flatten)]
    pub plots: PlotArgs,
}

/// The cases of a run, in the order they run: per payload and read mode, the floor first,
/// then every other transport in each wake-up mode it has.
pub fn cases(args: &TransportsArgs) -> Vec<LoopSpec> {
    let mut transports = args.transports.clone();
    transports.sort();
    transports.dedup();
    let mut out = Vec::new();
    for &payload in &args.payloads {
        for &read in &args.reads {
            for &transport in &transports {
                for &wait in &args.waits {
                    if wait == WaitMode::Event && !transport.can_block() {
                        continue;
                    }
                    let spec = LoopSpec {
                        transport,
                        wait,
                        payload,
                        read,
                    };
                    if !out.contains(&spec) {
                        out.push(spec);
                    }
                }
            }
        }
    }
    // The floor of each payload before the transports measured against it.
    out.sort_by_key(|s| (s.payload, s.read, s.transport != Transport::Shm));
    out
}

/// Why a case cannot run on this machine, if it cannot: UDP queues a frame as datagrams in
/// the receive buffer, which `net.core.rmem_max` caps (the kernel doubles it for overhead;
/// the socket side asks for the frame and half again).
pub fn skip_reason(spec: &LoopSpec) -> Option<String> {
    if spec.transport != Transport::Udp {
        return None;
    }
    let rmem_max: usize = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
        .ok()?
        .trim()
        .parse()
        .ok()?;
    let frame = size_of::<bus_types::State>() + spec.payload;
    (2 * rmem_max < frame + frame / 2).then(|| {
        format!("net.core.rmem_max {rmem_max} cannot queue a {frame}-byte frame as UDP datagrams")
    })
}

/// The in-process closed loop of `steps` steps: what every transport must reproduce.
pub fn reference(steps: u64) -> anyhow::Result<Reference> {
    let config = controller::Config::load("default")?;
    let mut run = controller::closed_loop::RunConfig::new(config);
    run.duration_s = steps as f64 * run.controller.period_s;
    run.record = true;
    let result = controller::closed_loop::run(&run)?;
    let digest = result.trajectory.iter().fold(peer::DIGEST_START, |d, row| {
        peer::digest_command(d, row.u, row.stage as u32, 0)
    });
    Ok(Reference {
        final_state: result.summary.final_state,
        command_digest: digest,
    })
}

fn matches(reference: &Reference, o: &LoopOutcome) -> bool {
    let bits = |x: &[f64; 6]| x.map(f64::to_bits);
    bits(&o.plant.final_state) == bits(&reference.final_state)
        && o.plant.command_digest == reference.command_digest
        && o.plant.holds == 0
}

fn steps_per_s(o: &LoopOutcome) -> f64 {
    o.plant.steps as f64 / (o.plant.elapsed_ns.max(1) as f64 * 1e-9)
}

fn case_report(
    spec: &LoopSpec,
    round: usize,
    outcome: anyhow::Result<LoopOutcome>,
    r: &Reference,
) -> CaseReport {
    let mut case = CaseReport {
        round,
        transport: spec.transport,
        wait: spec.wait,
        payload_bytes: spec.payload,
        read: spec.read,
        frame_bytes: size_of::<bus_types::State>() + spec.payload,
        outcome: "ok".into(),
        error: None,
        steps_per_s: None,
        round_trip: None,
        controller_time: None,
        law: None,
        vs_floor: None,
        payload_mismatches: None,
        matches_reference: None,
        command_digest: None,
        final_state: None,
    };
    match outcome {
        Err(e) => {
            case.outcome = "error".into();
            case.error = Some(format!("{e:#}"));
        }
        Ok(o) => {
            case.steps_per_s = Some(steps_per_s(&o));
            case.round_trip = Some(o.plant.round_trip);
            case.controller_time = Some(o.plant.controller_time);
            case.law = Some(o.controller.law);
            case.payload_mismatches = Some(o.controller.payload_mismatches);
            case.matches_reference = Some(matches(r, &o));
            case.command_digest = Some(o.plant.command_digest);
            case.final_state = Some(o.plant.final_state);
        }
    }
    case
}

/// Puts each case's round trip beside the floor's of the same payload, read mode and round.
fn add_floor_ratios(cases: &mut [CaseReport]) {
    let floors: Vec<_> = cases
        .iter()
        .filter(|c| c.transport == Transport::Shm)
        .filter_map(|c| Some((c.payload_bytes, c.read, c.round, c.round_trip?)))
        .collect();
    for case in cases.iter_mut() {
        let floor = floors
            .iter()
            .find(|(p, r, k, _)| *p == case.payload_bytes && *r == case.read && *k == case.round);
        if let (Some((_, _, _, floor)), Some(rt)) = (floor, &case.round_trip) {
            case.vs_floor = Some(Ratios::of(rt, floor));
        }
    }
}

fn scale_report(
    loops: usize,
    wait: WaitMode,
    outcome: anyhow::Result<Vec<LoopOutcome>>,
    r: &Reference,
) -> ScaleReport {
    let mut report = ScaleReport {
        loops,
        wait,
        payload_bytes: 0,
        outcome: "ok".into(),
        error: None,
        aggregate_steps_per_s: None,
        per_loop: Vec::new(),
        all_match_reference: None,
    };
    match outcome {
        Err(e) => {
            report.outcome = "error".into();
            report.error = Some(format!("{e:#}"));
        }
        Ok(outcomes) => {
            let steps: u64 = outcomes.iter().map(|o| o.plant.steps).sum();
            let longest = outcomes
                .iter()
                .map(|o| o.plant.elapsed_ns)
                .max()
                .unwrap_or(1);
            report.aggregate_steps_per_s = Some(steps as f64 / (longest.max(1) as f64 * 1e-9));
            report.per_loop = outcomes
                .iter()
                .map(|o| ScaleLoop {
                    loop_name: o.loop_name.clone(),
                    steps_per_s: steps_per_s(o),
                    round_trip: o.plant.round_trip,
                    payload_mismatches: o.controller.payload_mismatches,
                    matches_reference: matches(r, o),
                })
                .collect();
            report.all_match_reference = Some(report.per_loop.iter().all(|l| l.matches_reference));
        }
    }
    report
}

/// Every lockstep case of every round, in the order they ran.
fn lockstep_cases(
    args: &TransportsArgs,
    settings: &RunSettings,
    reference: &Reference,
) -> Vec<CaseReport> {
    let mut reports = Vec::new();
    for round in 0..args.rounds {
        for spec in cases(args) {
            let of_rounds = if args.rounds > 1 {
                format!(", round {}/{}", round + 1, args.rounds)
            } else {
                String::new()
            };
            eprintln!(
                "bench transports: {} {} payload {} B, {} read{of_rounds}",
                spec.transport.as_str(),
                spec.wait.as_str(),
                spec.payload,
                spec.read.as_str()
            );
            if let Some(why) = skip_reason(&spec) {
                let mut case = case_report(&spec, round, Err(anyhow::anyhow!("{why}")), reference);
                case.outcome = "skipped".into();
                reports.push(case);
                continue;
            }
            let outcome = orchestrate::run_loops("case", &[spec], settings)
                .and_then(|mut v| v.pop().ok_or_else(|| anyhow::anyhow!("no outcome")));
            reports.push(case_report(&spec, round, outcome, reference));
        }
    }
    reports
}

/// Runs `bench transports`.
pub fn run(args: TransportsArgs) -> anyhow::Result<ExitCode> {
    realtime_runs::validate(&args.realtime)?;
    let out_dir = args.outputs.prepare("transports")?;
    let settings = RunSettings {
        steps: args.steps,
        warmup: args.steps / 10,
        plant_cpu: Some(args.plant_cpu),
        controller_cpu: Some(args.controller_cpu),
        rate_hz: None,
    };
    let reference = reference(args.steps)?;
    let mut reports = lockstep_cases(&args, &settings, &reference);
    add_floor_ratios(&mut reports);
    let rounds = CaseRounds::of_all(&reports);
    let mut scale = Vec::new();
    for &n in args.loops.iter().filter(|&&n| n > 0) {
        eprintln!(
            "bench transports: {n} iceoryx2 loop(s) side by side, {}",
            args.scale_wait.as_str()
        );
        let spec = LoopSpec {
            transport: Transport::Iox,
            wait: args.scale_wait,
            payload: 0,
            read: ReadMode::Full,
        };
        let outcome = orchestrate::run_loops("scale", &vec![spec; n], &settings);
        scale.push(scale_report(n, args.scale_wait, outcome, &reference));
    }
    let realtime = realtime_runs::run(
        &args.realtime,
        &args.transports,
        &args.waits,
        &args.loops,
        args.scale_wait,
        &settings,
    )?;
    let report = TransportsReport {
        schema: report::SCHEMA.into(),
        utc: crate::report::utc_now(),
        environment: crate::environment::capture(
            settings.plant_cpu,
            settings.controller_cpu,
            crate::environment::Granted::default(),
        ),
        steps: settings.steps,
        warmup_steps: settings.warmup,
        reference,
        rounds: args.rounds,
        cases: reports,
        over_rounds: rounds,
        scale,
        realtime,
    };
    println!("{}", render::table(&report));
    if let Some(rt) = &report.realtime {
        println!("{}", realtime_render::table(rt));
    }
    let mut failures = render::write_outputs(
        &report,
        &out_dir,
        args.outputs.json.as_deref(),
        args.plots.no_plots,
    );
    if let Some(rt) = report.realtime.as_ref().filter(|_| !args.plots.no_plots) {
        failures.extend(realtime_render::write_plot(rt, &out_dir));
    }
    let mut bad = render::problems(&report);
    bad.extend(report.realtime.iter().flat_map(realtime_render::problems));
    for line in failures.iter().chain(&bad) {
        eprintln!("bench transports: error: {line}");
    }
    if !failures.is_empty() || !bad.is_empty() {
        return Ok(ExitCode::from(1));
    }
    println!("wrote {}", out_dir.display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        args: TransportsArgs,
    }

    fn args(extra: &[&str]) -> TransportsArgs {
        Cli::parse_from(std::iter::once("t").chain(extra.iter().copied())).args
    }

    #[test]
    fn each_payload_and_read_runs_its_floor_first_and_the_floor_only_spins() {
        let all = cases(&args(&[
            "--payloads",
            "0,1024",
            "--transports",
            "udp,shm,iox,iox",
        ]));
        // 2 payloads x 2 reads x (floor + 2 transports x 2 wake-ups).
        assert_eq!(all.len(), 2 * 2 * 5);
        for group in all.chunks(5) {
            assert_eq!(group[0].transport, Transport::Shm);
            assert_eq!(group[0].wait, WaitMode::Spin);
            assert!(group[1..].iter().all(|s| s.transport != Transport::Shm));
            assert!(
                group
                    .iter()
                    .all(|s| (s.payload, s.read) == (group[0].payload, group[0].read))
            );
        }
        let floor_event = cases(&args(&["--transports", "shm", "--waits", "event"]));
        assert!(floor_event.is_empty());
    }

    #[test]
    fn a_case_over_rounds_names_its_first_failed_round() {
        let spec = LoopSpec {
            transport: Transport::Udp,
            wait: WaitMode::Spin,
            payload: 0,
            read: ReadMode::Full,
        };
        let r = Reference {
            final_state: [0.0; 6],
            command_digest: 0,
        };
        let mut skipped = case_report(&spec, 0, Err(anyhow::anyhow!("no room")), &r);
        skipped.outcome = "skipped".into();
        let failed = case_report(&spec, 1, Err(anyhow::anyhow!("peer lost")), &r);
        let over = CaseRounds::of_all(&[skipped, failed]);
        assert_eq!(over.len(), 1);
        assert_eq!((over[0].rounds, over[0].ok_rounds), (2, 0));
        assert_eq!(over[0].first_failure.as_deref(), Some("skipped: no room"));
        assert!(over[0].vs_floor_p50.is_none());
    }

    #[test]
    fn only_udp_can_be_skipped() {
        let spec = |transport| LoopSpec {
            transport,
            wait: WaitMode::Spin,
            payload: 64 << 20,
            read: ReadMode::Full,
        };
        assert_eq!(skip_reason(&spec(Transport::Uds)), None);
        assert_eq!(skip_reason(&spec(Transport::Iox)), None);
        let small = LoopSpec {
            payload: 0,
            ..spec(Transport::Udp)
        };
        assert_eq!(skip_reason(&small), None);
    }
}
