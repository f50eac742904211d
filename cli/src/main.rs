//! `pofd`, the one user-facing binary. Each subcommand is a thin layer over the library
//! crates; this file only parses the command line and reports errors.
//!
//! - [`commands`]: one module per command.
//! - [`config`]: the flags every training command shares, resolved into a configuration.
//! - [`bench`](mod@bench): `pofd bench ...`.
//! - [`secure`]: the TLS and token flags of servers and clients.
//! - [`signals`]: stopping on a signal. [`store_link`]: the demo store as a run's
//!   checkpoint store.

#![forbid(unsafe_code)]

mod bench;
mod commands;
mod config;
mod secure;
mod signals;
mod store_link;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use commands::{
    actor, certs, envs, eval, export, learner, plot, policy, presets, record, render, reproduce,
    store, train, up,
};

#[derive(Parser)]
#[command(
    name = "pofd",
    version,
    about = "Policy Optimization from Demonstrations"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// List the environments, their spaces and the paper's sparse reward for each.
    Envs(envs::EnvsArgs),
    /// Train a policy in one process (ppo, pofd, gail, dqfd, ddpgfd, sac or rlpd; rollouts and
    /// learner in memory).
    Train(train::TrainArgs),
    /// Train a dense-reward PPO agent only until its mean return reaches a target: the
    /// insufficient expert whose episodes become demonstrations.
    Expert(train::ExpertArgs),
    /// Record episodes of a checkpoint's policy as a demonstration file (.npz).
    Record(record::RecordArgs),
    /// List the embedded presets.
    Presets,
    /// Train with separate processes on this host: a learner and N actors over shared
    /// memory, supervised (restarted when they crash).
    Up(up::UpArgs),
    /// Ask a live policy (a learner's PolicyService): info, act, watch.
    Policy(policy::PolicyArgs),
    /// The PolicyService alone, over a checkpoint (a file, or the newest of a run in a
    /// demo store).
    Serve(policy::ServeArgs),
    /// The gRPC health check of a pofd service (exit 0 when serving).
    Health(policy::HealthArgs),
    /// The learner process of a distributed run (started by `pofd up`).
    Learner(learner::LearnerArgs),
    /// An actor process of a distributed run (started by `pofd up`).
    Actor(actor::ActorArgs),
    /// Evaluate a checkpoint's policy on fresh episodes.
    Eval(eval::EvalArgs),
    /// A checkpoint's policy as an ONNX model (onnxruntime and others run it without pofd).
    Export(export::ExportArgs),
    /// A video (GIF, or MP4 with ffmpeg) of a checkpoint's policy acting, or of a
    /// demonstration replayed; rendered offscreen, no display needed.
    Render(render::RenderArgs),
    /// Learning curves from training directories, as a PNG.
    Plot(plot::PlotArgs),
    /// The paper's Table 1 on this project's envs: demonstrator, demonstration, every method
    /// and seed, evaluation, DIR/table.md and learning-curve PNGs (resumable).
    Reproduce(reproduce::ReproduceArgs),
    /// Run the demo store: a gRPC service for demonstrations and checkpoints.
    DemoStore(store::ServeArgs),
    /// Demonstrations in a demo store.
    Demos {
        #[command(flatten)]
        store: store::StoreArgs,
        #[command(subcommand)]
        command: store::DemosCommand,
    },
    /// Checkpoints in a demo store.
    Checkpoints {
        #[command(flatten)]
        store: store::StoreArgs,
        #[command(subcommand)]
        command: store::CheckpointsCommand,
    },
    /// A development CA and TLS certificates for `--tls DIR`.
    Certs(certs::CertsArgs),
    /// A random bearer token file for `--token-file`.
    Token(certs::TokenArgs),
    /// Benchmarks.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() -> ExitCode {
    signals::quiet_on_closed_stdout();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Envs(args) => envs::run(&args),
        Command::Train(args) => train::run(&args),
        Command::Expert(args) => train::expert(&args),
        Command::Record(args) => record::run(&args),
        Command::Presets => presets::list(),
        Command::Up(args) => up::run(&args),
        Command::Learner(args) => learner::run(&args),
        Command::Policy(args) => policy::client(&args),
        Command::Serve(args) => policy::serve(&args),
        Command::Health(args) => policy::health(&args),
        Command::Actor(args) => actor::run(&args),
        Command::Eval(args) => eval::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Render(args) => render::run(&args),
        Command::Plot(args) => plot::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::DemoStore(args) => store::serve(&args),
        Command::Demos { store, command } => store::demos(&store, &command),
        Command::Checkpoints { store, command } => store::checkpoints(&store, &command),
        Command::Certs(args) => certs::run(&args),
        Command::Token(args) => certs::token(&args),
        Command::Bench(cmd) => bench::run(&cmd),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<signals::Stopped>().is_some() => {
            eprintln!("pofd: {e}");
            ExitCode::from(130)
        }
        Err(e) => {
            eprintln!("pofd: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use clap::{CommandFactory, Parser};

    /// Every flag and argument a user can see in `--help` says what it is.
    #[test]
    fn every_argument_has_help() {
        fn undocumented(cmd: &clap::Command, path: &str, found: &mut Vec<String>) {
            let path = format!("{path} {}", cmd.get_name());
            for arg in cmd.get_arguments() {
                let id = arg.get_id().as_str();
                if !arg.is_hide_set() && arg.get_help().is_none() && id != "help" && id != "version"
                {
                    found.push(format!("{path} {id}"));
                }
            }
            for sub in cmd.get_subcommands() {
                undocumented(sub, &path, found);
            }
        }
        let mut found = Vec::new();
        undocumented(&super::Cli::command(), "", &mut found);
        assert!(found.is_empty(), "arguments without help: {found:?}");
    }

    /// Returns are negative on most envs (MountainCar's are all below 0).
    #[test]
    fn a_demonstration_filter_takes_a_negative_return() {
        let cli = super::Cli::try_parse_from([
            "pofd",
            "demos",
            "ls",
            "--min-return",
            "-200",
            "--max-return",
            "-99.5",
        ])
        .expect("negative bounds parse");
        let super::Command::Demos { command, .. } = cli.command else {
            panic!("not `pofd demos`");
        };
        let crate::store::DemosCommand::Ls {
            min_return,
            max_return,
            ..
        } = command
        else {
            panic!("not `pofd demos ls`");
        };
        assert_eq!((min_return, max_return), (Some(-200.0), Some(-99.5)));
    }
}
