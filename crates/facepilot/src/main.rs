//! `facepilot`: drive a robot with your face. A thin CLI over the workspace's crates.

mod cmd;

use clap::{Parser, Subcommand};

/// Drive a robot with your face.
#[derive(Parser, Debug)]
#[command(name = "facepilot", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once per run: the size of its largest arguments costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Subcommand, Debug)]
enum Command {
    /// The whole system on one machine: simulator, synthetic actor, recognizer, link; a summary.
    Demo(cmd::demo::DemoArgs),
    /// Parameters per part and multiply-adds per frame and per clip of the GBA network.
    Info(cmd::info::InfoArgs),
    /// Run the GBA network on a clip stored as .npy (B, T, 3, S, S) f32, already normalised.
    Predict(cmd::predict::PredictArgs),
    /// Write the synthetic face-gesture data set (FaceGest folder layout).
    Gen(cmd::generate::GenArgs),
    /// Turn a data folder's frames into the luma-and-mesh input (a face mesh's lines over the
    /// luminance), for a model trained with `train --input luma-mesh`.
    MeshInput(cmd::mesh_input::MeshInputArgs),
    /// Train the GBA network on a data folder (early stopping, checkpoints, k-fold).
    Train(cmd::train::TrainArgs),
    /// Personal enrollment: a guided session of your own gestures (or a labelled recording)
    /// fine-tunes a model of your face, with a profile calibrated on your rest.
    Enroll(cmd::enroll::EnrollArgs),
    /// Measure a model's BatchNorm statistics again on real faces (photographs, recordings; no
    /// labels) mixed with drawn ones: a model for real cameras.
    Adapt(cmd::adapt::AdaptArgs),
    /// Evaluate a model on a data folder: accuracy, per-class table, confusion matrix, curves.
    Eval(cmd::eval::EvalArgs),
    /// Score a labelled recording (a real video): face found, commands right, wrong and
    /// unintended, face-lost delay.
    EvalVideo(cmd::eval_video::EvalVideoArgs),
    /// Benchmarks: the model, the command link, the simulator.
    Bench(cmd::bench::BenchArgs),
    /// The robot simulator, one TCP (and UDP) port per robot.
    Sim(cmd::sim::SimArgs),
    /// Send one-shot commands to a robot and print the acks as JSON.
    Send(cmd::send::SendArgs),
    /// Drive a robot: from frames through the recognizer (--source), or the keyboard (--keyboard).
    Control(cmd::control::ControlArgs),
    /// Serve the link for a microcontroller robot on a serial port.
    Robot(cmd::robot::RobotArgs),
    /// Convert a recording in the old format to an MCAP session recording.
    ConvertReplay(cmd::convert_replay::ConvertReplayArgs),
}

fn main() -> std::process::ExitCode {
    // `facepilot … | head` closes our stdout early: end quietly, as other command-line tools
    // do, instead of panicking on the next print.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of SIGPIPE, before any other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Info(a) => cmd::info::run(a),
        Command::Demo(a) => cmd::demo::run(a),
        Command::Predict(a) => cmd::predict::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Gen(a) => cmd::generate::run(a),
        Command::MeshInput(a) => cmd::mesh_input::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Enroll(a) => cmd::enroll::run(a),
        Command::Adapt(a) => cmd::adapt::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::EvalVideo(a) => cmd::eval_video::run(a),
        Command::Sim(a) => cmd::sim::run(a),
        Command::Send(a) => cmd::send::run(a),
        Command::Control(a) => cmd::control::run(a),
        Command::Robot(a) => cmd::robot::run(a),
        Command::ConvertReplay(a) => cmd::convert_replay::run(a),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
