//! One role per process: `recall router`, `recall env serve`, `recall actor`,
//! `recall replay`, `recall learner`, `recall evaluator`, all taking the same connection
//! flags. The
//! learner also records the run (its directory and progress table) and stops every
//! role when the last epoch is written, or when the last test never comes after its
//! learner finished (an error that names what it waited for).

use anyhow::Context;
use recall_config::RunConfig;
use recall_node::recorder::{FirstEpoch, LearnerDone};
use recall_node::{Connection, Mode, RunContext, StopSignal, actor, env_server, evaluator, learner, recorder, replay};
use recall_train::RunDir;
use tracing::info;
use zenoh::Wait;

use crate::cli::{RoleArgs, RoleCommand};
use crate::commands::shutdown;
use crate::commands::train::{QuietLog, key_safe};

pub fn router(connection: &Connection) -> anyhow::Result<()> {
    let session = connection.open(Mode::Router)?;
    let stop = StopSignal::default();
    shutdown::on_ctrl_c(stop.clone());
    info!(zid = %session.zid(), listen = ?connection.listen, "router up");
    eprintln!("router up");
    while !stop.is_stopped() {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    session.close().wait().map_err(|e| anyhow::anyhow!("closing the router: {e}"))
}

pub fn serve_env(args: &RoleArgs, id: &str, instances: usize) -> anyhow::Result<()> {
    let (context, _) = join(args)?;
    let result = env_server::run(&context, id, instances);
    leave(&context)?;
    result
}

/// Opens the session and the run context a role process works in.
fn join(args: &RoleArgs) -> anyhow::Result<(RunContext, String)> {
    let config = RunConfig::load(args.config.as_deref(), &args.overrides)?;
    let run = args.run.clone().unwrap_or_else(|| key_safe(&config.exp_name));
    let session = args.connection.open(Mode::Peer)?;
    let stop = StopSignal::default();
    shutdown::on_ctrl_c(stop.clone());
    Ok((RunContext::new(session, &run, config, stop)?, run))
}

fn leave(context: &RunContext) -> anyhow::Result<()> {
    context.session.close().wait().map_err(|e| anyhow::anyhow!("closing the session: {e}"))
}

pub fn run(command: RoleCommand) -> anyhow::Result<()> {
    let (context, run) = join(command.args())?;
    let result = match &command {
        RoleCommand::Actor { index, .. } => actor::run(&context, *index),
        RoleCommand::Replay { id, .. } => replay::run(&context, id),
        RoleCommand::Evaluator { id, .. } => evaluator::run(&context, id),
        RoleCommand::Learner { id, runs_dir, resume, .. } => {
            let path = runs_dir.join(&run);
            let run_dir =
                if *resume { RunDir::reopen(&path, &context.config) } else { RunDir::create(&path, &context.config) };
            let mut run_dir = run_dir.with_context(|| format!("opening run directory {}", path.display()))?;
            let first = if *resume { FirstEpoch::NextToEnd } else { FirstEpoch::One };
            let checkpoint = Some(run_dir.checkpoint_path());
            let done = LearnerDone::default();
            std::thread::scope(|scope| {
                let learning = scope.spawn(|| {
                    let result = learner::run(&context, id, checkpoint, *resume);
                    done.set();
                    result
                });
                let records = recorder::record(&context, Some(&mut run_dir), first, &mut QuietLog, &done);
                let reason = match &records {
                    Ok(_) => "the run is over".to_string(),
                    Err(error) => format!("the learner process failed: {error:#}"),
                };
                context.broadcast_stop(&reason)?;
                context.stop.stop();
                learning.join().expect("the learner thread panicked")?;
                records.map(|_| ())
            })
        }
    };
    leave(&context)?;
    result
}

impl RoleCommand {
    fn args(&self) -> &RoleArgs {
        match self {
            RoleCommand::Actor { args, .. }
            | RoleCommand::Replay { args, .. }
            | RoleCommand::Learner { args, .. }
            | RoleCommand::Evaluator { args, .. } => args,
        }
    }
}
