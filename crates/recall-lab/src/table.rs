//! The paper's table of results: for each algorithm (`exp_name`) and task version, the
//! maximum over epochs of each run's average test return (`AverageTestEpRet`), then the
//! mean ± standard deviation of those maxima over the runs (the seeds). The best mean
//! of each task version is in bold, as in the paper.

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use crate::runs::{RunRecord, task_version_order};
use crate::{LabError, mean_std};

/// The progress column the table is made of.
pub const TEST_RETURN: &str = "AverageTestEpRet";

/// One algorithm on one task version.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Each run's maximum average test return.
    pub maxima: Vec<f64>,
    pub mean: f64,
    pub std: f64,
}

/// The table: task versions as rows, algorithms as columns.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultTable {
    /// Task versions in the paper's order (MDP, RV, FLK, RN, RSM).
    pub tasks: Vec<String>,
    /// Algorithms in alphabetical order.
    pub algorithms: Vec<String>,
    cells: BTreeMap<(String, String), Cell>,
    /// Runs left out because no epoch has a test return yet.
    pub without_test_return: Vec<PathBuf>,
}

impl ResultTable {
    pub fn from_runs(runs: &[RunRecord]) -> Result<Self, LabError> {
        let mut maxima: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
        let mut without_test_return = Vec::new();
        for run in runs {
            let returns = run.progress.column(TEST_RETURN).ok_or_else(|| LabError::RunDir {
                dir: run.dir.clone(),
                message: format!("progress.txt has no {TEST_RETURN} column"),
            })?;
            let best = returns.into_iter().filter(|v| v.is_finite()).reduce(f64::max);
            match best {
                Some(best) => maxima.entry((run.task.clone(), run.exp_name.clone())).or_default().push(best),
                None => without_test_return.push(run.dir.clone()),
            }
        }
        let mut tasks: Vec<String> =
            maxima.keys().map(|(t, _)| t.clone()).collect::<BTreeSet<_>>().into_iter().collect();
        tasks.sort_by_key(|t| task_version_order(t));
        let algorithms = maxima.keys().map(|(_, a)| a.clone()).collect::<BTreeSet<_>>().into_iter().collect();
        let cells = maxima
            .into_iter()
            .map(|(key, maxima)| {
                let (mean, std) = mean_std(&maxima);
                (key, Cell { maxima, mean, std })
            })
            .collect();
        Ok(Self { tasks, algorithms, cells, without_test_return })
    }

    pub fn cell(&self, task: &str, algorithm: &str) -> Option<&Cell> {
        self.cells.get(&(task.to_string(), algorithm.to_string()))
    }

    /// The highest mean of a task version's row.
    fn best(&self, task: &str) -> f64 {
        self.algorithms.iter().filter_map(|a| self.cell(task, a)).map(|c| c.mean).fold(f64::NEG_INFINITY, f64::max)
    }

    /// A caption line, then the table; one decimal, `–` where an algorithm has no run.
    pub fn markdown(&self) -> String {
        let counts: BTreeSet<usize> = self.cells.values().map(|c| c.maxima.len()).collect();
        let seeds = match (counts.first(), counts.last()) {
            (Some(a), Some(b)) if a == b => format!("{a} seed{}", if *a == 1 { "" } else { "s" }),
            (Some(a), Some(b)) => format!("{a} to {b} seeds (the CSV's `runs` column has each count)"),
            _ => "no seeds".to_string(),
        };
        let mut out = format!(
            "Maximum average test return (the maximum over epochs of {TEST_RETURN}), mean ± standard deviation \
             over {seeds}; the best of each task version in bold.\n\n"
        );
        out += &format!("| task | {} |\n", self.algorithms.join(" | "));
        out += &format!("| --- |{}\n", " --- |".repeat(self.algorithms.len()));
        for task in &self.tasks {
            let best = self.best(task);
            let cells: Vec<String> = self
                .algorithms
                .iter()
                .map(|a| match self.cell(task, a) {
                    Some(c) if c.mean == best => format!("**{:.1} ± {:.1}**", c.mean, c.std),
                    Some(c) => format!("{:.1} ± {:.1}", c.mean, c.std),
                    None => "–".to_string(),
                })
                .collect();
            out += &format!("| {task} | {} |\n", cells.join(" | "));
        }
        out
    }

    /// One line per algorithm and task version, full precision: `task,algorithm,runs,mean,std,best`.
    pub fn csv(&self) -> String {
        let mut out = String::from("task,algorithm,runs,mean,std,best\n");
        for task in &self.tasks {
            let best = self.best(task);
            for algorithm in &self.algorithms {
                if let Some(c) = self.cell(task, algorithm) {
                    let fields = [csv_field(task), csv_field(algorithm)];
                    out += &format!(
                        "{},{},{},{},{},{}\n",
                        fields[0],
                        fields[1],
                        c.maxima.len(),
                        c.mean,
                        c.std,
                        c.mean == best
                    );
                }
            }
        }
        out
    }
}

/// A CSV field, quoted when it holds a comma, a quote or a line break.
pub(crate) fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n']) { format!("\"{}\"", text.replace('"', "\"\"")) } else { text.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runs::ProgressTable;

    fn run(exp_name: &str, task: &str, seed: u64, test_returns: &[f64]) -> RunRecord {
        RunRecord {
            dir: PathBuf::from(format!("{exp_name}-{task}-{seed}")),
            exp_name: exp_name.into(),
            task: task.into(),
            progress: ProgressTable {
                columns: vec!["Epoch".into(), TEST_RETURN.into()],
                rows: test_returns.iter().enumerate().map(|(i, r)| vec![i as f64 + 1.0, *r]).collect(),
            },
        }
    }

    #[test]
    fn cells_are_the_mean_and_population_std_of_each_seeds_maximum() {
        let runs = [
            run("TD3", "Pendulum/MDP", 0, &[-900.0, -200.0, -300.0]),
            run("TD3", "Pendulum/MDP", 1, &[-800.0, f64::NAN, -100.0]),
            run("LSTM-TD3(5)", "Pendulum/MDP", 0, &[-400.0]),
            run("TD3", "Pendulum/POMDP-FLK(0.2)", 0, &[-700.0]),
            run("TD3", "Pendulum/POMDP-RV", 0, &[f64::NAN]),
        ];
        let table = ResultTable::from_runs(&runs).unwrap();
        assert_eq!(table.tasks, ["Pendulum/MDP", "Pendulum/POMDP-FLK(0.2)"]);
        assert_eq!(table.algorithms, ["LSTM-TD3(5)", "TD3"]);
        let td3 = table.cell("Pendulum/MDP", "TD3").unwrap();
        // Maxima -200 and -100: mean -150, population std 50.
        assert_eq!((td3.maxima.as_slice(), td3.mean, td3.std), (&[-200.0, -100.0][..], -150.0, 50.0));
        assert_eq!(table.without_test_return, [PathBuf::from("TD3-Pendulum/POMDP-RV-0")]);
        let markdown = table.markdown();
        assert!(markdown.contains("over 1 to 2 seeds"), "{markdown}");
        assert!(markdown.contains("| Pendulum/MDP | -400.0 ± 0.0 | **-150.0 ± 50.0** |"), "{markdown}");
        assert!(markdown.contains("| Pendulum/POMDP-FLK(0.2) | – | **-700.0 ± 0.0** |"), "{markdown}");
        assert_eq!(
            table.csv(),
            "task,algorithm,runs,mean,std,best\n\
             Pendulum/MDP,LSTM-TD3(5),1,-400,0,false\n\
             Pendulum/MDP,TD3,2,-150,50,true\n\
             Pendulum/POMDP-FLK(0.2),TD3,1,-700,0,true\n"
        );
    }

    #[test]
    fn a_run_without_the_test_return_column_is_named() {
        let mut bad = run("TD3", "Pendulum/MDP", 0, &[1.0]);
        bad.progress.columns[1] = "Other".into();
        let error = ResultTable::from_runs(&[bad]).unwrap_err().to_string();
        assert!(error.contains("TD3-Pendulum/MDP-0") && error.contains("no AverageTestEpRet column"), "{error}");
    }

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("TD3 [a=1, b=2]"), "\"TD3 [a=1, b=2]\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_field("TD3"), "TD3");
    }
}
