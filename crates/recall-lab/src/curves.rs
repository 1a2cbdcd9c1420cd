//! Learning curves: one progress column (by default `AverageTestEpRet`) against
//! `TotalEnvInteracts`, averaged over the runs (seeds) of each algorithm and task
//! version, with the standard deviation over the runs for the band around the mean, and
//! each run's own curve for figures that show the seeds one by one.

use std::collections::BTreeMap;

use crate::runs::{RunRecord, STEPS, task_version_order};
use crate::{LabError, mean_std};

/// The runs' mean and spread at one number of environment steps.
#[derive(Debug, Clone, PartialEq)]
pub struct CurvePoint {
    pub steps: f64,
    pub mean: f64,
    pub std: f64,
}

/// One algorithm on one task version.
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    pub task: String,
    pub algorithm: String,
    pub points: Vec<CurvePoint>,
    /// Each run's own points, runs in the order they were read.
    pub seeds: Vec<RunPoints>,
}

/// One run's finite `(steps, value)` points, in epoch order.
pub type RunPoints = Vec<(f64, f64)>;

/// The progress column `name` names: the column itself, or `Average<name>`, so
/// `ActExtractedMemory` means `AverageActExtractedMemory`. It is looked up in every run,
/// so runs logged before a column existed do not hide it. A name no run has is an error
/// that lists the columns.
pub fn resolve_column(runs: &[RunRecord], name: &str) -> Result<String, LabError> {
    let mut columns: Vec<String> = Vec::new();
    for column in runs.iter().flat_map(|r| &r.progress.columns) {
        if !columns.contains(column) {
            columns.push(column.clone());
        }
    }
    [name.to_string(), format!("Average{name}")].into_iter().find(|c| columns.contains(c)).ok_or_else(|| {
        LabError::Argument(format!(
            "no progress column `{name}` (nor `Average{name}`); the columns are: {}",
            columns.join(", ")
        ))
    })
}

/// The curves of `column`, task versions in the paper's order, algorithms alphabetically.
/// Values that are `nan` (an epoch without that statistic) leave their point out.
pub fn learning_curves(runs: &[RunRecord], column: &str) -> Result<Vec<Curve>, LabError> {
    // Each run's points, per task version and algorithm.
    let mut groups: BTreeMap<(String, String), Vec<RunPoints>> = BTreeMap::new();
    for run in runs {
        let missing = |name: &str| LabError::RunDir {
            dir: run.dir.clone(),
            message: format!("progress.txt has no {name} column"),
        };
        let steps = run.progress.column(STEPS).ok_or_else(|| missing(STEPS))?;
        let values = run.progress.column(column).ok_or_else(|| missing(column))?;
        let points: RunPoints = steps.into_iter().zip(values).filter(|(s, v)| s.is_finite() && v.is_finite()).collect();
        if !points.is_empty() {
            groups.entry((run.task.clone(), run.exp_name.clone())).or_default().push(points);
        }
    }
    let mut curves: Vec<Curve> = groups
        .into_iter()
        .map(|((task, algorithm), seeds)| {
            let mut by_steps: BTreeMap<u64, Vec<f64>> = BTreeMap::new();
            for &(s, v) in seeds.iter().flatten() {
                by_steps.entry(s as u64).or_default().push(v);
            }
            let points = by_steps
                .into_iter()
                .map(|(steps, values)| {
                    let (mean, std) = mean_std(&values);
                    CurvePoint { steps: steps as f64, mean, std }
                })
                .collect();
            Curve { task, algorithm, points, seeds }
        })
        .filter(|c| !c.points.is_empty())
        .collect();
    curves
        .sort_by(|a, b| (task_version_order(&a.task), &a.algorithm).cmp(&(task_version_order(&b.task), &b.algorithm)));
    Ok(curves)
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::runs::ProgressTable;

    fn run(task: &str, seed: u64, rows: &[[f64; 3]]) -> RunRecord {
        RunRecord {
            dir: PathBuf::from(format!("run{seed}")),
            exp_name: "TD3".into(),
            task: task.into(),
            total_steps: None,
            progress: ProgressTable {
                columns: vec![STEPS.into(), "AverageTestEpRet".into(), "AverageActExtractedMemory".into()],
                rows: rows.iter().map(|r| r.to_vec()).collect(),
            },
        }
    }

    #[test]
    fn seeds_are_averaged_at_equal_steps() {
        let runs = [
            run("Pendulum/MDP", 0, &[[1000.0, -300.0, f64::NAN], [2000.0, -100.0, 0.5]]),
            run("Pendulum/MDP", 1, &[[1000.0, -500.0, f64::NAN], [2000.0, -200.0, 0.7]]),
            run("Pendulum/POMDP-RV", 0, &[[1000.0, -50.0, 0.1]]),
        ];
        let curves = learning_curves(&runs, "AverageTestEpRet").unwrap();
        assert_eq!(curves.len(), 2);
        assert_eq!(
            curves[0].points,
            [
                CurvePoint { steps: 1000.0, mean: -400.0, std: 100.0 },
                CurvePoint { steps: 2000.0, mean: -150.0, std: 50.0 },
            ]
        );
        let memory = learning_curves(&runs, &resolve_column(&runs, "ActExtractedMemory").unwrap()).unwrap();
        assert_eq!(
            curves[0].seeds,
            [vec![(1000.0, -300.0), (2000.0, -100.0)], vec![(1000.0, -500.0), (2000.0, -200.0)]]
        );
        assert_eq!(memory[0].points.len(), 1, "epochs without the statistic are left out");
        assert_eq!(memory[0].seeds, [vec![(2000.0, 0.5)], vec![(2000.0, 0.7)]]);
        assert!((memory[0].points[0].mean - 0.6).abs() < 1e-12);
        let mut older = run("Pendulum/MDP", 2, &[[1000.0, -400.0, f64::NAN]]);
        older.progress.columns.pop();
        older.progress.rows[0].pop();
        let mixed = [older, runs[0].clone()];
        assert_eq!(resolve_column(&mixed, "ActExtractedMemory").unwrap(), "AverageActExtractedMemory");
        let unknown = resolve_column(&runs, "Nope").unwrap_err().to_string();
        assert!(unknown.contains("no progress column `Nope`") && unknown.contains("AverageTestEpRet"), "{unknown}");
    }
}
