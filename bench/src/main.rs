//! The `bench` command line.

use std::process::ExitCode;

plant::binary_main! {
    name: "bench",
    about: "Benchmark harness and one-command swing-up demo",
    commands: {
        /// The loop at rising rates in both wake-up modes: misses beyond the floor, highest clean rate.
        Sweep(bench::sweep::SweepArgs) => bench::sweep::run,
        /// The swing-up from hanging, plant and controller as two pinned processes (the demo).
        Swingup(bench::swingup::SwingupArgs) => bench::swingup::run,
        /// The loop (plant + controller, real-time, pinned) beside its floors measured in the same run.
        Loop(bench::loop_cmd::LoopArgs) => bench::loop_cmd::run,
        /// Measure only the floors (bare periodic loop, raw iceoryx2 ping-pong).
        Floors(bench::floors_cmd::FloorsArgs) => bench::floors_cmd::run,
        /// Long real-time soak (default 10 min at 1 kHz): memory growth, every miss and gap, invariants.
        Soak(bench::soak::SoakArgs) => bench::soak::run,
        /// Fault-injection campaign: fault classes x seeds, plant and controller as processes.
        Faults(bench::faults_cmd::FaultsArgs) => bench::faults_cmd::run,
        /// Join the JSON reports of a campaign's shards (`bench faults --shard K/N`) into one.
        FaultsMerge(bench::faults_cmd::shard::MergeArgs) => bench::faults_cmd::shard::run,
        /// In-process Monte Carlo campaign (random rigs or mismatches), whole or one shard of it.
        Campaign(bench::campaign::CampaignArgs) => bench::campaign::run,
        /// Join the JSON reports of a campaign's shards (`bench campaign --shard K/N`) into one.
        CampaignMerge(bench::campaign::CampaignMergeArgs) => bench::campaign::merge_command,
        /// Calibrate a rig: excitation run, identification, swing-up with the identified model.
        Calibrate(bench::calibrate::CalibrateArgs) => bench::calibrate::run,
        /// Record a running loop to an MCAP file (Foxglove): an extra subscriber, never a publisher.
        Monitor(bench::monitor::MonitorArgs) => bench::monitor::run,
        /// The same loop over iceoryx2, a Unix socket, UDP and a raw shared-memory floor, by payload.
        Transports(bench::transports::TransportsArgs) => bench::transports::run,
        /// One side of a `bench transports` loop (spawned by the harness).
        #[command(name = "__transport-peer", hide = true)]
        TransportPeer(bench::transports::peer::PeerArgs) => |args| {
            bench::transports::peer::peer_main(args).map(|()| ExitCode::SUCCESS)
        },
        /// Forward a loop between this host's bus and Zenoh (`dip/<loop>/state`, `.../command`).
        #[cfg(feature = "bridge")]
        Bridge(bench::bridge::BridgeArgs) => bench::bridge::run,
        /// The loop across a veth pair between two network namespaces, by one-way delay (root).
        #[cfg(feature = "bridge")]
        BridgeBench(bench::bridge_bench::BridgeBenchArgs) => bench::bridge_bench::run,
        /// The pong side of the ping-pong floor (spawned by the harness).
        #[command(name = "__pong", hide = true)]
        Pong(bench::floor_pingpong::PongArgs) => |args| {
            bench::floor_pingpong::pong_main(args).map(|()| ExitCode::SUCCESS)
        },
    }
}
