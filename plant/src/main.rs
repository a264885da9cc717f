//! The `plant` command line.

plant::binary_main! {
    name: "plant",
    about: "Cart with a double inverted pendulum: simulator and plant process",
    commands: {
        /// Integrate an open-loop input file offline and write the trajectory.
        Simulate(plant::offline::SimulateArgs) => plant::offline::run,
        /// Run the plant process on the iceoryx2 bus.
        Run(plant::runner::RunArgs) => plant::runner::run,
        /// Feed a recording's states to a controller (lockstep) and compare its commands bit for bit.
        Replay(plant::replay::ReplayArgs) => plant::replay::run,
        /// Summarise a recording, or convert it to CSV or MCAP.
        Recording(plant::replay::RecordingArgs) => plant::replay::recording_command,
    }
}
