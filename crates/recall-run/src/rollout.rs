//! An episode in progress: the environment, the current observation, the history window
//! the policy sees, and the episode's return and length. The sequential trainer and the
//! actor and evaluator roles step through episodes with this one type, so acting sees
//! `h_t^l` exactly as the learner samples it (zero history, length 0, at `t = 0`).
//!
//! A step is three parts, which [`EpisodeRunner::step`] runs in turn: choosing the action
//! ([`EpisodeRunner::choose`], or a row of a batch of episodes acted on at once, see
//! [`PolicyRows`]), stepping the environment, and [`EpisodeRunner::record`]ing the outcome.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use recall_algo::{AlgoError, Policy};
use recall_env::{Env, EnvError, Step, TaskSpec};
use recall_nn::ObservationRows;
use recall_replay::History;

/// One step as it is stored: `(o_t, a_t, r_t, o_{t+1}, terminated, truncated)` plus the
/// episode it belongs to.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub episode: u64,
    pub obs: Vec<f32>,
    pub act: Vec<f32>,
    pub reward: f64,
    pub next_obs: Vec<f32>,
    pub terminated: bool,
    pub truncated: bool,
}

/// How the next action is chosen.
pub enum Acting<'a> {
    /// Uniform in the action bounds (the start steps).
    Uniform(&'a mut ChaCha8Rng),
    /// The policy with exploration noise (TD3 family) or sampling (SAC).
    Explore(&'a Policy, &'a mut ChaCha8Rng),
    /// The deterministic policy, as in test episodes.
    Deterministic(&'a Policy),
}

#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Algo(#[from] AlgoError),
}

pub struct EpisodeRunner<E: Env + ?Sized = dyn Env> {
    env: Box<E>,
    spec: TaskSpec,
    /// Episodes are truncated at this many steps (the task's limit or the config's, the smaller).
    max_steps: usize,
    history: History,
    /// `o_t`, and the history row the policy reads (`[L, O]`, `[L, A]`).
    obs: Vec<f32>,
    hist_obs: Vec<f32>,
    hist_act: Vec<f32>,
    /// The episode's key in the replay store, its return and length so far.
    pub episode: u64,
    pub episode_return: f64,
    pub episode_len: usize,
    /// The distance travelled so far, for tasks that travel (see [`recall_env::Step`]).
    pub episode_distance: Option<f32>,
}

/// How a test episode went.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestEpisode {
    pub ret: f64,
    pub len: usize,
    /// The distance travelled, for tasks that travel.
    pub distance: Option<f32>,
}

/// The policy inputs of several episodes, one row each, for one batched forward pass
/// ([`Policy::act_batch`]).
#[derive(Debug, Default)]
pub struct PolicyRows {
    obs: Vec<f32>,
    hist_obs: Vec<f32>,
    hist_act: Vec<f32>,
    hist_len: Vec<u32>,
}

impl PolicyRows {
    pub fn clear(&mut self) {
        self.obs.clear();
        self.hist_obs.clear();
        self.hist_act.clear();
        self.hist_len.clear();
    }

    pub fn len(&self) -> usize {
        self.hist_len.len()
    }

    pub fn is_empty(&self) -> bool {
        self.hist_len.is_empty()
    }

    pub fn rows(&self) -> ObservationRows<'_> {
        ObservationRows { obs: &self.obs, hist_obs: &self.hist_obs, hist_act: &self.hist_act, hist_len: &self.hist_len }
    }
}

impl<E: Env + ?Sized> EpisodeRunner<E> {
    pub fn new(env: Box<E>, history_length: usize, max_steps: usize) -> Self {
        let spec = env.spec().clone();
        let window = history_length.max(1);
        Self {
            max_steps: max_steps.min(spec.max_episode_steps),
            history: History::new(history_length, spec.obs_dim, spec.act_dim),
            obs: vec![0.0; spec.obs_dim],
            hist_obs: vec![0.0; window * spec.obs_dim],
            hist_act: vec![0.0; window * spec.act_dim],
            env,
            spec,
            episode: 0,
            episode_return: 0.0,
            episode_len: 0,
            episode_distance: None,
        }
    }

    pub fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    pub fn env_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// Starts episode `episode` from reset seed `seed`.
    pub fn reset(&mut self, episode: u64, seed: u64) -> Result<(), EnvError> {
        self.env.reset(seed, &mut self.obs)?;
        self.history.clear();
        self.episode = episode;
        self.episode_return = 0.0;
        self.episode_len = 0;
        self.episode_distance = None;
        Ok(())
    }

    /// Chooses an action, steps the environment and returns the transition. After a
    /// step whose record is `terminated` or `truncated` the caller must `reset`.
    pub fn step(&mut self, acting: Acting<'_>) -> Result<StepRecord, RolloutError> {
        let act = self.choose(acting)?;
        let mut next_obs = vec![0.0; self.spec.obs_dim];
        let outcome = self.env.step(&act, &mut next_obs)?;
        Ok(self.record(act, outcome, next_obs))
    }

    /// The next action, as `acting` chooses it.
    pub fn choose(&mut self, acting: Acting<'_>) -> Result<Vec<f32>, AlgoError> {
        match acting {
            Acting::Uniform(rng) => {
                let b = &self.spec.action_bounds;
                Ok((0..self.spec.act_dim).map(|i| rng.random_range(b.low[i]..=b.high[i])).collect())
            }
            Acting::Explore(policy, rng) => self.policy_action(policy, Some(rng)),
            Acting::Deterministic(policy) => self.policy_action(policy, None),
        }
    }

    /// Appends the row the policy reads for the next action to `rows`.
    pub fn write_policy_row(&mut self, rows: &mut PolicyRows) {
        let len = self.history.write_into(&mut self.hist_obs, &mut self.hist_act).expect("sized for this task");
        rows.obs.extend_from_slice(&self.obs);
        rows.hist_obs.extend_from_slice(&self.hist_obs);
        rows.hist_act.extend_from_slice(&self.hist_act);
        rows.hist_len.push(len);
    }

    /// Takes in the environment's `outcome` of `act` (with `o_{t+1}` in `next_obs`) and
    /// returns the transition.
    pub fn record(&mut self, act: Vec<f32>, outcome: Step, next_obs: Vec<f32>) -> StepRecord {
        self.episode_len += 1;
        self.episode_return += outcome.reward;
        self.episode_distance = outcome.distance;
        // A time limit is a truncation, never a terminal: the learner still bootstraps.
        let truncated = !outcome.terminated && (outcome.truncated || self.episode_len >= self.max_steps);
        self.history.push(&self.obs, &act).expect("the history was sized for this task");
        StepRecord {
            episode: self.episode,
            obs: std::mem::replace(&mut self.obs, next_obs.clone()),
            act,
            reward: outcome.reward,
            next_obs,
            terminated: outcome.terminated,
            truncated,
        }
    }

    fn policy_action(&mut self, policy: &Policy, rng: Option<&mut ChaCha8Rng>) -> Result<Vec<f32>, AlgoError> {
        let len = self.history.write_into(&mut self.hist_obs, &mut self.hist_act).expect("sized for this task");
        policy.act(&self.obs, &self.hist_obs, &self.hist_act, len, rng)
    }

    /// Runs one deterministic episode from `seed`.
    pub fn test_episode(&mut self, policy: &Policy, seed: u64) -> Result<TestEpisode, RolloutError> {
        self.reset(u64::MAX, seed)?;
        loop {
            let record = self.step(Acting::Deterministic(policy))?;
            if record.terminated || record.truncated {
                return Ok(TestEpisode {
                    ret: self.episode_return,
                    len: self.episode_len,
                    distance: self.episode_distance,
                });
            }
        }
    }
}
