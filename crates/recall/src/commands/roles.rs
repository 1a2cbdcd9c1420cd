//! One role per process: `recall router`, `recall env serve`, `recall actor`,
//! `recall replay`, `recall learner`, `recall evaluator`, all taking the same connection
//! flags. The learner also records the run (its directory and progress table), resumes
//! it from the directory's checkpoint when there is one, and stops every role when the
//! last epoch is written, or when the last test never comes after its learner finished
//! (an error that names what it waited for). A learner stopped by a signal stops alone,
//! so a restarted one carries on with the same run.
//!
//! `recall router --users FILE` requires credentials and gives each role's user only its
//! rights ([`access`]); a router listening beyond loopback without it refuses to start
//! unless told `--open`.
//!
//! Replicas started with the same command line (scaled containers) tell themselves apart
//! by their host and process: an env server or actor given no id is named
//! `<role>-<host>-<pid>`.

use std::path::Path;

use anyhow::{Context, bail};
use recall_config::RunConfig;
use recall_node::access::Identity;
use recall_node::recorder::{FirstEpoch, LearnerDone};
use recall_node::{Mode, RunContext, StopSignal, access, actor, env_server, evaluator, learner, recorder, replay};
use recall_run::RunDir;
use tracing::{info, warn};
use zenoh::Wait;

use crate::cli::{RoleArgs, RoleCommand, RouterArgs};
use crate::commands::shutdown;
use crate::commands::train::{QuietLog, key_safe};

pub fn router(args: &RouterArgs) -> anyhow::Result<()> {
    let connection = &args.connection;
    let mut config = connection.zenoh_config(Mode::Router)?;
    if let Some(zid) = args.zid.as_deref().filter(|z| !z.is_empty()) {
        config.insert_json5("id", &serde_json::to_string(zid)?).map_err(|e| anyhow::anyhow!("--zid {zid}: {e}"))?;
    }
    let upstream: Vec<String> = args.upstream_id.iter().filter(|z| !z.is_empty()).cloned().collect();
    match &args.users {
        Some(users) => {
            let identity = if args.mtls { Identity::LoginAndCertificate } else { Identity::Login };
            secure(&mut config, users, args.run.as_deref(), identity, &upstream)?
        }
        None if !args.open && !connection.listen.iter().all(|e| on_loopback(e)) => bail!(
            "refusing to listen on {} without --users: anyone who reaches it could stop, feed or read every \
             run (docs/security.md); give --users FILE, or --open if that is what you want",
            connection.listen.join(", ")
        ),
        None => {}
    }
    config
        .insert_json5("low_pass_filter", &access::size_limits().to_string())
        .map_err(|e| anyhow::anyhow!("the size limits: {e}"))?;
    let session = zenoh::open(config).wait().map_err(|e| anyhow::anyhow!("starting the router: {e}"))?;
    let stop = StopSignal::default();
    shutdown::on_stop_signal(stop.clone());
    info!(zid = %session.zid(), listen = ?connection.listen, secured = args.users.is_some(), "router up");
    eprintln!("router up");
    while !stop.is_stopped() {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    session.close().wait().map_err(|e| anyhow::anyhow!("closing the router: {e}"))
}

/// Requires the users of `users` (a Zenoh user-password dictionary) and gives each the
/// rights of its role ([`access`]), on `run` or on every run, and the routers of ids
/// `upstream` everything.
fn secure(
    config: &mut zenoh::Config,
    users: &Path,
    run: Option<&str>,
    identity: Identity,
    upstream: &[String],
) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(users)
        .map_err(|e| anyhow::anyhow!("--users {}: cannot read it: {e}", users.display()))?;
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let Some((user, _)) = line.split_once(':') else {
            bail!("--users {} line {}: expected USER:PASSWORD", users.display(), n + 1);
        };
        if !access::users().any(|known| known == user) {
            warn!(user, "--users names a user with no role: it may log in but do nothing");
        }
    }
    let dictionary = serde_json::to_string(&users.display().to_string())?;
    config
        .insert_json5("transport/auth/usrpwd/dictionary_file", &dictionary)
        .map_err(|e| anyhow::anyhow!("--users: {e}"))?;
    config
        .insert_json5("transport/link/tls/enable_mtls", &(identity == Identity::LoginAndCertificate).to_string())
        .map_err(|e| anyhow::anyhow!("--mtls: {e}"))?;
    config
        .insert_json5("access_control", &access::access_control(run, identity, upstream).to_string())
        .map_err(|e| anyhow::anyhow!("the generated access control: {e}"))
}

/// Whether a `--listen` endpoint only takes connections from this host.
fn on_loopback(endpoint: &str) -> bool {
    let address = endpoint.split_once('/').map_or(endpoint, |(_, address)| address);
    let host = address.rsplit_once(':').map_or(address, |(host, _)| host);
    host == "localhost" || host == "[::1]" || host.parse::<std::net::Ipv4Addr>().is_ok_and(|ip| ip.is_loopback())
}

pub fn serve_env(args: &RoleArgs, id: Option<&str>, instances: usize) -> anyhow::Result<()> {
    let (context, _) = join(args)?;
    let id = id.map_or_else(|| replica_id("env"), str::to_string);
    let result = env_server::run(&context, &id, instances);
    leave(&context)?;
    result
}

/// Opens the session and the run context a role process works in.
fn join(args: &RoleArgs) -> anyhow::Result<(RunContext, String)> {
    let config = RunConfig::load(args.config.as_deref(), &args.overrides)?;
    let run = args.run.clone().unwrap_or_else(|| key_safe(&config.exp_name));
    let session = args.connection.open(Mode::Peer)?;
    let stop = StopSignal::default();
    shutdown::on_stop_signal(stop.clone());
    Ok((RunContext::new(session, &run, config, stop)?, run))
}

fn leave(context: &RunContext) -> anyhow::Result<()> {
    context.session.close().wait().map_err(|e| anyhow::anyhow!("closing the session: {e}"))
}

/// `<role>-<host>-<pid>`, a key chunk unique among the processes of a deployment.
fn replica_id(role: &str) -> String {
    format!("{}{}", replica_prefix(role), std::process::id())
}

/// `<role>-<host>-`: what the ids of this host's replicas of `role` start with.
pub fn replica_prefix(role: &str) -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname").unwrap_or_default();
    let host: String =
        host.trim().chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' { c } else { '-' }).collect();
    let host = if host.is_empty() { "host".to_string() } else { host };
    format!("{role}-{host}-")
}

/// The index an actor's random streams derive from: its own, or a hash of its id (FNV-1a,
/// the same on every build) when it named itself.
fn actor_identity(index: Option<u64>) -> (String, u64) {
    match index {
        Some(index) => (format!("actor{index}"), index),
        None => {
            let id = replica_id("actor");
            let hash = id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
            (id, hash)
        }
    }
}

pub fn run(command: RoleCommand) -> anyhow::Result<()> {
    let mut args = command.args().clone();
    if let RoleCommand::Actor { envs: Some(envs), .. } = &command {
        args.overrides.push(format!("node.envs_per_actor={envs}"));
    }
    let (context, run) = join(&args)?;
    let result = match &command {
        RoleCommand::Actor { index, .. } => {
            let (id, index) = actor_identity(*index);
            actor::run(&context, &id, index)
        }
        RoleCommand::Replay { id, data, fresh, .. } => {
            let data = data.clone().map(|path| replay::DataDir { path, fresh: *fresh });
            replay::run(&context, id, data.as_ref())
        }
        RoleCommand::Evaluator { id, .. } => evaluator::run(&context, id),
        RoleCommand::Learner { id, runs_dir, fresh, .. } => learn(&context, id, &runs_dir.join(&run), *fresh),
    };
    leave(&context)?;
    result
}

/// The learner and the run's recorder. It resumes when the run directory holds a
/// checkpoint (unless `fresh`); when the run is over it tells every role to stop.
fn learn(context: &RunContext, id: &str, path: &Path, fresh: bool) -> anyhow::Result<()> {
    let checkpoint = RunDir::checkpoint_path_in(path);
    let resume = !fresh && checkpoint.exists();
    let run_dir = if resume {
        info!(checkpoint = %checkpoint.display(), "the run directory holds a checkpoint: resuming the run");
        RunDir::reopen(path, &context.config)
    } else {
        RunDir::create(path, &context.config)
    };
    let mut run_dir = run_dir.with_context(|| format!("opening run directory {}", path.display()))?;
    let first = if resume { FirstEpoch::NextToEnd } else { FirstEpoch::One };
    let checkpoint = Some(run_dir.checkpoint_path());
    let done = LearnerDone::default();
    // Listening before the learner starts: a resumed learner first sends again the update
    // reports of the epoch it was stopped in.
    let listening = recorder::listen(context)?;
    std::thread::scope(|scope| {
        let learning = scope.spawn(|| {
            let result = learner::run(context, id, checkpoint, resume);
            done.set();
            result
        });
        let records = recorder::record(context, listening, Some(&mut run_dir), first, &mut QuietLog, &done);
        // Stopped from outside (a signal, an operator): the run goes on without this
        // process, and a restarted learner resumes it.
        let stopped_from_outside = context.stop.is_stopped();
        context.stop.stop();
        let learned = learning.join().expect("the learner thread panicked");
        // A failing learner stops its own process first, and the run with it.
        if !stopped_from_outside || learned.is_err() {
            let reason = match (&records, &learned) {
                (Err(error), _) | (_, Err(error)) => format!("the learner process failed: {error:#}"),
                _ => "the run is over".to_string(),
            };
            context.broadcast_stop(&reason)?;
        }
        learned?;
        records.map(|_| ())
    })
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
