//! An actor's transitions on their way to the replay server: each chunk is numbered
//! (`life`, `seq`), sent, and kept until the replay server acknowledges it; chunks whose
//! acknowledgement does not come are sent again. The replay server stores each number once,
//! so a replay server that restarts (and reloads its snapshot and journal) misses nothing.
//!
//! The replay server may ask the actor to wait (`InsertAck::hold`): the learner is more
//! than the tolerance behind the transitions stored, and it holds the newest back until the
//! learner catches up. Actors are held this way, never by dropping data.
//!
//! What is kept is bounded by `node.unacked_limit` transitions: past it the oldest chunks
//! are dropped, counted and logged; every chunk says which is the oldest still kept, so the
//! replay server knows what will never come and counts it as gaps.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, channel};
use std::time::{Duration, Instant};

use recall_proto::{InsertAck, TransitionChunk, encode};
use tracing::{info, warn};
use zenoh::Wait;
use zenoh::pubsub::Subscriber;

use crate::context::{Rejections, RunContext, zenoh_error};

/// With chunks waiting, an acknowledgement silence this long sends them all again.
const RESEND_AFTER: Duration = Duration::from_secs(2);

struct Pending {
    seq: u64,
    transitions: usize,
    bytes: Vec<u8>,
}

pub struct Outbox {
    life: u64,
    next_seq: u64,
    pending: VecDeque<Pending>,
    /// Transitions in `pending`.
    held: usize,
    limit: usize,
    acks: Receiver<Vec<u8>>,
    _subscriber: Subscriber<()>,
    rejections: Arc<Rejections>,
    /// When the last acknowledgement (or resend) was.
    last_progress: Instant,
    /// Transitions sent, each once.
    pub sent: u64,
    /// Chunks sent again.
    pub resent: u64,
    /// Transitions dropped unacknowledged.
    pub dropped: u64,
    /// The replay server said the step budget is stored.
    pub budget_stored: bool,
    /// The replay server's last word was to wait: it holds chunks back until the learner
    /// catches up (the async rate limit).
    pub held_back: bool,
}

impl Outbox {
    pub fn new(context: &RunContext, actor: &str, rejections: Arc<Rejections>) -> anyhow::Result<Self> {
        let (sender, acks) = channel();
        let subscriber = context
            .session
            .declare_subscriber(context.keys.replay_ack(actor))
            .callback(move |sample| {
                let _ = sender.send(sample.payload().to_bytes().into_owned());
            })
            .wait()
            .map_err(zenoh_error)?;
        Ok(Self {
            life: rand::random(),
            next_seq: 0,
            pending: VecDeque::new(),
            held: 0,
            limit: context.config.node.unacked_limit,
            acks,
            _subscriber: subscriber,
            rejections,
            last_progress: Instant::now(),
            sent: 0,
            resent: 0,
            dropped: 0,
            budget_stored: false,
            held_back: false,
        })
    }

    /// Numbers `chunk`, sends it and keeps it until it is acknowledged.
    pub fn send(&mut self, context: &RunContext, mut chunk: TransitionChunk) -> anyhow::Result<()> {
        // Room first, so the chunk tells the replay server what was given up.
        while self.held + chunk.len() > self.limit {
            let Some(oldest) = self.pending.pop_front() else { break };
            self.held -= oldest.transitions;
            self.dropped += oldest.transitions as u64;
            if self.dropped == oldest.transitions as u64 || self.dropped.is_multiple_of(10_000) {
                warn!(
                    dropped = self.dropped,
                    limit = self.limit,
                    "no acknowledgement from a replay server: dropping the oldest unacknowledged transitions"
                );
            }
        }
        (chunk.life, chunk.seq) = (self.life, self.next_seq);
        chunk.oldest_kept = self.pending.front().map_or(chunk.seq, |p| p.seq);
        self.next_seq += 1;
        let bytes = encode(&chunk);
        context.put_bulk_bytes(&context.keys.replay_insert(), bytes.clone())?;
        if self.pending.is_empty() {
            self.last_progress = Instant::now();
        }
        self.sent += chunk.len() as u64;
        self.held += chunk.len();
        self.pending.push_back(Pending { seq: chunk.seq, transitions: chunk.len(), bytes });
        self.poll(context)
    }

    /// Takes the acknowledgements that came, and sends everything again after a silence.
    pub fn poll(&mut self, context: &RunContext) -> anyhow::Result<()> {
        while let Ok(bytes) = self.acks.try_recv() {
            self.take(&bytes);
        }
        self.resend_after_silence(context)
    }

    /// Waits up to `timeout` for an acknowledgement, then does what [`poll`](Self::poll) does.
    pub fn wait_for_ack(&mut self, context: &RunContext, timeout: Duration) -> anyhow::Result<()> {
        if let Ok(bytes) = self.acks.recv_timeout(timeout) {
            self.take(&bytes);
        }
        self.poll(context)
    }

    fn take(&mut self, bytes: &[u8]) {
        let Some(ack) = self.rejections.decode::<InsertAck>(bytes, "replay/ack") else { return };
        if ack.life != self.life {
            return;
        }
        self.budget_stored |= ack.budget_stored;
        self.held_back = ack.hold;
        // Holding, the replay server has what it has not acknowledged: nothing to send
        // again. Otherwise only progress counts: an acknowledgement stuck below a chunk
        // that never arrived (sent while no replay server was up) is a silence too.
        if ack.hold {
            self.last_progress = Instant::now();
        }
        while self.pending.front().is_some_and(|p| p.seq < ack.below) {
            let done = self.pending.pop_front().expect("checked above");
            self.held -= done.transitions;
            self.last_progress = Instant::now();
        }
    }

    fn resend_after_silence(&mut self, context: &RunContext) -> anyhow::Result<()> {
        if !self.pending.is_empty() && self.last_progress.elapsed() >= RESEND_AFTER {
            if !self.held_back {
                info!(chunks = self.pending.len(), transitions = self.held, "no acknowledgement lately: sending again");
            }
            for pending in &self.pending {
                context.put_bulk_bytes(&context.keys.replay_insert(), pending.bytes.clone())?;
            }
            self.resent += self.pending.len() as u64;
            self.last_progress = Instant::now();
        }
        Ok(())
    }

    /// Transitions sent and not yet acknowledged.
    pub fn unacked(&self) -> u64 {
        self.held as u64
    }

    /// Before the actor exits: waits up to `timeout` for what is unacknowledged.
    pub fn settle(&mut self, context: &RunContext, timeout: Duration) {
        let deadline = Instant::now() + timeout;
        while !self.pending.is_empty() && Instant::now() < deadline {
            if let Err(error) = self.poll(context) {
                warn!(%error, "could not send unacknowledged transitions");
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if !self.pending.is_empty() {
            warn!(transitions = self.held, "exiting with transitions the replay server has not acknowledged");
        }
    }
}

#[cfg(test)]
mod tests {
    use recall_config::RunConfig;

    use super::*;
    use crate::connection::{Connection, Mode};
    use crate::context::StopSignal;

    /// Acknowledgements every 50 ms for `duration`, all saying `below` and `hold`.
    fn acknowledged(outbox: &mut Outbox, context: &RunContext, below: u64, hold: bool, duration: Duration) {
        let ack = encode(&InsertAck { life: outbox.life, below, budget_stored: false, hold });
        let started = Instant::now();
        while started.elapsed() < duration {
            outbox.take(&ack);
            outbox.poll(context).unwrap();
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    #[test]
    fn chunks_are_sent_again_unless_the_replay_server_holds_them() {
        let config = RunConfig::from_toml("test", "", &["task=\"Pendulum\"".into()]).unwrap();
        let session = Connection::embedded(Vec::new()).open(Mode::Peer).unwrap();
        let context = RunContext::new(session, "outbox", config, StopSignal::default()).unwrap();
        let mut outbox = Outbox::new(&context, "actor1", Arc::new(Rejections::default())).unwrap();
        for episode in 0..3 {
            outbox.send(&context, TransitionChunk::empty("actor1", episode, 0, 3, 1)).unwrap();
        }
        let a_while = RESEND_AFTER + Duration::from_millis(400);
        acknowledged(&mut outbox, &context, 0, true, a_while);
        assert_eq!(outbox.resent, 0, "held chunks are not sent again");
        // Chunk 0 never arrived (sent while no replay server was up): the acknowledgements
        // stay below it however many come, and everything is sent again.
        acknowledged(&mut outbox, &context, 0, false, a_while);
        assert_eq!(outbox.resent, 3);
        acknowledged(&mut outbox, &context, 3, false, Duration::from_millis(100));
        assert_eq!((outbox.pending.len(), outbox.resent), (0, 3));
    }
}
