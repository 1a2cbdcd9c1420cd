//! The grid file and its expansion into runs. A grid is the cross product of algorithms
//! × tasks × sensor models × seeds × the values of every swept key:
//!
//! ```toml
//! algos = ["../algos/td3.toml", "../algos/lstm-td3-5.toml"]  # run configs, relative to this file
//! tasks = ["Pendulum", "InvertedPendulum"]
//! sensors = ["MDP", "POMDP-FLK(0.2)"]  # optional; without it each task is taken as named
//! seeds = [0, 1, 2]
//!
//! [set]  # any config key, for every run
//! train.total_steps = 50000
//!
//! [sweep]  # any config key with a list of values; each value is a run of its own
//! "algo.act_noise" = [0.1, 0.2]
//!
//! [eval]  # optional: evaluate each run once trained, into its eval.jsonl
//! tasks = ["MDP", "POMDP-FLK(0.2)"]  # task versions or sensor models; default: its own
//! history_lengths = [0, 1, 3, 5]     # default: its own
//! episodes = 10                      # the default
//! seed = 0                           # the default
//! ```
//!
//! Every run is resolved (and so validated) here, before anything starts: a wrong key in
//! `[set]` or `[sweep]` fails the whole grid at once, naming the key. A swept value is
//! written into the run's `exp_name` (`TD3 [algo.act_noise=0.2]`), so the table and the
//! plots tell the swept runs apart.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use recall_config::RunConfig;
use recall_env::{SensorModel, TaskId};
use serde::Deserialize;

use crate::eval::{EvalPlan, EvalTask};
use crate::{LabError, read_file};

/// The grid file as written. Unknown keys are errors.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    /// Run config files (`configs/algos/*.toml`), relative to the grid file.
    algos: Vec<PathBuf>,
    /// Task names, with or without a sensor model.
    tasks: Vec<String>,
    /// Sensor models every task is crossed with.
    #[serde(default)]
    sensors: Vec<String>,
    seeds: Vec<u64>,
    /// Overrides applied to every run.
    #[serde(default)]
    set: toml::Table,
    /// Keys with a list of values each.
    #[serde(default)]
    sweep: toml::Table,
    /// What every run is evaluated on once trained.
    eval: Option<GridEval>,
}

/// The grid file's `[eval]` table as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridEval {
    #[serde(default)]
    tasks: Vec<String>,
    #[serde(default)]
    history_lengths: Vec<usize>,
    #[serde(default = "default_eval_episodes")]
    episodes: usize,
    #[serde(default)]
    seed: u64,
}

fn default_eval_episodes() -> usize {
    crate::eval::DEFAULT_EPISODES
}

impl GridEval {
    fn plan(self) -> Result<EvalPlan, String> {
        if self.episodes == 0 {
            return Err("[eval] episodes must be at least 1".into());
        }
        let tasks = self
            .tasks
            .iter()
            .map(|t| t.parse::<EvalTask>().map_err(|e| format!("in [eval] tasks: {e}")))
            .collect::<Result<_, _>>()?;
        Ok(EvalPlan { tasks, history_lengths: self.history_lengths, episodes: self.episodes, seed: self.seed })
    }
}

/// Keys the grid sets itself, from its own lists.
const GRID_KEYS: &[&str] = &["task", "seed"];

/// One run of a grid: what `recall train` is given, and the config that it resolves to.
#[derive(Debug, Clone, PartialEq)]
pub struct RunPlan {
    /// The run directory's name, unique in the grid: `<exp_name>_<task>_s<seed>`, made safe for a path.
    pub name: String,
    /// The run config file the overrides apply to.
    pub algo_config: PathBuf,
    /// `key=value` overrides in order: `[set]`, the swept values, the run's `exp_name`
    /// (when swept), `task`, `seed`.
    pub overrides: Vec<String>,
    /// The resolved config, as the run directory's `config.toml` will hold it.
    pub config: RunConfig,
    /// What the run is evaluated on once trained (the grid's `[eval]`).
    pub eval: Option<EvalPlan>,
}

impl RunPlan {
    /// The arguments of `recall train` for this run.
    pub fn train_args(&self, runs_dir: &Path) -> Vec<String> {
        let mut args = vec!["train".to_string(), self.algo_config.display().to_string()];
        for item in &self.overrides {
            args.extend(["--set".to_string(), item.clone()]);
        }
        args.extend([
            "--runs-dir".to_string(),
            runs_dir.display().to_string(),
            "--run-name".to_string(),
            self.name.clone(),
            "--quiet".to_string(),
        ]);
        args
    }
}

/// Reads a grid file and expands it into its runs, in the order they are started: seed
/// by seed, so a grid stopped half way has every algorithm and task on the first seeds.
pub fn load(path: &Path) -> Result<Vec<RunPlan>, LabError> {
    let base = path.parent().unwrap_or(Path::new("."));
    expand(path, base, &read_file(path)?)
}

/// Expands grid text; `origin` names the file in errors, `base` is where `algos` are relative to.
pub fn expand(origin: &Path, base: &Path, text: &str) -> Result<Vec<RunPlan>, LabError> {
    let error = |message: String| LabError::Grid { path: origin.to_path_buf(), message };
    let file: GridFile = toml::from_str(text).map_err(|e| error(e.to_string()))?;
    for (key, list) in [("algos", file.algos.len()), ("tasks", file.tasks.len()), ("seeds", file.seeds.len())] {
        if list == 0 {
            return Err(error(format!("`{key}` is empty; a grid needs at least one")));
        }
    }
    let tasks = task_versions(&file.tasks, &file.sensors).map_err(error)?;
    let set = flatten(&file.set);
    let sweep = swept_values(&file.sweep).map_err(error)?;
    if let Some(key) =
        set.iter().map(|(k, _)| k).chain(sweep.iter().map(|(k, _)| k)).find(|k| GRID_KEYS.contains(&k.as_str()))
    {
        return Err(error(format!(
            "`{key}` comes from the grid's own lists (tasks, sensors, seeds), not from [set] or [sweep]"
        )));
    }
    let eval = file.eval.map(GridEval::plan).transpose().map_err(error)?;
    let combinations = cross_product(&sweep);
    let mut plans = Vec::new();
    for seed in &file.seeds {
        for task in &tasks {
            for algo in &file.algos {
                for swept in &combinations {
                    let plan = plan(&base.join(algo), &set, swept, task, *seed, &eval);
                    plans.push(plan.map_err(|e| error(e.to_string()))?);
                }
            }
        }
    }
    let mut names = BTreeSet::new();
    if let Some(plan) = plans.iter().find(|p| !names.insert(p.name.as_str())) {
        return Err(error(format!(
            "two runs would share the directory `{}`; give the algorithm configs different exp_name values",
            plan.name
        )));
    }
    Ok(plans)
}

fn plan(
    algo_config: &Path,
    set: &[(String, toml::Value)],
    swept: &[(String, toml::Value)],
    task: &TaskId,
    seed: u64,
    eval: &Option<EvalPlan>,
) -> Result<RunPlan, LabError> {
    let assignment = |(key, value): &(String, toml::Value)| format!("{key}={value}");
    let mut overrides: Vec<String> = set.iter().chain(swept).map(assignment).collect();
    overrides.push(format!("task={}", toml::Value::String(task.to_string())));
    overrides.push(format!("seed={seed}"));
    let mut config = RunConfig::load(Some(algo_config), &overrides)?;
    if !swept.is_empty() {
        let values: Vec<String> = swept.iter().map(assignment).collect();
        config.exp_name = format!("{} [{}]", config.exp_name, values.join(", "));
        overrides.insert(overrides.len() - 2, format!("exp_name={}", toml::Value::String(config.exp_name.clone())));
    }
    let algo_config = algo_config.to_path_buf();
    Ok(RunPlan { name: run_name(&config), algo_config, overrides, config, eval: eval.clone() })
}

/// Every task crossed with every sensor model, or the tasks as named without sensors.
fn task_versions(tasks: &[String], sensors: &[String]) -> Result<Vec<TaskId>, String> {
    let parse_task = |name: &str| name.parse::<TaskId>().map_err(|e| format!("in `tasks`: {e}"));
    if sensors.is_empty() {
        return tasks.iter().map(|t| parse_task(t)).collect();
    }
    let models: Vec<SensorModel> =
        sensors.iter().map(|s| s.parse().map_err(|e| format!("in `sensors`: {e}"))).collect::<Result<_, _>>()?;
    let mut versions = Vec::new();
    for name in tasks {
        let task = parse_task(name)?;
        if !task.sensor.stages.is_empty() || name.contains('/') {
            return Err(format!("task `{name}` names a sensor model; with `sensors` set, name the task alone"));
        }
        versions.extend(models.iter().map(|sensor| TaskId { sensor: sensor.clone(), ..task.clone() }));
    }
    Ok(versions)
}

fn swept_values(sweep: &toml::Table) -> Result<Vec<(String, Vec<toml::Value>)>, String> {
    flatten(sweep)
        .into_iter()
        .map(|(key, value)| match value {
            toml::Value::Array(values) if !values.is_empty() => Ok((key, values)),
            _ => Err(format!("sweep key `{key}` must be a non-empty list of values, e.g. {key} = [1, 2]")),
        })
        .collect()
}

/// Every choice of one value per swept key; one empty choice when nothing is swept.
fn cross_product(sweep: &[(String, Vec<toml::Value>)]) -> Vec<Vec<(String, toml::Value)>> {
    let mut combinations = vec![Vec::new()];
    for (key, values) in sweep {
        combinations = combinations
            .into_iter()
            .flat_map(|chosen| {
                values.iter().map(move |value| {
                    let mut next = chosen.clone();
                    next.push((key.clone(), value.clone()));
                    next
                })
            })
            .collect();
    }
    combinations
}

/// A table's leaves as `(dotted.key, value)`, sorted by key: `[set] train.total_steps = 5`
/// and `[set] "train.total_steps" = 5` both give `("train.total_steps", 5)`.
pub(crate) fn flatten(table: &toml::Table) -> Vec<(String, toml::Value)> {
    let mut leaves = Vec::new();
    for (key, value) in table {
        match value {
            toml::Value::Table(inner) => {
                leaves.extend(flatten(inner).into_iter().map(|(k, v)| (format!("{key}.{k}"), v)));
            }
            other => leaves.push((key.clone(), other.clone())),
        }
    }
    leaves.sort_by(|a, b| a.0.cmp(&b.0));
    leaves
}

/// `<exp_name>_<task>_s<seed>` with every run of characters other than letters, digits,
/// `-` and `.` replaced by one `_`.
fn run_name(config: &RunConfig) -> String {
    let raw = format!("{}_{}_s{}", config.exp_name, config.task, config.seed);
    let mut name = String::with_capacity(raw.len());
    for c in raw.chars() {
        if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
            name.push(c);
        } else if !name.ends_with('_') {
            name.push('_');
        }
    }
    name.trim_matches('_').to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A directory with two one-line algorithm configs, as `configs/algos/` has.
    fn algos() -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("td3.toml"), "exp_name = \"TD3\"\n[algo]\nname = \"td3\"\n").unwrap();
        std::fs::write(dir.path().join("lstm.toml"), "exp_name = \"LSTM-TD3(5)\"\n").unwrap();
        dir
    }

    fn expand_text(dir: &Path, text: &str) -> Result<Vec<RunPlan>, LabError> {
        expand(&dir.join("grid.toml"), dir, text)
    }

    #[test]
    fn a_grid_is_the_cross_product_seed_by_seed() {
        let dir = algos();
        let text = r#"
            algos = ["td3.toml", "lstm.toml"]
            tasks = ["Pendulum"]
            sensors = ["MDP", "POMDP-FLK(0.2)"]
            seeds = [0, 1]
            [set]
            train.total_steps = 600
            "network.mlp" = [16]
        "#;
        let plans = expand_text(dir.path(), text).unwrap();
        let names: Vec<&str> = plans.iter().map(|p| p.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "TD3_Pendulum_MDP_s0",
                "LSTM-TD3_5_Pendulum_MDP_s0",
                "TD3_Pendulum_POMDP-FLK_0.2_s0",
                "LSTM-TD3_5_Pendulum_POMDP-FLK_0.2_s0",
                "TD3_Pendulum_MDP_s1",
                "LSTM-TD3_5_Pendulum_MDP_s1",
                "TD3_Pendulum_POMDP-FLK_0.2_s1",
                "LSTM-TD3_5_Pendulum_POMDP-FLK_0.2_s1",
            ]
        );
        let last = &plans[7];
        assert_eq!(
            last.overrides,
            ["network.mlp=[16]", "train.total_steps=600", "task=\"Pendulum/POMDP-FLK(0.2)\"", "seed=1"]
        );
        assert_eq!((last.config.seed, last.config.train.total_steps), (1, 600));
        assert_eq!(last.config.task.to_string(), "Pendulum/POMDP-FLK(0.2)");
        let args = last.train_args(Path::new("out"));
        assert_eq!(args[..2], ["train".to_string(), dir.path().join("lstm.toml").display().to_string()]);
        assert_eq!(args[args.len() - 5..], ["--runs-dir", "out", "--run-name", &last.name, "--quiet"]);
    }

    #[test]
    fn an_eval_table_goes_to_every_run_with_its_defaults() {
        let dir = algos();
        let grid = "algos = [\"td3.toml\", \"lstm.toml\"]\ntasks = [\"Pendulum\"]\nseeds = [0, 1]\n";
        assert!(expand_text(dir.path(), grid).unwrap().iter().all(|p| p.eval.is_none()));
        let with_eval =
            format!("{grid}[eval]\ntasks = [\"POMDP-FLK(0.2)\", \"Pendulum/MDP\"]\nhistory_lengths = [0, 5]\n");
        let expected = EvalPlan {
            tasks: vec!["POMDP-FLK(0.2)".parse().unwrap(), "Pendulum/MDP".parse().unwrap()],
            history_lengths: vec![0, 5],
            episodes: 10,
            seed: 0,
        };
        let plans = expand_text(dir.path(), &with_eval).unwrap();
        assert_eq!(plans.len(), 4);
        assert!(plans.iter().all(|p| p.eval.as_ref() == Some(&expected)));
    }

    #[test]
    fn swept_values_multiply_the_grid_and_name_the_runs() {
        let dir = algos();
        let text = r#"
            algos = ["td3.toml"]
            tasks = ["Pendulum/POMDP-RV", "Pendulum(max_steps=50)"]
            seeds = [3]
            [sweep]
            algo.act_noise = [0.1, 0.3]
            "train.test_episodes" = [1, 2]
        "#;
        let plans = expand_text(dir.path(), text).unwrap();
        assert_eq!(plans.len(), 2 * 2 * 2);
        let p = &plans[3];
        assert_eq!(p.config.exp_name, "TD3 [algo.act_noise=0.3, train.test_episodes=2]");
        assert_eq!((p.config.algo.act_noise, p.config.train.test_episodes), (0.3, 2));
        assert_eq!(p.name, "TD3_algo.act_noise_0.3_train.test_episodes_2_Pendulum_POMDP-RV_s3");
        assert_eq!(plans[4].config.task.to_string(), "Pendulum(max_steps=50)/MDP");
        assert!(p.overrides.contains(&"exp_name=\"TD3 [algo.act_noise=0.3, train.test_episodes=2]\"".to_string()));
    }

    #[test]
    fn mistakes_are_errors_that_name_the_key() {
        let dir = algos();
        let grid = |extra: &str| format!("algos = [\"td3.toml\"]\ntasks = [\"Pendulum\"]\nseeds = [0]\n{extra}");
        let message = |extra: &str| expand_text(dir.path(), &grid(extra)).unwrap_err().to_string();
        assert!(message("sensor = [\"MDP\"]").contains("unknown field `sensor`"), "{}", message("sensor = [\"MDP\"]"));
        let unknown = message("[set]\ntrain.totl_steps = 5");
        assert!(unknown.contains("train.totl_steps"), "{unknown}");
        assert!(message("[sweep]\n\"algo.gamma\" = 0.9").contains("sweep key `algo.gamma` must be a non-empty list"));
        assert!(message("[set]\nseed = 4").contains("`seed` comes from the grid's own lists"));
        assert!(message("sensors = [\"POMDP-XYZ\"]").contains("unknown sensor model `POMDP-XYZ`"));
        let missing = expand_text(dir.path(), "algos = [\"nope.toml\"]\ntasks = [\"Pendulum\"]\nseeds = [0]\n");
        assert!(missing.unwrap_err().to_string().contains("nope.toml"));
        let empty = expand_text(dir.path(), "algos = []\ntasks = [\"Pendulum\"]\nseeds = [0]\n");
        assert!(empty.unwrap_err().to_string().contains("`algos` is empty"));
        let both = "algos = [\"td3.toml\"]\ntasks = [\"Pendulum/MDP\"]\nsensors = [\"MDP\"]\nseeds = [0]\n";
        assert!(expand_text(dir.path(), both).unwrap_err().to_string().contains("name the task alone"));
        assert!(message("[eval]\nepisodes = 0").contains("[eval] episodes must be at least 1"));
        assert!(message("[eval]\ntasks = [\"POMDP-XYZ\"]").contains("in [eval] tasks"));
        assert!(message("[eval]\nhistory_length = [1]").contains("unknown field `history_length`"));
        let twice = "algos = [\"td3.toml\", \"td3.toml\"]\ntasks = [\"Pendulum\"]\nseeds = [0]\n";
        assert!(expand_text(dir.path(), twice).unwrap_err().to_string().contains("share the directory"));
    }

    /// Every grid the repository ships (`configs/experiments/`) loads, so a renamed algorithm
    /// config or a mistyped key shows up here rather than hours into a grid.
    #[test]
    fn every_shipped_grid_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/experiments");
        let mut grids = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|ext| ext == "toml") {
                let plans = load(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
                assert!(!plans.is_empty(), "{}", path.display());
                grids += 1;
            }
        }
        assert!(grids >= 6, "found {grids} grids in {}", dir.display());
    }
}
