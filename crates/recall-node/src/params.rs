//! The parameter snapshots a process receives: every `params/actor` publication, and
//! at start the learner's latest (`params/latest`), so a late joiner acts at once.

use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};
use std::time::Duration;

use recall_proto::ParamSnapshot;
use tracing::debug;
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::wire::{Rejections, RunContext, zenoh_error};

pub struct ParamsFeed {
    inbox: Receiver<Vec<u8>>,
    _subscriber: Subscriber<()>,
    pub rejections: Arc<Rejections>,
}

impl ParamsFeed {
    pub fn subscribe(context: &RunContext, rejections: Arc<Rejections>) -> anyhow::Result<Self> {
        let (sender, inbox) = channel();
        let subscriber = context
            .session
            .declare_subscriber(context.keys.params())
            .callback(move |sample| {
                let _ = sender.send(sample.payload().to_bytes().into_owned());
            })
            .wait()
            .map_err(zenoh_error)?;
        Ok(Self { inbox, _subscriber: subscriber, rejections })
    }

    /// Asks the learner for its latest snapshot; it arrives through [`Self::drain`].
    pub fn request_latest(&self, context: &RunContext) -> Option<ParamSnapshot> {
        let replies = context
            .session
            .get(context.keys.params_latest())
            .timeout(Duration::from_secs(2))
            .wait()
            .map_err(zenoh_error)
            .ok()?;
        let mut newest: Option<ParamSnapshot> = None;
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            if let Some(snapshot) =
                self.rejections.decode::<ParamSnapshot>(&sample.payload().to_bytes(), "params/latest")
                && newest.as_ref().is_none_or(|n| snapshot.version > n.version)
            {
                newest = Some(snapshot);
            }
        }
        debug!(version = newest.as_ref().map(|s| s.version), "asked for the latest parameters");
        newest
    }

    /// Every valid snapshot received since the last call, oldest first.
    pub fn drain(&self) -> Vec<ParamSnapshot> {
        self.inbox.try_iter().filter_map(|bytes| self.rejections.decode(&bytes, "params/actor")).collect()
    }

    /// Waits up to `timeout` for the next valid snapshot.
    pub fn next(&self, timeout: Duration) -> Option<ParamSnapshot> {
        let bytes = self.inbox.recv_timeout(timeout).ok()?;
        self.rejections.decode(&bytes, "params/actor")
    }
}
