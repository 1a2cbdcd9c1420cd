//! The run directories `recall table` and `recall plot` read, and what is said about the
//! runs still short of their total steps: counted with the epochs they have, or left out
//! with `--finished`. Either way they are named.

use recall_lab::runs::{RunRecord, read_runs};

use crate::cli::RunSelection;

impl RunSelection {
    pub fn read(&self) -> anyhow::Result<Vec<RunRecord>> {
        let runs = read_runs(&self.dirs)?;
        // Asked once a run: it looks for the run's done marker.
        let is_short: Vec<bool> = runs.iter().map(RunRecord::is_short).collect();
        let short: Vec<String> =
            runs.iter().zip(&is_short).filter(|(_, s)| **s).map(|(run, _)| run.dir.display().to_string()).collect();
        if short.is_empty() {
            return Ok(runs);
        }
        if !self.finished {
            eprintln!(
                "note: {} runs end before their train.total_steps (still going, or stopped early), and count with \
                 the epochs they have (--finished leaves them out): {}",
                short.len(),
                short.join(", ")
            );
            return Ok(runs);
        }
        eprintln!("left out {} runs that end before their train.total_steps: {}", short.len(), short.join(", "));
        Ok(runs.into_iter().zip(is_short).filter(|(_, s)| !s).map(|(run, _)| run).collect())
    }
}
