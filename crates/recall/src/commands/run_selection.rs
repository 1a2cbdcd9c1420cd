//! The run directories `recall table` and `recall plot` read, and what is said about the
//! runs still short of their total steps: counted with the epochs they have, or left out
//! with `--finished`. Either way they are named. The same for runs logged before the
//! column asked for existed.

use recall_lab::curves::resolve_column;
use recall_lab::runs::{RunRecord, read_runs};

use crate::cli::RunSelection;

impl RunSelection {
    pub fn read(&self) -> anyhow::Result<Vec<RunRecord>> {
        // Each run is asked once: it looks for the run's done marker.
        let runs: Vec<(RunRecord, bool)> = read_runs(&self.dirs)?
            .into_iter()
            .map(|run| {
                let short = run.is_short();
                (run, short)
            })
            .collect();
        let short: Vec<String> =
            runs.iter().filter(|(_, short)| *short).map(|(run, _)| run.dir.display().to_string()).collect();
        if !short.is_empty() && self.finished {
            eprintln!("left out {} runs that end before their train.total_steps: {}", short.len(), short.join(", "));
        } else if !short.is_empty() {
            eprintln!(
                "note: {} runs end before their train.total_steps (still going, or stopped early), and count with \
                 the epochs they have (--finished leaves them out): {}",
                short.len(),
                short.join(", ")
            );
        }
        Ok(runs.into_iter().filter(|(_, short)| !(self.finished && *short)).map(|(run, _)| run).collect())
    }

    /// The runs with the progress column `name` names (`resolve_column`: the column, or
    /// `Average<name>`), and that column's name. Runs logged before the column existed are
    /// left out, and named.
    pub fn read_with_column(&self, name: &str) -> anyhow::Result<(Vec<RunRecord>, String)> {
        let runs = self.read()?;
        let column = resolve_column(&runs, name)?;
        let (runs, without_column): (Vec<_>, Vec<_>) =
            runs.into_iter().partition(|run| run.progress.columns.contains(&column));
        if !without_column.is_empty() {
            let dirs: Vec<String> = without_column.iter().map(|run| run.dir.display().to_string()).collect();
            eprintln!("left out {} runs logged without {column}: {}", dirs.len(), dirs.join(", "));
        }
        Ok((runs, column))
    }
}
