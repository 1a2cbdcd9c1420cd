//! The paper's table of results: for each algorithm (`exp_name`) and task version, the
//! maximum over epochs of each run's average test return (`AverageTestEpRet`), then the
//! mean ± standard deviation of those maxima over the runs (the seeds). The best mean
//! of each task version is in bold, as in the paper. The same table can be made of each
//! run's mean over its last epochs instead, which a lucky epoch does not lift, or of its
//! value at one epoch, and of any other progress column (the distance a test episode
//! covers, the share of saturated actions).

use std::collections::{BTreeMap, BTreeSet};
use std::path::PathBuf;

use crate::runs::{RunRecord, task_version_order};
use crate::{LabError, mean_std};

/// The progress column the paper's table is made of.
pub const TEST_RETURN: &str = "AverageTestEpRet";

/// The progress column that numbers the epochs, from 1.
const EPOCH: &str = "Epoch";

/// What each run contributes to its cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RunStatistic {
    /// The maximum over epochs of the average test return: the paper's table.
    BestEpoch,
    /// The mean of the average test return over the run's last `n` epochs that have one.
    LastEpochs(usize),
    /// The value at epoch `n` (epochs count from 1); a run without one there is left out.
    AtEpoch(u32),
}

impl RunStatistic {
    /// The statistic of a run's `(epoch, value)` pairs, those whose value is finite.
    fn of(self, values: &[(f64, f64)]) -> Option<f64> {
        match self {
            Self::BestEpoch => values.iter().map(|&(_, v)| v).reduce(f64::max),
            Self::LastEpochs(n) => {
                let last = &values[values.len().saturating_sub(n)..];
                (!last.is_empty()).then(|| last.iter().map(|&(_, v)| v).sum::<f64>() / last.len() as f64)
            }
            Self::AtEpoch(n) => values.iter().find(|&&(epoch, _)| epoch == f64::from(n)).map(|&(_, v)| v),
        }
    }

    /// Why a run has no entry in a table of `column`: no finite value there yet, or none at
    /// the epoch asked for.
    pub fn left_out_because(self, column: &str) -> String {
        match self {
            Self::AtEpoch(n) => format!("no value in {column} at epoch {n}"),
            Self::BestEpoch | Self::LastEpochs(_) => format!("no epoch has a value in {column} yet"),
        }
    }

    /// The statistic's name in the CSV: `best_epoch` or `last_N_epochs`, with `_of_<column>`
    /// after it when the column is not the test return.
    fn csv_name(self, column: &str) -> String {
        let name = match self {
            Self::BestEpoch => "best_epoch".to_string(),
            Self::LastEpochs(n) => format!("last_{n}_epochs"),
            Self::AtEpoch(n) => format!("epoch_{n}"),
        };
        if column == TEST_RETURN { name } else { format!("{name}_of_{column}") }
    }

    /// The caption's opening, and the word for the bold cells: the paper's wording for the
    /// test return, the column's own name (and "highest") for any other column.
    fn caption(self, column: &str) -> (String, &'static str) {
        let (what, bold) = if column == TEST_RETURN { ("average test return", "best") } else { (column, "highest") };
        let (first, rest) = what.split_at(1);
        let what_capitalised = format!("{}{rest}", first.to_uppercase());
        let opening = match self {
            Self::BestEpoch => format!("Maximum {what} (the maximum over epochs of {column})"),
            Self::LastEpochs(n) => {
                let epochs = if n == 1 { "epoch".to_string() } else { format!("{n} epochs") };
                format!(
                    "{what_capitalised} over the last {epochs} (each run's mean of {column} over its last {epochs}, \
                     epochs without one skipped)"
                )
            }
            Self::AtEpoch(n) => format!(
                "{what_capitalised} at epoch {n} (each run's {column} at epoch {n}, runs without one there left out)"
            ),
        };
        (opening, bold)
    }
}

/// One algorithm on one task version.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// Each run's statistic: its maximum average test return, its last epochs' mean, or its
    /// value at one epoch.
    pub per_run: Vec<f64>,
    pub mean: f64,
    pub std: f64,
}

/// What one run entered in its cell.
#[derive(Debug, Clone, PartialEq)]
pub struct RunEntry {
    pub dir: PathBuf,
    pub task: String,
    pub algorithm: String,
    pub value: f64,
}

/// The table: task versions as rows, algorithms as columns, made of one progress column.
#[derive(Debug, Clone, PartialEq)]
pub struct ResultTable {
    /// Task versions in the paper's order (MDP, RV, FLK, RN, RSM).
    pub tasks: Vec<String>,
    /// Algorithms in alphabetical order.
    pub algorithms: Vec<String>,
    cells: BTreeMap<(String, String), Cell>,
    /// Every run's entry, in the table's order, then by run directory.
    pub entries: Vec<RunEntry>,
    /// Runs left out because no epoch (or not the one asked for) has a value in the column.
    pub without_value: Vec<PathBuf>,
    /// The progress column each run's entry is made of.
    pub column: String,
    statistic: RunStatistic,
}

impl ResultTable {
    /// The table of `column` (`TEST_RETURN` for the paper's), each run entering `statistic`
    /// of its epochs' finite values.
    pub fn from_runs(runs: &[RunRecord], column: &str, statistic: RunStatistic) -> Result<Self, LabError> {
        let mut entries = Vec::new();
        let mut without_value = Vec::new();
        for run in runs {
            let column_of = |name: &str| {
                run.progress.column(name).ok_or_else(|| LabError::RunDir {
                    dir: run.dir.clone(),
                    message: format!("progress.txt has no {name} column"),
                })
            };
            let values: Vec<(f64, f64)> =
                column_of(EPOCH)?.into_iter().zip(column_of(column)?).filter(|(_, v)| v.is_finite()).collect();
            match statistic.of(&values) {
                Some(value) => entries.push(RunEntry {
                    dir: run.dir.clone(),
                    task: run.task.clone(),
                    algorithm: run.exp_name.clone(),
                    value,
                }),
                None => without_value.push(run.dir.clone()),
            }
        }
        let mut per_run: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
        for entry in &entries {
            per_run.entry((entry.task.clone(), entry.algorithm.clone())).or_default().push(entry.value);
        }
        let mut tasks: Vec<String> =
            per_run.keys().map(|(t, _)| t.clone()).collect::<BTreeSet<_>>().into_iter().collect();
        tasks.sort_by_key(|t| task_version_order(t));
        entries.sort_by_cached_key(|e| (task_version_order(&e.task), e.algorithm.clone(), e.dir.clone()));
        let algorithms = per_run.keys().map(|(_, a)| a.clone()).collect::<BTreeSet<_>>().into_iter().collect();
        let cells = per_run
            .into_iter()
            .map(|(key, per_run)| {
                let (mean, std) = mean_std(&per_run);
                (key, Cell { per_run, mean, std })
            })
            .collect();
        Ok(Self { tasks, algorithms, cells, entries, without_value, column: column.to_string(), statistic })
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
        let counts: BTreeSet<usize> = self.cells.values().map(|c| c.per_run.len()).collect();
        let seeds = match (counts.first(), counts.last()) {
            (Some(a), Some(b)) if a == b => format!("{a} seed{}", if *a == 1 { "" } else { "s" }),
            (Some(a), Some(b)) => format!("{a} to {b} seeds (the CSV's `runs` column has each count)"),
            _ => "no seeds".to_string(),
        };
        let (opening, bold) = self.statistic.caption(&self.column);
        let mut out =
            format!("{opening}, mean ± standard deviation over {seeds}; the {bold} of each task version in bold.\n\n");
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

    /// One line per algorithm and task version, full precision:
    /// `task,algorithm,runs,mean,std,best,statistic`, the last naming what each run entered.
    pub fn csv(&self) -> String {
        let statistic = self.statistic.csv_name(&self.column);
        let mut out = String::from("task,algorithm,runs,mean,std,best,statistic\n");
        for task in &self.tasks {
            let best = self.best(task);
            for algorithm in &self.algorithms {
                if let Some(c) = self.cell(task, algorithm) {
                    let fields = [csv_field(task), csv_field(algorithm)];
                    out += &format!(
                        "{},{},{},{},{},{},{statistic}\n",
                        fields[0],
                        fields[1],
                        c.per_run.len(),
                        c.mean,
                        c.std,
                        c.mean == best
                    );
                }
            }
        }
        out
    }

    /// One line per run, full precision: `task,algorithm,run,value,statistic`, `run` being
    /// the run directory and `value` what the run entered in its cell.
    pub fn per_run_csv(&self) -> String {
        let statistic = self.statistic.csv_name(&self.column);
        let mut out = String::from("task,algorithm,run,value,statistic\n");
        for entry in &self.entries {
            let fields = [&entry.task, &entry.algorithm, &entry.dir.display().to_string()].map(|f| csv_field(f));
            out += &format!("{},{},{},{},{statistic}\n", fields[0], fields[1], fields[2], entry.value);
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
            total_steps: None,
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
        let table = ResultTable::from_runs(&runs, TEST_RETURN, RunStatistic::BestEpoch).unwrap();
        assert_eq!(table.tasks, ["Pendulum/MDP", "Pendulum/POMDP-FLK(0.2)"]);
        assert_eq!(table.algorithms, ["LSTM-TD3(5)", "TD3"]);
        let td3 = table.cell("Pendulum/MDP", "TD3").unwrap();
        // Maxima -200 and -100: mean -150, population std 50.
        assert_eq!((td3.per_run.as_slice(), td3.mean, td3.std), (&[-200.0, -100.0][..], -150.0, 50.0));
        assert_eq!(table.without_value, [PathBuf::from("TD3-Pendulum/POMDP-RV-0")]);
        let markdown = table.markdown();
        assert!(markdown.contains("over 1 to 2 seeds"), "{markdown}");
        assert!(markdown.contains("| Pendulum/MDP | -400.0 ± 0.0 | **-150.0 ± 50.0** |"), "{markdown}");
        assert!(markdown.contains("| Pendulum/POMDP-FLK(0.2) | – | **-700.0 ± 0.0** |"), "{markdown}");
        assert_eq!(
            table.csv(),
            "task,algorithm,runs,mean,std,best,statistic\n\
             Pendulum/MDP,LSTM-TD3(5),1,-400,0,false,best_epoch\n\
             Pendulum/MDP,TD3,2,-150,50,true,best_epoch\n\
             Pendulum/POMDP-FLK(0.2),TD3,1,-700,0,true,best_epoch\n"
        );
        assert_eq!(
            table.per_run_csv(),
            "task,algorithm,run,value,statistic\n\
             Pendulum/MDP,LSTM-TD3(5),LSTM-TD3(5)-Pendulum/MDP-0,-400,best_epoch\n\
             Pendulum/MDP,TD3,TD3-Pendulum/MDP-0,-200,best_epoch\n\
             Pendulum/MDP,TD3,TD3-Pendulum/MDP-1,-100,best_epoch\n\
             Pendulum/POMDP-FLK(0.2),TD3,TD3-Pendulum/POMDP-FLK(0.2)-0,-700,best_epoch\n"
        );

        // The last two epochs with a return: (-200 - 300) / 2 and (-800 - 100) / 2.
        let last = ResultTable::from_runs(&runs, TEST_RETURN, RunStatistic::LastEpochs(2)).unwrap();
        let td3 = last.cell("Pendulum/MDP", "TD3").unwrap();
        assert_eq!((td3.per_run.as_slice(), td3.mean, td3.std), (&[-250.0, -450.0][..], -350.0, 100.0));
        assert_eq!(last.cell("Pendulum/MDP", "LSTM-TD3(5)").unwrap().per_run, [-400.0], "fewer epochs than asked");
        let markdown = last.markdown();
        let caption =
            "Average test return over the last 2 epochs (each run's mean of AverageTestEpRet over its last 2 epochs";
        assert!(markdown.starts_with(caption), "{markdown}");
        assert!(markdown.contains("| Pendulum/MDP | -400.0 ± 0.0 | **-350.0 ± 100.0** |"), "{markdown}");
        assert!(last.csv().contains("Pendulum/MDP,TD3,2,-350,100,true,last_2_epochs\n"), "{}", last.csv());
    }

    /// `run` with a second progress column, one value per epoch.
    fn with_column(mut run: RunRecord, name: &str, values: &[f64]) -> RunRecord {
        run.progress.columns.push(name.into());
        for (row, value) in run.progress.rows.iter_mut().zip(values) {
            row.push(*value);
        }
        run
    }

    #[test]
    fn a_table_of_another_column_is_made_the_same_way_and_names_it() {
        let runs = [
            with_column(run("TD3", "Hopper/MDP", 0, &[100.0, 300.0]), "AverageTestDistance", &[2.0, 1.5]),
            with_column(run("TD3", "Hopper/MDP", 1, &[200.0, 100.0]), "AverageTestDistance", &[f64::NAN, 4.0]),
        ];
        let table = ResultTable::from_runs(&runs, "AverageTestDistance", RunStatistic::BestEpoch).unwrap();
        let td3 = table.cell("Hopper/MDP", "TD3").unwrap();
        assert_eq!((td3.per_run.as_slice(), td3.mean, td3.std), (&[2.0, 4.0][..], 3.0, 1.0));
        let markdown = table.markdown();
        let caption = "Maximum AverageTestDistance (the maximum over epochs of AverageTestDistance), mean ± \
                       standard deviation over 2 seeds; the highest of each task version in bold.";
        assert!(markdown.starts_with(caption), "{markdown}");
        let csv = table.csv();
        assert!(csv.ends_with("Hopper/MDP,TD3,2,3,1,true,best_epoch_of_AverageTestDistance\n"), "{csv}");
        assert!(table.per_run_csv().ends_with("TD3-Hopper/MDP-1,4,best_epoch_of_AverageTestDistance\n"));

        let last = ResultTable::from_runs(&runs, "AverageTestDistance", RunStatistic::LastEpochs(1)).unwrap();
        assert_eq!(last.cell("Hopper/MDP", "TD3").unwrap().per_run, [1.5, 4.0]);
        assert!(last.markdown().starts_with("AverageTestDistance over the last epoch (each run's mean of"));
        assert!(last.csv().contains(",last_1_epochs_of_AverageTestDistance\n"), "{}", last.csv());
    }

    #[test]
    fn a_table_at_one_epoch_takes_each_runs_value_there_and_leaves_out_runs_without_one() {
        let runs = [
            with_column(run("TD3", "Hopper/MDP", 0, &[100.0, 300.0, 50.0]), "ActSaturation", &[1.0, 0.5, 0.25]),
            with_column(run("TD3", "Hopper/MDP", 1, &[200.0, 100.0]), "ActSaturation", &[0.75, f64::NAN]),
            with_column(run("TD3", "Hopper/MDP", 2, &[200.0, 100.0]), "ActSaturation", &[0.5, 0.0]),
            with_column(run("TD3", "Hopper/MDP", 3, &[200.0]), "ActSaturation", &[1.0]),
        ];
        let table = ResultTable::from_runs(&runs, "ActSaturation", RunStatistic::AtEpoch(2)).unwrap();
        assert_eq!(table.cell("Hopper/MDP", "TD3").unwrap().per_run, [0.5, 0.0]);
        let left_out = ["TD3-Hopper/MDP-1", "TD3-Hopper/MDP-3"].map(PathBuf::from);
        assert_eq!(table.without_value, left_out, "a nan at epoch 2, and no epoch 2");
        let caption = "ActSaturation at epoch 2 (each run's ActSaturation at epoch 2, runs without one there \
                       left out), mean ± standard deviation over 2 seeds; the highest of each task version in bold.";
        assert!(table.markdown().starts_with(caption), "{}", table.markdown());
        assert!(table.per_run_csv().ends_with("TD3-Hopper/MDP-2,0,epoch_2_of_ActSaturation\n"));
        let returns = ResultTable::from_runs(&runs, TEST_RETURN, RunStatistic::AtEpoch(1)).unwrap();
        assert_eq!(returns.cell("Hopper/MDP", "TD3").unwrap().per_run, [100.0, 200.0, 200.0, 200.0]);
        assert!(returns.csv().ends_with(",epoch_1\n"), "{}", returns.csv());
    }

    #[test]
    fn a_run_without_the_test_return_column_is_named() {
        let mut bad = run("TD3", "Pendulum/MDP", 0, &[1.0]);
        bad.progress.columns[1] = "Other".into();
        let error = ResultTable::from_runs(&[bad], TEST_RETURN, RunStatistic::BestEpoch).unwrap_err().to_string();
        assert!(error.contains("TD3-Pendulum/MDP-0") && error.contains("no AverageTestEpRet column"), "{error}");
    }

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("TD3 [a=1, b=2]"), "\"TD3 [a=1, b=2]\"");
        assert_eq!(csv_field("say \"x\""), "\"say \"\"x\"\"\"");
        assert_eq!(csv_field("TD3"), "TD3");
    }
}
