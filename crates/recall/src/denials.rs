//! The router's denied messages, in its log. Zenoh's access control says that it dropped a
//! message only at trace level, among every message it let through; this layer picks out
//! the drops and logs them as warnings: each kind of drop (which session, what, on which
//! key) the first time, then at its 10th, 100th, 1000th, ... time with its count, so a
//! peer that floods a forbidden key fills no disk.
//!
//! How Zenoh (1.10) words it, which this layer follows:
//! - it decides each key of a connection once, for all nine kinds of message in a fixed
//!   order, from "caching permissions for" to the last kind, "Declare Liveliness
//!   Subscriber", and those decisions drop nothing; it then applies the remembered
//!   decision to each message ("Using cached result: SESSION is unauthorized to ...");
//! - a message on a key it had no reason to remember is decided on its own, once for each
//!   subject the session matches ("SESSION on SUBJECT is unauthorized to ..."), until one
//!   allows it; Recall's access control has every session match `anyone`, which allows
//!   nothing, so a denial followed by an allowance of the same message is no drop.

use std::cell::RefCell;
use std::collections::HashMap;
use std::sync::Mutex;

use tracing::field::{Field, Visit};
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::Layer;
use tracing_subscriber::filter::Targets;
use tracing_subscriber::layer::Context;

/// Zenoh's access control, whose trace events this layer reads.
const ACCESS_CONTROL: &str = "zenoh::net::routing::interceptor";
const CACHING: &str = "caching permissions for";
const LAST_KIND_CACHED: &str = "Declare Liveliness Subscriber ";
const CACHED: &str = "Using cached result: ";
const DENIED: &str = " is unauthorized to ";
const ALLOWED: &str = " is authorized to ";

/// The layer, with its own filter: it sees Zenoh's access-control events and nothing else.
pub fn layer<S: Subscriber + for<'a> tracing_subscriber::registry::LookupSpan<'a>>() -> impl Layer<S> {
    Denials::default().with_filter(Targets::new().with_target(ACCESS_CONTROL, Level::TRACE))
}

#[derive(Default)]
struct Denials {
    /// How often each kind of drop happened.
    seen: Mutex<HashMap<String, u64>>,
}

/// What one of Zenoh's lines says.
enum Said<'a> {
    /// The start of a key's cache.
    Caching,
    /// A decision: the session's id, whether it allows, what on which key, and the line.
    Decided {
        session: &'a str,
        allowed: bool,
        what: &'a str,
        line: &'a str,
    },
    Other,
}

fn read(line: &str) -> Said<'_> {
    if line.contains(CACHING) {
        return Said::Caching;
    }
    let (who, what, allowed) = match (line.split_once(DENIED), line.split_once(ALLOWED)) {
        (Some((who, what)), _) => (who, what, false),
        (None, Some((who, what))) => (who, what, true),
        (None, None) => return Said::Other,
    };
    let who = who.strip_prefix(CACHED).unwrap_or(who);
    let session = who.split(' ').next().unwrap_or(who);
    Said::Decided { session, allowed, what, line: line.strip_prefix(CACHED).unwrap_or(line) }
}

/// Where this thread is in Zenoh's work on one message or one cache.
#[derive(Default)]
enum Pending {
    #[default]
    Nothing,
    /// Filling a cache: the kinds before the last, or the last (once per subject).
    Filling { last_kind: bool },
    /// A message denied for one subject, which another may still allow.
    Denied { session: String, what: String, line: String },
}

thread_local! {
    static PENDING: RefCell<Pending> = const { RefCell::new(Pending::Nothing) };
}

impl<S: Subscriber> Layer<S> for Denials {
    fn on_event(&self, event: &Event<'_>, _context: Context<'_, S>) {
        let mut message = Message(String::new());
        event.record(&mut message);
        let said = read(&message.0);
        let cached = message.0.starts_with(CACHED);
        let drop = PENDING.with_borrow_mut(|pending| {
            let before = std::mem::take(pending);
            match (&before, &said) {
                (_, Said::Caching) => {
                    *pending = Pending::Filling { last_kind: false };
                    None
                }
                (Pending::Filling { last_kind }, Said::Decided { what, .. }) if !cached => {
                    let last = what.starts_with(LAST_KIND_CACHED);
                    if last || !last_kind {
                        *pending = Pending::Filling { last_kind: last };
                        return None;
                    }
                    self.next(pending, &said, cached)
                }
                (Pending::Denied { session, what, line }, Said::Decided { session: s, what: w, .. })
                    if !cached && s == session && w == what =>
                {
                    // The same message, decided for another subject: allowed, or still denied.
                    if let Said::Decided { allowed: false, .. } = said {
                        *pending = Pending::Denied { session: session.clone(), what: what.clone(), line: line.clone() };
                    }
                    None
                }
                (Pending::Denied { line, .. }, _) => {
                    let line = line.clone();
                    self.next(pending, &said, cached);
                    Some(line)
                }
                _ => self.next(pending, &said, cached),
            }
        });
        if let Some(line) = drop {
            self.log(&line);
        }
    }
}

impl Denials {
    /// Takes a line no earlier one explains: a denial of a message waits for the other
    /// subjects' decisions, a denial from the cache is a drop at once.
    fn next(&self, pending: &mut Pending, said: &Said<'_>, cached: bool) -> Option<String> {
        match said {
            Said::Decided { allowed: false, line, .. } if cached => {
                self.log(line);
                None
            }
            Said::Decided { session, allowed: false, what, line } => {
                *pending =
                    Pending::Denied { session: session.to_string(), what: what.to_string(), line: line.to_string() };
                None
            }
            _ => None,
        }
    }

    fn log(&self, line: &str) {
        let mut seen = self.seen.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        let count = seen.entry(kind_of(line)).or_default();
        *count += 1;
        let n = *count;
        if n == 1 {
            eprintln!("WARN recall::router: denied: {line}");
        } else if is_power_of_ten(n) {
            eprintln!("WARN recall::router: denied {n} times so far: {line}");
        }
    }
}

/// A drop's kind: the session and what it sent on which key (not the subject the line names).
fn kind_of(line: &str) -> String {
    match read(line) {
        Said::Decided { session, what, .. } => format!("{session} {what}"),
        _ => line.to_string(),
    }
}

fn is_power_of_ten(n: u64) -> bool {
    let digits = n.to_string();
    digits.starts_with('1') && digits[1..].chars().all(|c| c == '0')
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_repeated_denial_is_logged_at_powers_of_ten() {
        let logged: Vec<u64> = (1..=2000).filter(|n| *n == 1 || is_power_of_ten(*n)).collect();
        assert_eq!(logged, [1, 10, 100, 1000]);
    }

    #[test]
    fn a_line_names_its_session_and_what_it_sent() {
        let line = "ab12 on Interface(lo)+Username(actor) is unauthorized to Put (ingress) on recall/r1/control";
        assert_eq!(kind_of(line), "ab12 Put (ingress) on recall/r1/control");
        assert_eq!(kind_of(&format!("{CACHED}ab12 is unauthorized to Put (ingress) on k")), "ab12 Put (ingress) on k");
    }
}
