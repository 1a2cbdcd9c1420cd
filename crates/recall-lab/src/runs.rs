//! Run directories as `recall table`, `recall plot` and `recall eval` find and read them.
//! A run directory is any directory holding a `progress.txt` (Spinning Up's tab-separated
//! table, one row per epoch, `nan` for values a run does not have) next to its
//! `config.json` (which names `exp_name` and `task`). Paths given on the command
//! line may be run directories or any directory above them.

use std::path::{Path, PathBuf};

use crate::runner::DONE_MARKER;
use crate::{LabError, read_file};

pub const PROGRESS_FILE: &str = "progress.txt";
/// The progress column of environment steps: the x axis of every curve.
pub const STEPS: &str = "TotalEnvInteracts";
pub const CONFIG_JSON: &str = "config.json";

/// The progress table of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct ProgressTable {
    pub columns: Vec<String>,
    /// One row per epoch, one value per column.
    pub rows: Vec<Vec<f64>>,
}

impl ProgressTable {
    /// Parses `progress.txt`: a header of column names, then rows of numbers, tab separated.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut lines = text.lines().filter(|l| !l.trim().is_empty());
        let header = lines.next().ok_or("progress table is empty, without even a header")?;
        let columns: Vec<String> = header.split('\t').map(|c| c.trim().to_string()).collect();
        let rows = lines
            .enumerate()
            .map(|(i, line)| {
                let row: Vec<f64> = line
                    .split('\t')
                    .map(|cell| {
                        cell.trim().parse::<f64>().map_err(|_| format!("row {}: `{cell}` is not a number", i + 1))
                    })
                    .collect::<Result<_, _>>()?;
                if row.len() != columns.len() {
                    return Err(format!("row {} has {} values for {} columns", i + 1, row.len(), columns.len()));
                }
                Ok(row)
            })
            .collect::<Result<_, String>>()?;
        Ok(Self { columns, rows })
    }

    /// One column's values, epoch by epoch.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let index = self.columns.iter().position(|c| c == name)?;
        Some(self.rows.iter().map(|row| row[index]).collect())
    }
}

/// A run as the table and the plots see it.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    pub dir: PathBuf,
    /// The algorithm as named by the run's `exp_name`.
    pub exp_name: String,
    /// The task version, e.g. `Pendulum/POMDP-FLK(0.2)`.
    pub task: String,
    /// The environment steps the run was set to take (`train.total_steps`), if it says.
    pub total_steps: Option<f64>,
    pub progress: ProgressTable,
}

impl RunRecord {
    /// Reads a run directory's `config.json` and `progress.txt`.
    pub fn read(dir: &Path) -> Result<Self, LabError> {
        let problem = |message: String| LabError::RunDir { dir: dir.to_path_buf(), message };
        let config: serde_json::Value = serde_json::from_str(&read_file(&dir.join(CONFIG_JSON))?)
            .map_err(|e| problem(format!("{CONFIG_JSON} is not valid JSON: {e}")))?;
        let text = |key: &str| {
            config[key]
                .as_str()
                .map(str::to_string)
                .ok_or_else(|| problem(format!("{CONFIG_JSON} has no `{key}` string")))
        };
        let progress = ProgressTable::parse(&read_file(&dir.join(PROGRESS_FILE))?)
            .map_err(|e| problem(format!("{PROGRESS_FILE}: {e}")))?;
        // Recall's runs nest it under `train`; the reference's scripts write it at the top.
        let total_steps = config["train"]["total_steps"].as_f64().or_else(|| config["total_steps"].as_f64());
        Ok(Self { dir: dir.to_path_buf(), exp_name: text("exp_name")?, task: text("task")?, total_steps, progress })
    }

    /// Whether the run's last epoch comes before its total steps: a run still going, or
    /// one that stopped early. A run marked done by its grid, or that does not say how far
    /// it goes or how far it got, is not short.
    pub fn is_short(&self) -> bool {
        let Some(total) = self.total_steps else { return false };
        if self.dir.join(DONE_MARKER).exists() {
            return false;
        }
        if self.progress.rows.is_empty() {
            return true;
        }
        let last = self.progress.column(STEPS).and_then(|steps| steps.into_iter().rev().find(|s| s.is_finite()));
        last.is_some_and(|last| last < total)
    }
}

/// Every run directory at or under `paths`, found by the file `marker` they hold, sorted.
/// A path with no run directory under it is an error that names it.
pub fn find_run_dirs(paths: &[PathBuf], marker: &'static str) -> Result<Vec<PathBuf>, LabError> {
    let mut found = Vec::new();
    for path in paths {
        if !path.is_dir() {
            return Err(LabError::Argument(format!("{} is not a directory", path.display())));
        }
        let before = found.len();
        collect_run_dirs(path, marker, &mut found)?;
        if found.len() == before {
            return Err(LabError::NoRuns { path: path.clone(), marker });
        }
    }
    found.sort();
    found.dedup();
    Ok(found)
}

fn collect_run_dirs(dir: &Path, marker: &str, found: &mut Vec<PathBuf>) -> Result<(), LabError> {
    if dir.join(marker).is_file() {
        found.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(|reason| LabError::Read { path: dir.to_path_buf(), reason })?;
    for entry in entries {
        let path = entry.map_err(|reason| LabError::Read { path: dir.to_path_buf(), reason })?.path();
        if path.is_dir() {
            collect_run_dirs(&path, marker, found)?;
        }
    }
    Ok(())
}

/// Reads every run at or under `paths`.
pub fn read_runs(paths: &[PathBuf]) -> Result<Vec<RunRecord>, LabError> {
    find_run_dirs(paths, PROGRESS_FILE)?.iter().map(|dir| RunRecord::read(dir)).collect()
}

/// Orders task versions as the paper's table does: by task, then MDP, RV, FLK, RN, RSM,
/// then by parameter.
pub fn task_version_order(task: &str) -> (String, usize, String) {
    let (name, sensor) = task.split_once('/').unwrap_or((task, "MDP"));
    let rank = ["MDP", "POMDP-RV", "POMDP-FLK", "POMDP-RN", "POMDP-RSM"]
        .iter()
        .position(|prefix| sensor.starts_with(prefix))
        .unwrap_or(5);
    (name.to_string(), rank, sensor.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_progress_table_is_read_by_column_name() {
        let table = ProgressTable::parse("Epoch\tAverageTestEpRet\n1\t-10.5\n2\tnan\n").unwrap();
        assert_eq!(table.column("Epoch"), Some(vec![1.0, 2.0]));
        assert!(table.column("AverageTestEpRet").unwrap()[1].is_nan());
        assert_eq!(table.column("Nope"), None);
        assert!(ProgressTable::parse("A\tB\n1\n").unwrap_err().contains("row 1 has 1 values for 2 columns"));
        assert!(ProgressTable::parse("A\n-\n").unwrap_err().contains("`-` is not a number"));
    }

    #[test]
    fn a_run_is_short_when_its_last_epoch_comes_before_its_total_steps() {
        let dir = tempfile::tempdir().unwrap();
        let run = |total_steps: Option<f64>, columns: &[&str], rows: &[&[f64]]| RunRecord {
            dir: dir.path().to_path_buf(),
            exp_name: "TD3".into(),
            task: "Pendulum/MDP".into(),
            total_steps,
            progress: ProgressTable {
                columns: columns.iter().map(|c| c.to_string()).collect(),
                rows: rows.iter().map(|r| r.to_vec()).collect(),
            },
        };
        let steps = [STEPS, "AverageTestEpRet"];
        assert!(run(Some(2000.0), &steps, &[&[1000.0, -5.0]]).is_short());
        assert!(run(Some(2000.0), &steps, &[&[1000.0, -5.0], &[f64::NAN, -4.0]]).is_short(), "a nan is no step");
        assert!(run(Some(2000.0), &steps, &[]).is_short(), "no epoch yet");
        assert!(!run(Some(2000.0), &steps, &[&[1000.0, -5.0], &[2000.0, -4.0]]).is_short());
        assert!(!run(None, &steps, &[&[1000.0, -5.0]]).is_short(), "no total to go by");
        assert!(!run(Some(2000.0), &["AverageTestEpRet"], &[&[-5.0]]).is_short(), "no steps to go by");
        std::fs::write(dir.path().join(DONE_MARKER), "").unwrap();
        assert!(!run(Some(2000.0), &steps, &[&[1000.0, -5.0]]).is_short(), "its grid marked it done");
    }

    #[test]
    fn task_versions_sort_as_in_the_paper() {
        let mut tasks =
            vec!["Pendulum/POMDP-RSM(0.1)", "Pendulum/POMDP-RN(0.1)", "Hopper/MDP", "Pendulum/POMDP-FLK(0.2)"];
        tasks.extend(["Pendulum/POMDP-RV", "Pendulum/MDP", "Pendulum/POMDP-FLK(0.05)"]);
        tasks.sort_by_key(|t| task_version_order(t));
        assert_eq!(
            tasks,
            [
                "Hopper/MDP",
                "Pendulum/MDP",
                "Pendulum/POMDP-RV",
                "Pendulum/POMDP-FLK(0.05)",
                "Pendulum/POMDP-FLK(0.2)",
                "Pendulum/POMDP-RN(0.1)",
                "Pendulum/POMDP-RSM(0.1)",
            ]
        );
    }

    #[test]
    fn a_directory_without_runs_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let error = find_run_dirs(&[dir.path().to_path_buf()], PROGRESS_FILE).unwrap_err().to_string();
        assert!(error.contains("progress.txt") && error.contains(&dir.path().display().to_string()), "{error}");
    }
}
