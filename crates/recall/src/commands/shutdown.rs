//! Ctrl-C ends a run cleanly: the roles finish what is in hand, the learner writes its
//! checkpoint, and the process exits.

use recall_node::StopSignal;

/// Sets `stop` on the first Ctrl-C (SIGINT); a second one kills the process as usual.
pub fn on_ctrl_c(stop: StopSignal) {
    std::thread::Builder::new()
        .name("ctrl-c".into())
        .spawn(move || {
            let Ok(runtime) = tokio::runtime::Builder::new_current_thread().enable_io().build() else { return };
            if runtime.block_on(tokio::signal::ctrl_c()).is_ok() {
                eprintln!("stopping (Ctrl-C again to kill)");
                stop.stop();
                let _ = runtime.block_on(tokio::signal::ctrl_c());
                std::process::exit(130);
            }
        })
        .expect("spawning the Ctrl-C thread");
}
