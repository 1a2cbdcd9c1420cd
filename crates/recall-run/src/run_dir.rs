//! A run's directory: `config.toml` (the resolved config, loadable as it is),
//! `config.json` (Spinning Up's, with `exp_name`; `matrix_kernel`, as the run's curve
//! repeats only on the same kernel; and `task_signature`, the task's dynamics as
//! [`recall_env::signature`] sums them up), `progress.txt` (tab-separated, one
//! row per epoch), `metrics.jsonl` (one JSON object per metric: epochs, episodes and, in
//! a run over Zenoh, every role's reports but the per-update ones) and `checkpoints/`.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use recall_config::RunConfig;
use serde_json::json;

use crate::stats::{COLUMNS, EpochRecord};

pub struct RunDir {
    path: PathBuf,
    progress: BufWriter<File>,
    metrics: BufWriter<File>,
}

impl RunDir {
    /// Creates (or reuses, emptying its logs) the directory and writes the config files.
    pub fn create(path: &Path, config: &RunConfig) -> std::io::Result<Self> {
        std::fs::create_dir_all(path.join("checkpoints"))?;
        std::fs::write(path.join("config.toml"), config.to_toml())?;
        let mut spinning_up = serde_json::to_value(config).map_err(std::io::Error::other)?;
        spinning_up["exp_name"] = json!(config.exp_name);
        spinning_up["matrix_kernel"] = json!(recall_nn::kernels::matrix_kernel());
        spinning_up["task_signature"] =
            json!(recall_env::dynamics_signature(&config.task).map_err(std::io::Error::other)?);
        std::fs::write(path.join("config.json"), serde_json::to_string_pretty(&spinning_up)?)?;
        let mut progress = BufWriter::new(File::create(path.join("progress.txt"))?);
        writeln!(progress, "{}", COLUMNS.join("\t"))?;
        progress.flush()?;
        let metrics = BufWriter::new(
            OpenOptions::new().create(true).write(true).truncate(true).open(path.join("metrics.jsonl"))?,
        );
        Ok(Self { path: path.to_path_buf(), progress, metrics })
    }

    /// Opens an existing run directory to go on with it (a restarted learner): the
    /// progress table and the metrics log are appended to, the config is left as it was.
    pub fn reopen(path: &Path, config: &RunConfig) -> std::io::Result<Self> {
        let progress_path = path.join("progress.txt");
        if !progress_path.exists() {
            return Self::create(path, config);
        }
        let append = |name: &str| OpenOptions::new().append(true).open(path.join(name));
        Ok(Self {
            path: path.to_path_buf(),
            progress: BufWriter::new(append("progress.txt")?),
            metrics: BufWriter::new(OpenOptions::new().create(true).append(true).open(path.join("metrics.jsonl"))?),
        })
    }

    pub fn checkpoint_path(&self) -> PathBuf {
        Self::checkpoint_path_in(&self.path)
    }

    /// Where the run directory at `path` keeps its checkpoint.
    pub fn checkpoint_path_in(path: &Path) -> PathBuf {
        path.join("checkpoints").join("latest.safetensors")
    }

    pub fn epoch(&mut self, record: &EpochRecord) -> std::io::Result<()> {
        let cells: Vec<String> = record.row().iter().map(|v| format!("{v:.6}")).collect();
        writeln!(self.progress, "{}", cells.join("\t"))?;
        self.progress.flush()?;
        writeln!(self.metrics, "{}", json!({ "kind": "epoch", "record": record }))?;
        self.metrics.flush()
    }

    /// Appends one JSON object to `metrics.jsonl`.
    pub fn log(&mut self, value: &serde_json::Value) -> std::io::Result<()> {
        writeln!(self.metrics, "{value}")
    }

    pub fn episode(&mut self, total_steps: usize, ret: f64, len: usize) -> std::io::Result<()> {
        writeln!(self.metrics, "{}", json!({ "kind": "episode", "step": total_steps, "return": ret, "length": len }))
    }
}
