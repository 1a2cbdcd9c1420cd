//! `recall health --role ROLE --run NAME`: whether a role of a run is up, by its
//! liveliness token on the router (`recall/<run>/alive/<role>/*`); `--role router` only
//! checks that the router takes a session, and `--here` only counts the env servers or
//! actors of this host (a container's own). Exit status 0 or 1, as a container health
//! check wants.
//!
//! `recall snapshot --run NAME`, the other operator's look at a running deployment, asks
//! its replay servers for a snapshot (a `control` Snapshot message).

use std::sync::mpsc::channel;
use std::time::Duration;

use anyhow::bail;
use recall_node::{Connection, Mode, Role};
use recall_proto::{Control, Keys, encode};
use zenoh::Wait;

use crate::cli::HealthRole;
use crate::commands::roles;

pub fn run(
    role: HealthRole,
    run: Option<&str>,
    here: bool,
    timeout: f64,
    connection: &Connection,
) -> anyhow::Result<()> {
    let timeout = Duration::from_secs_f64(timeout);
    let key = match (role, run) {
        (HealthRole::Router, _) => None,
        (_, Some(run)) => Some(Keys::new(run)?.all_alive(role.key_chunk())),
        (_, None) => bail!("--role {} needs --run NAME", role.key_chunk()),
    };
    let session = open_within(connection, timeout)?;
    let found = match &key {
        None => true,
        Some(key) => {
            let replies = session
                .liveliness()
                .get(key)
                .timeout(timeout)
                .wait()
                .map_err(|e| anyhow::anyhow!("asking the router for {key}: {e}"))?;
            // Tokens end in the process id: `alive/<role>/<id>`.
            let prefix = here.then(|| format!("/{}", roles::replica_prefix(role.key_chunk())));
            std::iter::from_fn(|| replies.recv().ok()).any(|reply| match (reply.result(), &prefix) {
                (Ok(token), Some(prefix)) => token.key_expr().as_str().contains(prefix.as_str()),
                (Ok(_), None) => true,
                (Err(_), _) => false,
            })
        }
    };
    let _ = session.close().wait();
    match key {
        Some(key) if !found && here => bail!("no {} of this host is up under {key}", role.key_chunk()),
        Some(key) if !found => bail!("no {} is up: nothing holds {key}", role.key_chunk()),
        _ => Ok(()),
    }
}

pub fn request_snapshot(run: &str, connection: &Connection) -> anyhow::Result<()> {
    let keys = Keys::new(run)?;
    let session = open_within(connection, Duration::from_secs(5))?;
    session
        .put(keys.control(), encode(&Control::Snapshot))
        .wait()
        .map_err(|e| anyhow::anyhow!("asking for a snapshot on {}: {e}", keys.control()))?;
    let _ = session.close().wait();
    println!("asked the replay servers of run {run} for a snapshot; each logs it when written");
    Ok(())
}

/// Opens the session on another thread, so a router that never answers costs `timeout`.
fn open_within(connection: &Connection, timeout: Duration) -> anyhow::Result<zenoh::Session> {
    let (sender, opened) = channel();
    let endpoints = connection.connect.join(", ");
    let connection = connection.clone();
    std::thread::spawn(move || {
        let _ = sender.send(connection.open(Mode::Peer));
    });
    // Zenoh's own refusal is a dump with source paths; which router did not answer is what counts.
    opened
        .recv_timeout(timeout)
        .map_err(|_| anyhow::anyhow!("no router at {endpoints} answered within {timeout:?}"))?
        .map_err(|_| anyhow::anyhow!("no router at {endpoints} took a session"))
}

impl HealthRole {
    /// The name of its liveliness tokens' role ([`Role::as_str`]); the router has none.
    fn key_chunk(self) -> &'static str {
        let role = match self {
            HealthRole::Router => return "router",
            HealthRole::Env => Role::Env,
            HealthRole::Actor => Role::Actor,
            HealthRole::Replay => Role::Replay,
            HealthRole::Learner => Role::Learner,
            HealthRole::Evaluator => Role::Evaluator,
        };
        role.as_str()
    }
}
