//! The parameter snapshots a process receives: every `params/actor` publication, and
//! at start the learner's latest (`params/latest`), so a late joiner acts at once. The
//! learner stamps each publication with its time, so a receiver can tell how long a
//! snapshot took to reach it ([`ParamsFeed::published`]).

use std::sync::mpsc::{Receiver, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, SystemTime};

use recall_proto::ParamSnapshot;
use tracing::debug;
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::context::{Rejections, RunContext, zenoh_error};

pub struct ParamsFeed {
    inbox: Receiver<(Vec<u8>, Option<SystemTime>)>,
    _subscriber: Subscriber<()>,
    pub rejections: Arc<Rejections>,
    /// The version of the newest snapshot decoded, and when the learner published it.
    newest_published: Mutex<Option<(u64, SystemTime)>>,
}

impl ParamsFeed {
    pub fn subscribe(context: &RunContext, rejections: Arc<Rejections>) -> anyhow::Result<Self> {
        let (sender, inbox) = channel();
        let subscriber = context
            .session
            .declare_subscriber(context.keys.params())
            .callback(move |sample| {
                let published = sample.timestamp().map(|t| t.get_time().to_system_time());
                let _ = sender.send((sample.payload().to_bytes().into_owned(), published));
            })
            .wait()
            .map_err(zenoh_error)?;
        Ok(Self { inbox, _subscriber: subscriber, rejections, newest_published: Mutex::new(None) })
    }

    /// When the learner published snapshot `version`, if it is the newest this feed
    /// decoded and came stamped.
    pub fn published(&self, version: u64) -> Option<SystemTime> {
        let newest = *self.newest_published.lock().expect("never poisoned");
        newest.filter(|(v, _)| *v == version).map(|(_, at)| at)
    }

    fn decode(&self, (bytes, published): (Vec<u8>, Option<SystemTime>)) -> Option<ParamSnapshot> {
        let snapshot: ParamSnapshot = self.rejections.decode(&bytes, "params/actor")?;
        if let Some(at) = published {
            *self.newest_published.lock().expect("never poisoned") = Some((snapshot.version, at));
        }
        Some(snapshot)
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
        self.inbox.try_iter().filter_map(|received| self.decode(received)).collect()
    }

    /// Waits up to `timeout` for the next valid snapshot.
    pub fn next(&self, timeout: Duration) -> Option<ParamSnapshot> {
        let received = self.inbox.recv_timeout(timeout).ok()?;
        self.decode(received)
    }
}
