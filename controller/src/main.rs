//! The `controller` command line.

plant::binary_main! {
    name: "controller",
    about: "Three-stage swing-up controller for the cart with a double inverted pendulum",
    commands: {
        /// Run the closed loop in-process (plant simulator + controller), no bus.
        Simulate(controller::simulate_cli::Args) => controller::simulate_cli::run,
        /// Run the controller process on the iceoryx2 bus.
        Run(controller::runner::RunArgs) => controller::runner::run,
        /// A calibration run on the bus: small safe cart motions around hanging, then the run ends.
        Excite(controller::excite_cli::ExciteArgs) => controller::excite_cli::run,
        /// Identify the rig from a calibration recording or trajectory CSV; write its model file.
        Identify(controller::identify_cli::IdentifyArgs) => controller::identify_cli::run,
    }
}
