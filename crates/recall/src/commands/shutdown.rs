//! Ctrl-C and SIGTERM end a run cleanly: the roles finish what is in hand, the learner
//! writes its checkpoint, and the process exits. SIGTERM is what `docker stop` sends; in a
//! container the process is PID 1, where a signal without a handler is ignored until
//! Docker kills it.

use recall_node::StopSignal;
use tokio::signal::unix::{SignalKind, signal};

/// Sets `stop` on the first Ctrl-C (SIGINT) or SIGTERM; a second one kills the process.
pub fn on_stop_signal(stop: StopSignal) {
    std::thread::Builder::new()
        .name("stop-signal".into())
        .spawn(move || {
            let Ok(runtime) = tokio::runtime::Builder::new_current_thread().enable_io().build() else { return };
            runtime.block_on(async {
                let (Ok(mut interrupt), Ok(mut terminate)) =
                    (signal(SignalKind::interrupt()), signal(SignalKind::terminate()))
                else {
                    return;
                };
                let name = tokio::select! {
                    _ = interrupt.recv() => "Ctrl-C",
                    _ = terminate.recv() => "SIGTERM",
                };
                eprintln!("stopping on {name} (again to kill)");
                stop.stop();
                tokio::select! {
                    _ = interrupt.recv() => {},
                    _ = terminate.recv() => {},
                }
                std::process::exit(130);
            });
        })
        .expect("spawning the stop-signal thread");
}
