//! `recall watch --run NAME`: subscribes to a run's metrics (`recall/<run>/metrics/**`)
//! and prints them as they arrive, one line each, until the learner reports the end of
//! the run (a learner stopped by a signal is not the end: a resumed one goes on).

use std::io::Write;

use recall_node::{Connection, Mode, StopSignal};
use recall_proto::{Keys, Metric, MetricBody};
use serde_json::Value;
use zenoh::Wait;

use crate::commands::shutdown;

pub fn run(run: &str, connection: &Connection, json: bool) -> anyhow::Result<()> {
    let keys = Keys::new(run)?;
    let session = connection.open(Mode::Peer)?;
    let subscriber =
        session.declare_subscriber(keys.all_metrics()).wait().map_err(|e| anyhow::anyhow!("subscribing: {e}"))?;
    let stop = StopSignal::default();
    shutdown::on_stop_signal(stop.clone());
    eprintln!("watching {}", keys.all_metrics());
    // Line-buffered: each metric reaches the reader as it arrives.
    let mut out = std::io::stdout().lock();
    while !stop.is_stopped() {
        let Ok(Some(sample)) = subscriber.recv_timeout(std::time::Duration::from_millis(200)) else { continue };
        let bytes = sample.payload().to_bytes();
        let metric = match Metric::from_json(&bytes) {
            Ok(metric) => metric,
            Err(error) => {
                eprintln!("{}: not a Recall metric ({error})", sample.key_expr());
                continue;
            }
        };
        if json {
            writeln!(out, "{}", String::from_utf8_lossy(&bytes))?;
        } else {
            writeln!(out, "{}", line(&metric)?)?;
        }
        // A recorder that was only stopped may be followed by a resumed learner.
        if let MetricBody::Finished { over: true, .. } = metric.body {
            break;
        }
    }
    session.close().wait().map_err(|e| anyhow::anyhow!("closing the session: {e}"))
}

/// `role/id kind field=value ...`, with long lists shortened to their length.
fn line(metric: &Metric) -> anyhow::Result<String> {
    let Value::Object(fields) = serde_json::to_value(metric)? else { unreachable!("a metric is an object") };
    let mut out =
        format!("{}/{} {}", metric.role, metric.id, fields.get("kind").and_then(Value::as_str).unwrap_or("?"));
    for (name, value) in &fields {
        if ["run", "role", "id", "time", "kind"].contains(&name.as_str()) {
            continue;
        }
        let shown = match value {
            Value::Array(items) if items.len() > 6 => format!("[{} items]", items.len()),
            Value::Number(n) => {
                n.as_f64().map_or(n.to_string(), |v| if v.fract() == 0.0 { n.to_string() } else { format!("{v:.4}") })
            }
            other => other.to_string(),
        };
        out.push_str(&format!(" {name}={shown}"));
    }
    Ok(out)
}
