//! The command line: every subcommand and its flags, and the dispatch to `commands/`.

use std::path::PathBuf;

use clap::{Parser, Subcommand};
use recall_node::Connection;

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
    /// Run a grid of runs (configs/experiments/*.toml), resumable: finished runs are skipped.
    Experiment(ExperimentArgs),
    /// The paper's table: maximum average test return per algorithm and task version.
    Table(TableArgs),
    /// Learning curves of runs (mean ± std over seeds) as PNG and SVG.
    Plot(PlotArgs),
    /// Test trained agents on other sensor models and history lengths (cross-evaluation).
    Eval(EvalArgs),
    /// Write a trained actor as an ONNX graph, to run the policy without Recall.
    Export(ExportArgs),
    /// Run a Zenoh router for roles in separate processes to meet at.
    Router(RouterArgs),
    /// Run one role of a run in this process (`recall env serve` is the simulator-env role).
    #[command(flatten)]
    Role(RoleCommand),
    /// Exit 0 if a role of the run is up (its liveliness token is on the router), 1 if
    /// not: a container health check, or a look by hand.
    Health {
        /// The role to look for; `router` checks only that the router answers.
        #[arg(long, value_enum)]
        role: HealthRole,
        /// The run name (its key prefix `recall/<run>/`); not needed for `router`.
        #[arg(long)]
        run: Option<String>,
        /// Only a process of this host counts (an env server or actor that named itself
        /// `<role>-<host>-<pid>`): a container's own health check.
        #[arg(long)]
        here: bool,
        /// How long to wait for an answer, in seconds.
        #[arg(long, default_value_t = 3.0)]
        timeout: f64,
        #[command(flatten)]
        connection: Connection,
    },
    /// Ask the run's replay servers to write a snapshot now (those started with --data).
    Snapshot {
        /// The run name (its key prefix `recall/<run>/`).
        #[arg(long)]
        run: String,
        #[command(flatten)]
        connection: Connection,
    },
    /// Print a run's metrics live (`recall/<run>/metrics/**`) until its learner finishes the run.
    Watch {
        /// The run name (its key prefix `recall/<run>/`).
        #[arg(long)]
        run: String,
        /// Print the raw JSON of each metric.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        connection: Connection,
    },
    /// Print every command's help as Markdown: the source of docs/cli.md.
    #[command(hide = true)]
    CliReference,
}

#[derive(Debug, clap::Args)]
pub struct RouterArgs {
    /// Require credentials: a file of `USER:PASSWORD` lines, one user per role
    /// (`learner`, `replay`, `env`, `actor`, `evaluator`, `operator`, `viewer`, `router`),
    /// each given only its role's rights (docs/security.md).
    #[arg(long, value_name = "FILE")]
    pub users: Option<PathBuf>,
    /// With --users: the run the rights are on (default: every run).
    #[arg(long, requires = "users")]
    pub run: Option<String>,
    /// With --users: the Zenoh ids of routers this one connects to (`--connect`), which
    /// carry everything; comma-separated, empty for none. Routers log in where they
    /// connect, so the one connected to is known here only by its id (its `--zid`).
    #[arg(long, value_name = "ZID,...", value_delimiter = ',', requires = "users")]
    pub upstream_id: Vec<String>,
    /// With --users and `tls/` endpoints: require every session's certificate (mutual TLS),
    /// and give a user its rights only when its certificate's common name is its name.
    #[arg(long, requires_all = ["users", "tls_cert"])]
    pub mtls: bool,
    /// This router's Zenoh id, in hex (default: a random one; empty for the default).
    #[arg(long, value_name = "HEX")]
    pub zid: Option<String>,
    /// Listen beyond loopback without --users: anyone who reaches this router can then
    /// stop, feed or read every run on it.
    #[arg(long, conflicts_with = "users")]
    pub open: bool,
    #[command(flatten)]
    pub connection: Connection,
}

/// What `recall health` looks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum HealthRole {
    Router,
    Env,
    Actor,
    Replay,
    Learner,
    Evaluator,
}

/// The roles, one per process.
#[derive(Debug, Subcommand)]
pub enum RoleCommand {
    /// Rollout worker: claim an instance, act, send transitions to the replay server.
    Actor {
        #[command(flatten)]
        args: RoleArgs,
        /// Worker index: its id is `actor<index>` and its random streams derive from it.
        /// Without it the actor names itself after its host and process
        /// (`actor-<host>-<pid>`), so replicas started alike never collide.
        #[arg(long)]
        index: Option<u64>,
        /// Environment instances to drive, acting on them all with one batched forward
        /// pass per step (sets `node.envs_per_actor`). Lane `i` has the id `<id>.<i>` and
        /// acts as the one-instance actor of index `index·K + i` would.
        #[arg(long, value_name = "K")]
        envs: Option<usize>,
    },
    /// Replay server: store transitions, answer sample requests under the rate limiter.
    Replay {
        #[command(flatten)]
        args: RoleArgs,
        #[arg(long, default_value = "replay0")]
        id: String,
        /// Keep snapshots and a journal here, and reload them on start, so a restarted
        /// server has every transition it acknowledged (without it, a restart starts empty).
        #[arg(long, value_name = "DIR")]
        data: Option<PathBuf>,
        /// With --data: move the snapshot and journal found there to DIR/previous/ and
        /// start with an empty store (also over a snapshot that cannot be read).
        #[arg(long, requires = "data")]
        fresh: bool,
    },
    /// Learner: update the networks, publish parameters, record the run directory.
    Learner {
        #[command(flatten)]
        args: RoleArgs,
        #[arg(long, default_value = "learner0")]
        id: String,
        /// Where the run directory (named after the run) is created. A learner whose run
        /// directory holds a checkpoint resumes from it.
        #[arg(long, default_value = "runs")]
        runs_dir: PathBuf,
        /// Start the run over even if its directory holds a checkpoint.
        #[arg(long)]
        fresh: bool,
    },
    /// Evaluator: deterministic test episodes at the end of every epoch.
    Evaluator {
        #[command(flatten)]
        args: RoleArgs,
        #[arg(long, default_value = "evaluator0")]
        id: String,
    },
}

/// What every role process takes: the run config, the run name, the connection.
#[derive(Debug, Clone, clap::Args)]
pub struct RoleArgs {
    /// The run's TOML config; give every role of a run the same one.
    pub config: Option<PathBuf>,
    /// Override one config key; may be repeated.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub overrides: Vec<String>,
    /// The run name, the key prefix `recall/<run>/` (default: exp_name).
    #[arg(long)]
    pub run: Option<String>,
    #[command(flatten)]
    pub connection: Connection,
}

#[derive(Debug, clap::Args)]
pub struct ExperimentArgs {
    /// The grid file: algorithms × tasks × sensor models × seeds (× swept keys).
    pub grid: PathBuf,
    /// Runs at a time (each is one `recall train` process).
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// Where the run directories go (default: runs/<grid file name>).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// List the runs, finished or not, with the command of each; run nothing.
    #[arg(long)]
    pub dry_run: bool,
}

/// The runs a table or a plot is made of.
#[derive(Debug, clap::Args)]
pub struct RunSelection {
    /// Run directories, or directories above them.
    #[arg(required = true)]
    pub dirs: Vec<PathBuf>,
    /// Leave out the runs that end before their train.total_steps and have no `done`
    /// marker (a grid still going), instead of counting them with the epochs they have.
    #[arg(long)]
    pub finished: bool,
}

#[derive(Debug, clap::Args)]
pub struct TableArgs {
    #[command(flatten)]
    pub runs: RunSelection,
    /// Write the table as CSV (one line per algorithm and task version) to this file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Write the Markdown table to this file instead of printing it.
    #[arg(long)]
    pub markdown: Option<PathBuf>,
    /// Write each run's entry (the value it adds to its cell) as CSV, one line per run,
    /// to this file.
    #[arg(long, value_name = "PATH")]
    pub per_run: Option<PathBuf>,
    /// Make each run's entry the mean of its last N epochs' test return instead of its
    /// best epoch's (the paper's statistic, which a lucky epoch lifts). Epochs without a
    /// test return are skipped.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub last: Option<u32>,
    /// Make each run's entry its value at epoch N (counted from 1, as progress.txt's Epoch
    /// column): where runs stand at one point of training. Runs without a value there are
    /// left out and named.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..), conflicts_with = "last")]
    pub epoch: Option<u32>,
    /// The progress column the table is made of, e.g. TestDistance (for
    /// AverageTestDistance): each run enters its maximum, its last N epochs' mean, or its
    /// value at epoch N.
    #[arg(long, default_value = "AverageTestEpRet")]
    pub column: String,
}

#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    #[command(flatten)]
    pub runs: RunSelection,
    /// Writes <OUT>.png and <OUT>.svg.
    #[arg(long)]
    pub out: PathBuf,
    /// The progress column to plot, e.g. ActExtractedMemory (for AverageActExtractedMemory).
    #[arg(long, default_value = "AverageTestEpRet")]
    pub column: String,
    /// Also draws each seed's curve as a thin line: where seeds part ways (one stuck, one
    /// solved), the mean and its band hide it.
    #[arg(long)]
    pub seeds: bool,
}

#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// A run directory, or a checkpoint file in one.
    pub path: PathBuf,
    /// Where to write the ONNX model of the actor.
    #[arg(long, value_name = "FILE")]
    pub onnx: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Run directories (or directories above them), or checkpoint files.
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Where to evaluate: task names, or sensor models put on each run's own task
    /// (e.g. `MDP,POMDP-FLK(0.2)`); default: the run's own task.
    #[arg(long = "task", visible_alias = "tasks", value_delimiter = ',')]
    pub tasks: Vec<String>,
    /// History lengths to act with (e.g. `0,1,3,5`); default: the one the run trained with.
    #[arg(long = "history-length", visible_alias = "history-lengths", value_delimiter = ',')]
    pub history_lengths: Vec<usize>,
    /// Deterministic test episodes per evaluation.
    #[arg(long, default_value_t = recall_lab::eval::DEFAULT_EPISODES)]
    pub episodes: usize,
    /// Seeds the episodes' start states and sensor noise.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// One JSON object per evaluation instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also write <OUT>.csv and the figures <OUT>-sensors and <OUT>-history (PNG and SVG).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run nothing: read the evaluations a grid's `[eval]` stored in the run directories
    /// (`eval.jsonl`), e.g. of runs kept without their checkpoints.
    #[arg(long, conflicts_with_all = ["tasks", "history_lengths", "episodes", "seed"])]
    pub stored: bool,
}

#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Actor ↔ env step exchange between two processes, beside a raw Zenoh ping-pong.
    Step {
        #[arg(long, default_value_t = 5000)]
        steps: usize,
    },
    /// Replay ingest from synthetic actors while a learner samples (batch 100, l = 5).
    Replay {
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Synthetic actor threads sending chunks of 50 HalfCheetah transitions.
        #[arg(long, default_value_t = 4)]
        actors: usize,
    },
    /// A replay snapshot of a full store of HalfCheetah transitions, written between inserts
    /// and samples as the replay server writes one, then loaded back.
    Snapshot {
        #[arg(long, default_value_t = 1_000_000)]
        transitions: usize,
        /// Where the snapshot is written (a temporary directory in it, removed after).
        #[arg(long, value_name = "DIR")]
        dir: Option<PathBuf>,
    },
    /// Actor ↔ env step exchange through a router: open, with logins, and with logins over
    /// mutual TLS.
    SecureStep {
        #[arg(long, default_value_t = 5000)]
        steps: usize,
        /// The folder `deploy/make-secrets.sh --out DIR` wrote.
        #[arg(long, value_name = "DIR")]
        secrets: PathBuf,
    },
    /// From publishing a parameter snapshot to the last listener process holding it.
    Broadcast {
        #[arg(long, default_value_t = 8)]
        listeners: usize,
        #[arg(long, default_value_t = 20)]
        rounds: usize,
    },
    /// Simulated actors (no physics, no forward pass) sending recorded transitions through
    /// a real router and replay server, while parameters are broadcast to them all.
    Fleet {
        /// Fleet sizes, one row each.
        #[arg(long, value_delimiter = ',', default_value = "16,64,256")]
        actors: Vec<usize>,
        /// Environment steps per second each simulated actor sends.
        #[arg(long, default_value_t = 100.0)]
        rate: f64,
        /// Seconds measured per fleet size.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
    },
    /// Distributed runs (router, env server, replay, learner, actors as processes) with
    /// more and more actors: steps/s, updates/s, the ratio held, where the time goes; and
    /// a plot of both rates.
    Scaling {
        #[arg(long, default_value = "Hopper")]
        task: String,
        #[arg(long, value_delimiter = ',', default_value = "td3,lstm-td3")]
        algos: Vec<String>,
        /// Actor processes, one run each.
        #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
        actors: Vec<usize>,
        /// Environments each actor drives (`recall actor --envs`).
        #[arg(long, value_delimiter = ',', default_value = "1,8")]
        envs: Vec<usize>,
        /// Seconds measured per run, once the learner is updating.
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// The figure's path without extension (PNG and SVG are written).
        #[arg(long, value_name = "PREFIX", default_value = "bench-scaling")]
        plot: PathBuf,
        /// No learner updates: the initial policy acts every step and nothing holds the
        /// actors back, so the actors and env servers are measured alone.
        #[arg(long)]
        acting_only: bool,
        /// Batches the learner owes per stored transition (`replay.samples_per_insert`):
        /// below 1 the actors rather than the learner limit the run.
        #[arg(long, default_value_t = 1.0)]
        samples_per_insert: f64,
    },
    /// Environment steps per second of `recall train` with 1 and 2 actors.
    EndToEnd {
        #[arg(long, default_value_t = 4000)]
        steps: usize,
    },
    /// The raw ping-pong's other end (started by `recall bench step`).
    #[command(hide = true)]
    Pong {
        #[command(flatten)]
        connection: Connection,
    },
    /// A broadcast listener (started by `recall bench broadcast`).
    #[command(hide = true)]
    Listen {
        #[arg(long)]
        index: usize,
        #[command(flatten)]
        connection: Connection,
    },
    /// Learner updates per second at HalfCheetah's sizes, 1 and 2 threads, with time shares.
    Learner {
        /// Seconds of updates per case.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Measure one case in this process (used by the full run, one child per case).
        #[arg(long)]
        case: Option<String>,
        /// The case's `train.threads` (with --case).
        #[arg(long, default_value_t = 1, requires = "case")]
        threads: usize,
        /// The LSTM-TD3 cases' network sizes: Recall's defaults, or the reference code's
        /// (CFE [128, 128], PI [128], critics' history without past actions).
        #[arg(long, value_enum, default_value_t = commands::bench::Layout::Recall)]
        layout: commands::bench::Layout,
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
    /// Also listen on this Zenoh endpoint (e.g. `tcp/0.0.0.0:7447`) so others can watch
    /// the run's metrics; may be repeated.
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
}

#[derive(Debug, Subcommand)]
#[allow(clippy::large_enum_variant, reason = "parsed once, at start")]
pub enum EnvCommand {
    /// The simulator-env role: serve instances of the run's task to actors over Zenoh.
    Serve {
        #[command(flatten)]
        args: RoleArgs,
        /// This server's id (instances are `<id>_<i>`); default `env-<host>-<pid>`, so
        /// replicas started alike never collide.
        #[arg(long)]
        id: Option<String>,
        #[arg(long, default_value_t = 1)]
        instances: usize,
    },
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
    /// Serve a task over standard input and output, one JSON object per line, so a program
    /// in another language can train on it: the task's spec first, then one reply for each
    /// `{"reset": SEED}` or `{"step": [ACTION...]}`; a bad request gets `{"error": ...}`.
    Stdio {
        /// A task name with an optional sensor model, e.g. `InvertedPendulum/POMDP-FLK(0.2)`.
        task: String,
    },
    /// The task's dynamics signature, as a run records it in `config.json`: one JSON line,
    /// `{"task": NAME, "task_signature": [...]}`, to check a kept run against this build or
    /// to add the signature to a run made before runs recorded it.
    Signature {
        /// A task name with an optional sensor model, e.g. `Hopper/POMDP-RSM(0.1)`.
        task: String,
    },
}

impl Cli {
    /// Role processes log what they do; `train` keeps its progress bar clean.
    pub fn default_log_filter(&self) -> &'static str {
        match self.command {
            Command::Router(_) | Command::Role(_) | Command::Env(EnvCommand::Serve { .. }) => {
                "recall=info,recall_node=info,warn"
            }
            // A health check says yes or no; its answer is the exit status and one line.
            Command::Health { .. } => "off",
            _ => "recall=info,warn",
        }
    }
}

pub fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Train(args) => commands::train::run(args),
        Command::Router(args) => commands::roles::router(&args),
        Command::Role(role) => commands::roles::run(role),
        Command::Health { role, run, here, timeout, connection } => {
            commands::health::run(role, run.as_deref(), here, timeout, &connection)
        }
        Command::Snapshot { run, connection } => commands::health::request_snapshot(&run, &connection),
        Command::Watch { run, json, connection } => commands::watch::run(&run, &connection, json),
        Command::CliReference => {
            print!("{}", commands::cli_reference::markdown());
            Ok(())
        }
        Command::Experiment(args) => commands::experiment::run(args),
        Command::Table(args) => commands::table::run(args),
        Command::Plot(args) => commands::plot::run(args),
        Command::Eval(args) => commands::eval::run(args),
        Command::Export(args) => commands::export::run(args),
        Command::Bench(BenchCommand::Learner { seconds, case: Some(case), threads, layout }) => {
            commands::bench::learner_case(&case, seconds, threads, layout)
        }
        Command::Bench(BenchCommand::Learner { seconds, case: None, layout, .. }) => {
            commands::bench::learner(seconds, layout)
        }
        Command::Bench(BenchCommand::Step { steps }) => commands::bench_net::step(steps),
        Command::Bench(BenchCommand::Snapshot { transitions, dir }) => {
            commands::bench_snapshot::run(transitions, dir.as_deref())
        }
        Command::Bench(BenchCommand::Replay { seconds, actors }) => commands::bench_net::replay(seconds, actors),
        Command::Bench(BenchCommand::SecureStep { steps, secrets }) => {
            commands::bench_net::secure_step(steps, &secrets)
        }
        Command::Bench(BenchCommand::Broadcast { listeners, rounds }) => {
            commands::bench_net::broadcast(listeners, rounds)
        }
        Command::Bench(BenchCommand::Fleet { actors, rate, seconds }) => {
            commands::bench_fleet::fleet(&actors, rate, seconds)
        }
        Command::Bench(BenchCommand::Scaling {
            task,
            algos,
            actors,
            envs,
            seconds,
            plot,
            acting_only,
            samples_per_insert,
        }) => {
            let sweep = commands::bench_scaling::Sweep {
                task: &task,
                algos: &algos,
                actors: &actors,
                envs: &envs,
                seconds,
                plot: &plot,
                acting_only,
                samples_per_insert,
            };
            commands::bench_scaling::scaling(&sweep)
        }
        Command::Bench(BenchCommand::EndToEnd { steps }) => commands::bench_net::end_to_end(steps),
        Command::Bench(BenchCommand::Pong { connection }) => commands::bench_net::pong(&connection),
        Command::Bench(BenchCommand::Listen { index, connection }) => commands::bench_net::listen(&connection, index),
        Command::Env(EnvCommand::Serve { args, id, instances }) => {
            commands::roles::serve_env(&args, id.as_deref(), instances)
        }
        Command::Env(EnvCommand::List { json }) => commands::env::list(json),
        Command::Env(EnvCommand::Rollout { task, seed, actions, max_steps }) => {
            commands::env::rollout(&task, seed, actions.as_deref(), max_steps)
        }
        Command::Env(EnvCommand::Stdio { task }) => commands::env::stdio(&task),
        Command::Env(EnvCommand::Signature { task }) => commands::env::signature(&task),
    }
}
