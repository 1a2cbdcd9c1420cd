//! `recall env list`, `recall env rollout`, `recall env stdio` and `recall env signature`:
//! look at tasks, check one against another simulator step by step, lend one to a program
//! in another language, and print the dynamics signature a run records.

use std::io::{BufRead, Write};
use std::path::Path;

use anyhow::{Context, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recall_env::{Step, TaskId, TaskSpec, build, dynamics_signature, known_tasks};
use serde::Deserialize;
use serde_json::json;

pub fn list(as_json: bool) -> anyhow::Result<()> {
    let mut out = std::io::stdout().lock();
    if !as_json {
        writeln!(
            out,
            "{:<26} {:>4} {:>4}  {:<22} {:<12} {:>9}  about",
            "task", "obs", "act", "action bounds", "velocities", "max steps"
        )?;
    }
    for entry in known_tasks() {
        let env = build(&entry.name.parse()?);
        let spec = env.spec();
        if as_json {
            writeln!(out, "{}", spec_json(spec))?;
        } else {
            let bounds = format!("[{}, {}]", fmt_list(&spec.action_bounds.low), fmt_list(&spec.action_bounds.high));
            let velocities = format!("{:?}", spec.velocity_entries);
            writeln!(
                out,
                "{:<26} {:>4} {:>4}  {:<22} {:<12} {:>9}  {}",
                spec.name, spec.obs_dim, spec.act_dim, bounds, velocities, spec.max_episode_steps, entry.summary
            )?;
        }
    }
    Ok(())
}

fn fmt_list(values: &[f32]) -> String {
    let items: Vec<String> = values.iter().map(|v| v.to_string()).collect();
    format!("[{}]", items.join(", "))
}

fn spec_json(spec: &TaskSpec) -> serde_json::Value {
    json!({
        "name": spec.name,
        "obs_dim": spec.obs_dim,
        "act_dim": spec.act_dim,
        "action_low": spec.action_bounds.low,
        "action_high": spec.action_bounds.high,
        "velocity_entries": spec.velocity_entries,
        "max_episode_steps": spec.max_episode_steps,
    })
}

/// Where the actions of a rollout come from.
enum ActionSource {
    Random(Box<ChaCha8Rng>),
    File { lines: std::io::Lines<std::io::BufReader<std::fs::File>>, path: String, line: usize },
}

impl ActionSource {
    /// The next action, or `None` when the file has no more lines.
    fn next(&mut self, spec: &TaskSpec) -> anyhow::Result<Option<Vec<f32>>> {
        match self {
            Self::Random(rng) => {
                let bounds = &spec.action_bounds;
                Ok(Some((0..spec.act_dim).map(|i| rng.random_range(bounds.low[i]..=bounds.high[i])).collect()))
            }
            Self::File { lines, path, line } => loop {
                let Some(text) = lines.next() else { return Ok(None) };
                *line += 1;
                let text = text.with_context(|| format!("reading {path}"))?;
                if text.trim().is_empty() {
                    continue;
                }
                let action: Vec<f32> = serde_json::from_str(&text)
                    .with_context(|| format!("{path}:{line}: an action must be a JSON array of numbers"))?;
                if action.len() != spec.act_dim {
                    bail!(
                        "{path}:{line}: the action has {} entries, {} takes {}",
                        action.len(),
                        spec.name,
                        spec.act_dim
                    );
                }
                return Ok(Some(action));
            },
        }
    }
}

pub fn rollout(task: &str, seed: u64, actions: Option<&Path>, max_steps: Option<usize>) -> anyhow::Result<()> {
    let id: TaskId = task.parse()?;
    let mut env = build(&id);
    let spec = env.spec().clone();
    let mut source = match actions {
        Some(path) => {
            let file =
                std::fs::File::open(path).with_context(|| format!("cannot open actions file {}", path.display()))?;
            ActionSource::File {
                lines: std::io::BufReader::new(file).lines(),
                path: path.display().to_string(),
                line: 0,
            }
        }
        // The action stream is separate from the task's own seed so both stay reproducible.
        None => ActionSource::Random(Box::new(ChaCha8Rng::seed_from_u64(seed ^ 0xAC71_0000))),
    };
    let mut out = std::io::stdout().lock();
    let mut obs = vec![0.0f32; spec.obs_dim];
    env.reset(seed, &mut obs)?;
    writeln!(out, "{}", json!({ "step": 0, "observation": obs }))?;
    let limit = max_steps.unwrap_or(usize::MAX);
    for step in 1..=limit {
        let Some(action) = source.next(&spec)? else { break };
        let outcome = env.step(&action, &mut obs).with_context(|| format!("step {step}"))?;
        let mut line = step_json(&obs, &outcome);
        line["step"] = json!(step);
        line["action"] = json!(action);
        writeln!(out, "{line}")?;
        if outcome.done() {
            break;
        }
    }
    Ok(())
}

/// What a step gives: the observation after it, the reward, how the episode stands, and
/// the distance for tasks that travel.
fn step_json(obs: &[f32], step: &Step) -> serde_json::Value {
    let mut line = json!({
        "observation": obs,
        "reward": step.reward,
        "terminated": step.terminated,
        "truncated": step.truncated,
    });
    if let Some(distance) = step.distance {
        line["distance"] = json!(distance);
    }
    line
}

/// A request to `recall env stdio`.
#[derive(Deserialize)]
#[serde(rename_all = "snake_case")]
enum StdioRequest {
    Reset(u64),
    Step(Vec<f32>),
}

/// Answers reset and step requests on standard input until it closes. A request that
/// cannot be served (malformed, an action of the wrong size or not finite, a step after
/// the episode ended) is answered with an error and changes nothing. A simulator that
/// fails (a non-finite state) is answered with an error too, and ends the episode.
pub fn stdio(task: &str) -> anyhow::Result<()> {
    let id: TaskId = task.parse()?;
    let mut env = build(&id);
    let spec = env.spec().clone();
    let mut out = std::io::stdout().lock();
    writeln!(out, "{}", json!({ "spec": spec_json(&spec) }))?;
    out.flush()?;
    let mut obs = vec![0.0f32; spec.obs_dim];
    for (index, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line.context("reading standard input")?;
        if line.trim().is_empty() {
            continue;
        }
        let reply = match serde_json::from_str::<StdioRequest>(&line) {
            Err(error) => {
                json!({ "error": format!("line {}: expected {{\"reset\": SEED}} or {{\"step\": [ACTION...]}}: {error}", index + 1) })
            }
            Ok(StdioRequest::Reset(seed)) => match env.reset(seed, &mut obs) {
                Ok(()) => json!({ "observation": obs }),
                Err(error) => json!({ "error": format!("line {}: {error}", index + 1) }),
            },
            Ok(StdioRequest::Step(action)) => match env.step(&action, &mut obs) {
                Ok(step) => step_json(&obs, &step),
                Err(error) => json!({ "error": format!("line {}: {error}", index + 1) }),
            },
        };
        writeln!(out, "{reply}")?;
        out.flush()?;
    }
    Ok(())
}

/// Prints the task's dynamics signature under the key a run's `config.json` holds it.
pub fn signature(task: &str) -> anyhow::Result<()> {
    let id: TaskId = task.parse()?;
    let signature = dynamics_signature(&id).with_context(|| format!("the signature rollout of {id}"))?;
    println!("{}", json!({ "task": id.to_string(), "task_signature": signature }));
    Ok(())
}
