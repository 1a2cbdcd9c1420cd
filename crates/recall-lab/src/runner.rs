//! Running a grid: every run is a child `recall train` process writing its own run
//! directory under the grid's output directory, with its output in `train.log` there,
//! `jobs` children at a time.
//!
//! Resuming: a run is finished when its directory holds the [`DONE_MARKER`], written
//! here only after the child exited successfully. Running a grid again skips the
//! finished runs and starts every other one again from scratch, so a grid that was
//! killed goes on where it stopped. A finished run whose `config.toml` differs from
//! what the grid now asks for is an error, naming the keys, rather than a silent mix. One
//! whose `task_signature` this build does not compute is named, with where the two part,
//! and kept.
//!
//! A grid with an `[eval]` table evaluates each run after it trains, before marking it
//! finished, and evaluates a finished run that has no stored evaluations yet (the table
//! was added later).

use std::collections::hash_map::Entry;
use std::collections::{BTreeSet, HashMap, VecDeque};
use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::sync::mpsc;
use std::time::Instant;

use recall_config::RunConfig;

use crate::eval::STORED_EVALUATIONS;
use crate::grid::{RunPlan, flatten};
use crate::{LabError, write_file};

/// The file that marks a run as finished.
pub const DONE_MARKER: &str = "done";
/// The child's standard output and error.
pub const LOG_FILE: &str = "train.log";

/// What happened to a run; the command line draws its progress bar from these.
#[derive(Debug)]
pub enum RunEvent<'a> {
    Started(&'a RunPlan),
    Finished { plan: &'a RunPlan, seconds: f64 },
    Failed { plan: &'a RunPlan, reason: String },
}

/// The grid's runs split by whether they are finished already.
#[derive(Debug)]
pub struct GridState<'a> {
    pub finished: Vec<&'a RunPlan>,
    pub to_run: Vec<&'a RunPlan>,
    /// Finished runs the grid's `[eval]` asks of that have no stored evaluations.
    pub to_evaluate: Vec<&'a RunPlan>,
    /// Finished runs whose recorded task signature this build does not compute, with
    /// where the two part. They stay finished: the cause may be a change of the task or
    /// a CPU that computes it differently, and only the user can tell.
    pub other_dynamics: Vec<(&'a RunPlan, String)>,
}

/// How a grid run ended.
#[derive(Debug, Default)]
pub struct GridOutcome {
    /// Runs finished by this invocation.
    pub finished: usize,
    /// Runs that failed, with the reason.
    pub failed: Vec<(String, String)>,
}

/// Sorts the runs into finished and not, checking that every finished run has the config
/// the grid asks for, and noting those whose task signature differs from this build's.
pub fn state<'a>(plans: &'a [RunPlan], out_dir: &Path) -> Result<GridState<'a>, LabError> {
    let mut state =
        GridState { finished: Vec::new(), to_run: Vec::new(), to_evaluate: Vec::new(), other_dynamics: Vec::new() };
    let mut signatures = HashMap::new();
    for plan in plans {
        let dir = out_dir.join(&plan.name);
        if !dir.join(DONE_MARKER).exists() {
            state.to_run.push(plan);
            continue;
        }
        let config = RunConfig::load(Some(&dir.join("config.toml")), &[])?;
        let differences = differing_keys(&config, &plan.config);
        if !differences.is_empty() {
            return Err(LabError::RunDir {
                dir,
                message: format!(
                    "is a finished run whose config differs from the grid's in {}; delete it to run it again, \
                     or give the grid another output directory",
                    differences.join(", ")
                ),
            });
        }
        if let Some(difference) = dynamics_difference(&dir, &plan.config, &mut signatures)? {
            state.other_dynamics.push((plan, difference));
        }
        if plan.eval.is_some() && !dir.join(STORED_EVALUATIONS).exists() {
            state.to_evaluate.push(plan);
        }
        state.finished.push(plan);
    }
    Ok(state)
}

/// Where the task signature the run in `dir` recorded parts from the one its task has
/// now, if it does. Runs made before runs recorded one have nothing to compare.
/// `signatures` keeps each task's, computed once.
fn dynamics_difference(
    dir: &Path,
    config: &RunConfig,
    signatures: &mut HashMap<String, Vec<f64>>,
) -> Result<Option<String>, LabError> {
    let problem = |message: String| LabError::RunDir { dir: dir.to_path_buf(), message };
    let path = dir.join("config.json");
    let text = std::fs::read_to_string(&path).map_err(|reason| LabError::Read { path: path.clone(), reason })?;
    let recorded: serde_json::Value = serde_json::from_str(&text).map_err(|e| problem(format!("config.json: {e}")))?;
    let Some(recorded) = recorded.get("task_signature") else { return Ok(None) };
    let recorded: Vec<f64> =
        serde_json::from_value(recorded.clone()).map_err(|e| problem(format!("config.json: task_signature: {e}")))?;
    let current = match signatures.entry(config.task.to_string()) {
        Entry::Occupied(known) => known.into_mut(),
        Entry::Vacant(slot) => {
            let signature = recall_env::dynamics_signature(&config.task)
                .map_err(|e| problem(format!("cannot compute the dynamics signature of {}: {e}", slot.key())))?;
            slot.insert(signature)
        }
    };
    Ok(recall_env::signature_difference(&recorded, current))
}

/// Evaluates a trained run as the grid's `[eval]` asks and stores the evaluations in its
/// directory; nothing when the grid asks for none.
pub fn evaluate(plan: &RunPlan, out_dir: &Path) -> Result<(), String> {
    let Some(eval) = &plan.eval else { return Ok(()) };
    eval.evaluate_and_store(&out_dir.join(&plan.name)).map_err(|e| e.to_string())
}

/// Runs `plans` with the `recall` executable `program`, `jobs` at a time, reporting each
/// start and end to `on_event`. A failed run does not stop the others.
pub fn run(
    plans: &[&RunPlan],
    out_dir: &Path,
    program: &Path,
    jobs: usize,
    mut on_event: impl FnMut(RunEvent<'_>),
) -> GridOutcome {
    let queue = Mutex::new(plans.iter().copied().collect::<VecDeque<_>>());
    let (events, received) = mpsc::channel();
    let mut outcome = GridOutcome::default();
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1).min(plans.len()) {
            let events = events.clone();
            let queue = &queue;
            scope.spawn(move || {
                loop {
                    // Taken in its own statement: the lock must not be held while the run goes.
                    let next = queue.lock().expect("no worker panics holding the queue").pop_front();
                    let Some(plan) = next else { break };
                    let _ = events.send(RunEvent::Started(plan));
                    let started = Instant::now();
                    let event = match run_one(plan, out_dir, program) {
                        Ok(()) => RunEvent::Finished { plan, seconds: started.elapsed().as_secs_f64() },
                        Err(reason) => RunEvent::Failed { plan, reason },
                    };
                    let _ = events.send(event);
                }
            });
        }
        drop(events);
        for event in received {
            match &event {
                RunEvent::Started(_) => {}
                RunEvent::Finished { .. } => outcome.finished += 1,
                RunEvent::Failed { plan, reason } => outcome.failed.push((plan.name.clone(), reason.clone())),
            }
            on_event(event);
        }
    });
    outcome
}

/// One run from an empty directory to its done marker.
fn run_one(plan: &RunPlan, out_dir: &Path, program: &Path) -> Result<(), String> {
    let dir = out_dir.join(&plan.name);
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(|e| format!("cannot clear {}: {e}", dir.display()))?;
    }
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let log_path = dir.join(LOG_FILE);
    let log = File::create(&log_path).map_err(|e| format!("cannot create {}: {e}", log_path.display()))?;
    let log_err = log.try_clone().map_err(|e| format!("cannot share {}: {e}", log_path.display()))?;
    let started = Instant::now();
    let status = Command::new(program)
        .args(plan.train_args(out_dir))
        .stdin(Stdio::null())
        // The log is a file: no colour codes in it.
        .env("NO_COLOR", "1")
        .stdout(log)
        .stderr(log_err)
        .status()
        .map_err(|e| format!("cannot start {}: {e}", program.display()))?;
    if !status.success() {
        return Err(format!("recall train {status}; see {}", log_path.display()));
    }
    evaluate(plan, out_dir)?;
    let marker = format!("finished in {:.1} s\n", started.elapsed().as_secs_f64());
    write_file(&dir.join(DONE_MARKER), marker).map_err(|e| e.to_string())
}

/// The config keys whose values differ between two configs.
fn differing_keys(a: &RunConfig, b: &RunConfig) -> Vec<String> {
    let leaves = |c: &RunConfig| flatten(&toml::Table::try_from(c).expect("a RunConfig serializes to a table"));
    let (a, b) = (leaves(a), leaves(b));
    let changed = a.iter().filter(|leaf| !b.contains(leaf)).chain(b.iter().filter(|leaf| !a.contains(leaf)));
    let keys: BTreeSet<&String> = changed.map(|(key, _)| key).collect();
    keys.into_iter().map(|key| format!("`{key}`")).collect()
}

/// The output directory of a grid file when none is given: `runs/<file stem>`.
pub fn default_out_dir(grid_file: &Path) -> PathBuf {
    let stem = grid_file.file_stem().map_or("grid".into(), |s| s.to_string_lossy());
    Path::new("runs").join(stem.as_ref())
}
