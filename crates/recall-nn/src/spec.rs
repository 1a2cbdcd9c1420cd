//! What a network is built from: the observation and action sizes and the architecture.
//! One [`NetSpec`] describes the actor and the critics alike; each adds its own output. The
//! one difference allowed between them is the past actions in an LSTM-TD3 critic's history
//! ([`NetSpec::for_critics`]). `recall-algo` makes a spec from the run configuration.

/// Sizes and architecture shared by an algorithm's actor and critics.
#[derive(Debug, Clone, PartialEq)]
pub struct NetSpec {
    /// `O`: floats per observation.
    pub obs_dim: usize,
    /// `A`: floats per action.
    pub act_dim: usize,
    pub body: Body,
}

/// The architecture family.
#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    /// An MLP on `o` (TD3, DDPG, SAC); the critic's input is `o ++ a`.
    Mlp { hidden: Vec<usize> },
    /// TD3-OW: an MLP on `o` followed by the last `history_length` observations (and their
    /// actions when `past_actions`, TD3-OW-AddPastAct).
    Window { hidden: Vec<usize>, history_length: usize, past_actions: bool },
    /// LSTM-TD3: `PI(ME(h) ++ CFE(o))` for the actor, `PI(ME(h) ++ CFE(o, a))` for a critic.
    Recurrent(RecurrentSpec),
}

/// The recurrent cell of memory extraction.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemoryCell {
    Lstm,
    Gru,
}

/// The recurrent actor-critic of LSTM-TD3 and its ablations.
#[derive(Debug, Clone, PartialEq)]
pub struct RecurrentSpec {
    /// Each history step holds `o ++ a` (true) or `o` only (false, Full−PA).
    pub past_actions: bool,
    /// The current-feature branch CFE; without it (Full−CFE) PI reads `ME(h) ++ o (++ a)`.
    pub current_feature: bool,
    /// ME: widths of the Linear+ReLU layers before the cell.
    pub memory_pre: Vec<usize>,
    pub cell: MemoryCell,
    /// ME: hidden size of the cell, the width of the extracted memory.
    pub memory_size: usize,
    /// CFE: widths of its Linear+ReLU layers.
    pub current: Vec<usize>,
    /// PI: widths of its Linear+ReLU layers before the output.
    pub integrate: Vec<usize>,
}

impl NetSpec {
    /// The critics' spec: this one, with past actions in a recurrent critic's history or not.
    pub fn for_critics(&self, past_actions: bool) -> Self {
        let mut critics = self.clone();
        if let Body::Recurrent(r) = &mut critics.body {
            r.past_actions = past_actions;
        }
        critics
    }

    /// Floats per history step as the networks read it: `O + A`, or `O` without past actions.
    pub fn step_dim(&self, past_actions: bool) -> usize {
        self.obs_dim + if past_actions { self.act_dim } else { 0 }
    }

    /// Width of the current-step input `o` (TD3-OW: `o` and its flattened window).
    pub fn current_dim(&self) -> usize {
        match &self.body {
            Body::Window { history_length, past_actions, .. } => {
                self.obs_dim + history_length * self.step_dim(*past_actions)
            }
            Body::Mlp { .. } | Body::Recurrent(_) => self.obs_dim,
        }
    }
}
