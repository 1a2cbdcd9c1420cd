//! The paper's evaluations as library code behind `recall experiment`, `recall table`,
//! `recall plot` and `recall eval`: many runs at once, and what is read off them.
//!
//! Layout:
//! - [`grid`]: the grid file (`configs/experiments/*.toml`) and its expansion into one
//!   planned run per algorithm × task × sensor model × seed × swept value;
//! - [`runner`]: runs a grid as child `recall train` processes, `jobs` at a time, resumable;
//! - [`runs`]: finding run directories and reading their `config.json` and `progress.txt`;
//! - [`table`]: the paper's table: maximum average test return, mean ± std over seeds;
//! - [`curves`]: learning curves (any progress column) averaged over seeds;
//! - [`eval`]: deterministic test episodes of a trained agent on another sensor model or
//!   with another history length, and their summaries over seeds;
//! - [`plot`]: the figures (learning curves, cross-evaluation bars, history-length lines)
//!   as PNG and SVG, with an embedded font so no system font library is needed.
#![forbid(unsafe_code)]

use std::path::PathBuf;

pub mod curves;
pub mod eval;
pub mod grid;
pub mod plot;
pub mod runner;
pub mod runs;
pub mod table;

/// Everything that can go wrong in this crate; each message names the file, key or run.
#[derive(Debug, thiserror::Error)]
pub enum LabError {
    #[error("cannot read {}: {reason}", path.display())]
    Read { path: PathBuf, reason: std::io::Error },
    #[error("cannot write {}: {reason}", path.display())]
    Write { path: PathBuf, reason: std::io::Error },
    #[error("grid file {}: {message}", path.display())]
    Grid { path: PathBuf, message: String },
    #[error("run directory {}: {message}", dir.display())]
    RunDir { dir: PathBuf, message: String },
    #[error("no run directory (a directory with {marker}) under {}", path.display())]
    NoRuns { path: PathBuf, marker: &'static str },
    #[error(transparent)]
    Config(#[from] recall_config::ConfigError),
    #[error("evaluating {}: {message}", dir.display())]
    Eval { dir: PathBuf, message: String },
    #[error("drawing {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
    /// A command-line argument that names nothing usable.
    #[error("{0}")]
    Argument(String),
}

/// Writes a file, naming it in the error.
pub fn write_file(path: &std::path::Path, contents: impl AsRef<[u8]>) -> Result<(), LabError> {
    std::fs::write(path, contents).map_err(|reason| LabError::Write { path: path.to_path_buf(), reason })
}

/// Reads a file to a string, naming it in the error.
pub(crate) fn read_file(path: &std::path::Path) -> Result<String, LabError> {
    std::fs::read_to_string(path).map_err(|reason| LabError::Read { path: path.to_path_buf(), reason })
}

/// Mean and standard deviation of a series, the standard deviation being the population
/// one (numpy's default, and Spinning Up's), as the paper's ± is.
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}
