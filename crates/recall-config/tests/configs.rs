//! Every config shipped under `configs/` loads, and `configs/defaults.toml` is exactly
//! the built-in defaults, so the file that documents them cannot drift.

use std::path::{Path, PathBuf};

use recall_config::RunConfig;

fn configs_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs")
}

fn toml_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            toml_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "toml") {
            out.push(path);
        }
    }
}

#[test]
fn every_shipped_run_config_loads() {
    let mut files = Vec::new();
    toml_files(&configs_dir(), &mut files);
    let runs: Vec<_> = files.iter().filter(|p| !p.components().any(|c| c.as_os_str() == "experiments")).collect();
    assert!(runs.len() >= 15, "expected the default, the defaults and the paper's algorithms, found {runs:?}");
    for path in runs {
        RunConfig::load(Some(path), &[]).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    }
}

#[test]
fn defaults_toml_is_the_built_in_defaults() {
    let path = configs_dir().join("defaults.toml");
    assert_eq!(RunConfig::load(Some(&path), &[]).unwrap(), RunConfig::default());
}
