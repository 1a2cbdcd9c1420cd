//! The command line: every subcommand and its flags, and the dispatch to `commands/`.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::commands;

/// Memory-based deep reinforcement learning (LSTM-TD3) for partially observable robots.
#[derive(Debug, Parser)]
#[command(name = "recall", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Train one run. With no config: LSTM-TD3(5) on Pendulum/POMDP-FLK(0.2), a few minutes.
    Train(TrainArgs),
    /// Look at the tasks: list them, or roll one out step by step.
    #[command(subcommand)]
    Env(EnvCommand),
    /// Measure speed; prints figures for docs/benchmarks.md.
    #[command(subcommand)]
    Bench(BenchCommand),
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Learner updates per second at HalfCheetah's sizes, 1 and 2 threads, with time shares.
    Learner {
        /// Seconds of updates per case.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Measure one case in this process (used by the full run, one child per case).
        #[arg(long)]
        case: Option<String>,
    },
}

#[derive(Debug, clap::Args)]
pub struct TrainArgs {
    /// A TOML run config (see configs/); every key defaults to the paper's value.
    pub config: Option<PathBuf>,
    /// Override one config key, e.g. `--set algo.history_length=3`; may be repeated.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// Where run directories are created.
    #[arg(long, default_value = "runs")]
    pub runs_dir: PathBuf,
    /// Name of this run's directory (default: exp_name, task and seed).
    #[arg(long)]
    pub run_name: Option<String>,
    /// No progress bar (logs instead), as in CI.
    #[arg(long)]
    pub quiet: bool,
}

#[derive(Debug, Subcommand)]
pub enum EnvCommand {
    /// Every task with its spec.
    List {
        /// One JSON object per task instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// One episode of a task as JSON lines: the reset, then one line per step.
    Rollout {
        /// A task name with an optional sensor model, e.g. `Pendulum/POMDP-RV`.
        task: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A file with one action per line as a JSON array; random actions when absent.
        #[arg(long)]
        actions: Option<PathBuf>,
        /// Stop after this many steps even if the episode goes on.
        #[arg(long)]
        max_steps: Option<usize>,
    },
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Train(args) => commands::train::run(args),
        Command::Bench(BenchCommand::Learner { seconds, case: Some(case) }) => {
            commands::bench::learner_case(&case, seconds)
        }
        Command::Bench(BenchCommand::Learner { seconds, case: None }) => commands::bench::learner(seconds),
        Command::Env(EnvCommand::List { json }) => commands::env::list(json),
        Command::Env(EnvCommand::Rollout { task, seed, actions, max_steps }) => {
            commands::env::rollout(&task, seed, actions.as_deref(), max_steps)
        }
    }
}
