//! The `bench` command line.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "bench",
    version,
    about = "Benchmark harness and one-command swing-up demo"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The loop at rising rates in both wake-up modes: misses beyond the floor, highest clean rate.
    Sweep(bench::sweep::SweepArgs),
    /// The swing-up from hanging, plant and controller as two pinned processes (the demo).
    Swingup(bench::swingup::SwingupArgs),
    /// The loop (plant + controller, real-time, pinned) beside its floors measured in the same run.
    Loop(bench::loop_cmd::LoopArgs),
    /// Measure only the floors (bare periodic loop, raw iceoryx2 ping-pong).
    Floors(bench::floors_cmd::FloorsArgs),
    /// Long real-time soak (default 10 min at 1 kHz): memory growth, every miss and gap, invariants.
    Soak(bench::soak::SoakArgs),
    /// Fault-injection campaign: fault classes x seeds, plant and controller as processes.
    Faults(bench::faults_cmd::FaultsArgs),
    /// Join the JSON reports of a campaign's shards (`bench faults --shard K/N`) into one.
    FaultsMerge(bench::faults_cmd::shard::MergeArgs),
    /// In-process Monte Carlo campaign (random rigs or mismatches), whole or one shard of it.
    Campaign(bench::campaign::CampaignArgs),
    /// Join the JSON reports of a campaign's shards (`bench campaign --shard K/N`) into one.
    CampaignMerge(bench::campaign::CampaignMergeArgs),
    /// Calibrate a rig: excitation run, identification, swing-up with the identified model.
    Calibrate(bench::calibrate::CalibrateArgs),
    /// Record a running loop to an MCAP file (Foxglove): an extra subscriber, never a publisher.
    Monitor(bench::monitor::MonitorArgs),
    /// The same loop over iceoryx2, a Unix socket, UDP and a raw shared-memory floor, by payload.
    Transports(bench::transports::TransportsArgs),
    /// One side of a `bench transports` loop (spawned by the harness).
    #[command(name = "__transport-peer", hide = true)]
    TransportPeer(bench::transports::peer::PeerArgs),
    /// Forward a loop between this host's bus and Zenoh (`dip/<loop>/state`, `.../command`).
    #[cfg(feature = "bridge")]
    Bridge(bench::bridge::BridgeArgs),
    /// The pong side of the ping-pong floor (spawned by the harness).
    #[command(name = "__pong", hide = true)]
    Pong(bench::floor_pingpong::PongArgs),
}

fn main() -> ExitCode {
    let cli: Cli = plant::runtime::flags::parse("bench");
    let result = match cli.command {
        Cmd::Swingup(args) => bench::swingup::run(args),
        Cmd::Sweep(args) => bench::sweep::run(args),
        Cmd::Loop(args) => bench::loop_cmd::run(args),
        Cmd::Floors(args) => bench::floors_cmd::run(args),
        Cmd::Faults(args) => bench::faults_cmd::run(args),
        Cmd::FaultsMerge(args) => bench::faults_cmd::shard::run(args),
        Cmd::Soak(args) => bench::soak::run(args),
        Cmd::Campaign(args) => bench::campaign::run(args),
        Cmd::CampaignMerge(args) => bench::campaign::merge_command(args),
        Cmd::Calibrate(args) => bench::calibrate::run(args),
        Cmd::Monitor(args) => bench::monitor::run(args),
        Cmd::Transports(args) => bench::transports::run(args),
        Cmd::TransportPeer(args) => {
            bench::transports::peer::peer_main(args).map(|()| ExitCode::SUCCESS)
        }
        #[cfg(feature = "bridge")]
        Cmd::Bridge(args) => bench::bridge::run(args),
        Cmd::Pong(args) => bench::floor_pingpong::pong_main(args).map(|()| ExitCode::SUCCESS),
    };
    plant::runtime::flags::exit_code("bench", result)
}
