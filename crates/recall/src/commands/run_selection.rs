//! The run directories `recall table` and `recall plot` read, and what is said about the
//! runs still short of their total steps: counted with the epochs they have, or left out
//! with `--finished`. Either way they are named.

use recall_lab::runs::{RunRecord, read_runs};

use crate::cli::RunSelection;

impl RunSelection {
    pub fn read(&self) -> anyhow::Result<Vec<RunRecord>> {
        let mut runs = read_runs(&self.dirs)?;
        let short: Vec<String> =
            runs.iter().filter(|run| run.is_short()).map(|run| run.dir.display().to_string()).collect();
        if short.is_empty() {
            return Ok(runs);
        }
        if self.finished {
            runs.retain(|run| !run.is_short());
            eprintln!("left out {} runs that end before their train.total_steps: {}", short.len(), short.join(", "));
        } else {
            eprintln!(
                "note: {} runs end before their train.total_steps (still going, or stopped early), and count with \
                 the epochs they have (--finished leaves them out): {}",
                short.len(),
                short.join(", ")
            );
        }
        Ok(runs)
    }
}
