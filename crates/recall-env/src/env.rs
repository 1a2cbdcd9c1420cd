//! The environment interface, in the spirit of Gymnasium: `reset(seed)` writes the
//! first observation, `step(action)` writes the next one and says whether the episode
//! ended in a true terminal (`terminated`, no bootstrap) or at the time limit
//! (`truncated`, bootstrap). Observations are written into caller-owned buffers so
//! stepping allocates nothing.

use serde::Serialize;

/// What a task publishes about itself: sizes, bounds, velocity entries, time limit.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TaskSpec {
    /// Name as the registry knows it, sensor model included (`Pendulum/POMDP-RV`).
    pub name: String,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub action_bounds: ActionBounds,
    /// Observation entries that are velocities; POMDP-RV removes exactly these.
    pub velocity_entries: Vec<usize>,
    /// The time limit: the step with this index (1-based) is `truncated`.
    pub max_episode_steps: usize,
}

/// Per-dimension action bounds `[low, high]`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ActionBounds {
    pub low: Vec<f32>,
    pub high: Vec<f32>,
}

impl ActionBounds {
    /// The same symmetric bound `[-limit, limit]` on every dimension.
    pub fn symmetric(act_dim: usize, limit: f32) -> Self {
        Self { low: vec![-limit; act_dim], high: vec![limit; act_dim] }
    }

    /// Clamps `action` into the bounds, in place.
    pub fn clamp(&self, action: &mut [f32]) {
        for ((a, lo), hi) in action.iter_mut().zip(&self.low).zip(&self.high) {
            *a = a.clamp(*lo, *hi);
        }
    }
}

/// The outcome of one step; the observation went into the caller's buffer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub reward: f64,
    /// A true terminal state: the value of the next state is zero.
    pub terminated: bool,
    /// The time limit was reached: the next state still has a value.
    pub truncated: bool,
    /// For tasks that travel (the walkers): how far the robot has moved toward its target
    /// (along +x) since reset, in metres. `None` for tasks that stay in place.
    pub distance: Option<f32>,
}

impl Step {
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Why a step could not be taken. Nothing is changed by a rejected step.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EnvError {
    #[error("action has {got} entries, the task `{task}` takes {expected}")]
    ActionSize { task: String, expected: usize, got: usize },
    #[error("observation buffer has {got} entries, the task `{task}` writes {expected}")]
    ObservationSize { task: String, expected: usize, got: usize },
    #[error("action entry {index} is {value}, not a finite number")]
    NonFiniteAction { index: usize, value: f32 },
    #[error("the simulator of `{task}` produced a non-finite {what}; the episode cannot go on")]
    NonFiniteState { task: String, what: &'static str },
    #[error("step called on `{task}` before reset or after the episode ended")]
    NotRunning { task: String },
    #[error("the remote environment `{env}` did not answer within {waited_ms} ms")]
    Unanswered { env: String, waited_ms: u64 },
    #[error("the remote environment `{env}` refused the command: {reason}")]
    Refused { env: String, reason: String },
}

/// A task, possibly behind sensor models. Implementations are deterministic given the
/// reset seed and the actions.
pub trait Env: Send {
    fn spec(&self) -> &TaskSpec;

    /// Starts an episode whose randomness comes from `seed` alone, writing `o_0`.
    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError>;

    /// Applies `action` (clipped to the bounds by the task) and writes `o_{t+1}`.
    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError>;
}

/// Checks the buffer sizes of a call against a spec, with errors that name the task.
pub(crate) fn check_sizes(spec: &TaskSpec, action: Option<&[f32]>, obs: &[f32]) -> Result<(), EnvError> {
    if obs.len() != spec.obs_dim {
        return Err(EnvError::ObservationSize { task: spec.name.clone(), expected: spec.obs_dim, got: obs.len() });
    }
    if let Some(action) = action {
        if action.len() != spec.act_dim {
            return Err(EnvError::ActionSize { task: spec.name.clone(), expected: spec.act_dim, got: action.len() });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction { index, value });
        }
    }
    Ok(())
}
