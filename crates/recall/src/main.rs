//! The `recall` command. `main` only sets up logging and hands the parsed command line
//! to [`cli::run`]; each subcommand lives in its own file under `commands/`.
#![deny(unsafe_code)]

mod cli;
mod commands;
mod denials;
mod progress_bar;

use std::io::IsTerminal;

use clap::Parser;
use tracing_subscriber::Layer;
use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

fn main() -> std::process::ExitCode {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    keep_tensor_buffers_on_the_heap();
    let cli = cli::Cli::parse();
    let filter =
        tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| cli.default_log_filter().into());
    let log = tracing_subscriber::fmt::layer()
        .with_writer(std::io::stderr)
        // Colour codes only for a terminal: logs of role processes often go to files.
        .with_ansi(std::io::stderr().is_terminal())
        .with_filter(filter);
    let logging = tracing_subscriber::registry().with(log);
    if matches!(cli.command, cli::Command::Router(_)) {
        logging.with(denials::layer()).init();
    } else {
        logging.init();
    }
    match cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        // `recall watch | head` and the like: the reader has all it wanted.
        Err(error) if closed_pipe(&error) => std::process::ExitCode::SUCCESS,
        Err(error) => {
            eprintln!("error: {error:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Whether the command stopped because its standard output was closed by the reader.
fn closed_pipe(error: &anyhow::Error) -> bool {
    error.chain().any(|cause| {
        cause.downcast_ref::<std::io::Error>().is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}

/// Candle makes a new buffer for every tensor of an update, many of them hundreds of kB at
/// batch 100 with histories. glibc serves blocks that size from fresh `mmap`s and unmaps
/// them when freed, so every update page-faults its buffers in again, and two update
/// threads queue on the kernel's memory map. Heap blocks up to 32 MiB that stay mapped
/// made LSTM-TD3(5) updates on two threads 1.1× faster and TD3's on one 1.3×
/// (docs/benchmarks.md).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn keep_tensor_buffers_on_the_heap() {
    // SAFETY: mallopt only changes the allocator's thresholds; it runs first in `main`,
    // before any other thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_TRIM_THRESHOLD, 512 << 20);
    }
}
