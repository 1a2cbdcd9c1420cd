//! The TD3 family: LSTM-TD3 and its ablations, TD3, DDPG and TD3-OW are configurations of the
//! one update in [`Td3::update`] (Fujimoto et al. 2018; the paper's algorithm 1).
//!
//! | switch | on | off |
//! | --- | --- | --- |
//! | `double_critic` | two critics, target `min_j Q_j^-` (clipped double Q) | one critic (Full−DC, DDPG) |
//! | `target_smoothing` | `a~ = mu^-(o', h') + clip(N(0, σ), -c, c)` | `a~ = mu^-(o', h')` (Full−TPS, DDPG) |
//! | `policy_delay` | actor and targets step every `d`-th update | `d = 1`: every update (DDPG) |
//!
//! The networks (recurrent, MLP, or MLP on an observation window) come from the
//! [`NetSpec`]; the update does not depend on them. The critics have a spec of their own
//! only where `algo.critic_past_actions` takes the past actions out of their history (or
//! puts them in): the batch is then uploaded once for the actor and once for the critics.
//!
//! With `train.threads` ≥ 2 the two critics (their targets, then their losses and gradients)
//! run side by side on threads of their own. The numbers do not change: each critic's
//! gradients are its own loss's, backpropagated apart either way.

use std::time::{Duration, Instant};

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor};
use candle_nn::VarBuilder;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use recall_config::AlgoConfig;
use recall_nn::{ActionScale, Actor, Checkpoint, Critic, NetSpec, Observation, Valued};
use recall_replay::Batch;

use crate::networks::{Stream, Target, Trained, matrix, min_in_place, observations};
use crate::optim::{Adam, PhaseTimes, Step, backward_and_step, beside, polyak, side_by_side};
use crate::{AlgoError, UpdateReport};

/// The hyperparameters of the update.
#[derive(Debug, Clone)]
struct Settings {
    gamma: f32,
    tau: f64,
    policy_delay: u64,
    target_smoothing: bool,
    target_noise: f32,
    noise_clip: f32,
}

/// A TD3-family learner: actor, one or two critics, their targets and optimisers.
pub(crate) struct Td3 {
    spec: NetSpec,
    /// The critics' spec, where it differs from the actor's.
    critic_spec: Option<NetSpec>,
    settings: Settings,
    scale: ActionScale,
    actor: Trained<Actor>,
    actor_targ: Target<Actor>,
    /// `Q_1` and, with `double_critic`, `Q_2`, each with its target.
    critics: Vec<(Trained<Critic>, Target<Critic>)>,
    actor_opt: Adam,
    critic_opt: Adam,
    /// Critic updates applied; the actor steps when it is a multiple of `policy_delay`.
    updates: u64,
    /// Threads the critics may use side by side (`train.threads`).
    threads: usize,
}

const CRITICS: [(&str, Stream); 2] = [("critic1", Stream::Critic1), ("critic2", Stream::Critic2)];

impl Td3 {
    pub(crate) fn new(
        algo: &AlgoConfig,
        spec: NetSpec,
        scale: ActionScale,
        seed: u64,
        threads: usize,
    ) -> Result<Self, AlgoError> {
        let critic_spec = Some(spec.for_critics(algo.critics_see_past_actions())).filter(|critics| *critics != spec);
        let build_actor = |vb: VarBuilder| Actor::new(&spec, scale.clone(), vb);
        let build_critic = |vb: VarBuilder| Critic::new(critic_spec.as_ref().unwrap_or(&spec), vb);
        let actor = Trained::new(seed, Stream::Actor, "actor", build_actor)?;
        let actor_targ = actor.target("actor", build_actor)?;
        let count = if algo.double_critic { 2 } else { 1 };
        let critics = CRITICS[..count]
            .iter()
            .map(|&(name, stream)| {
                let critic = Trained::new(seed, stream, name, build_critic)?;
                let target = critic.target(name, build_critic)?;
                Ok((critic, target))
            })
            .collect::<Result<Vec<_>, AlgoError>>()?;
        let actor_opt = Adam::new(&[&actor.params], algo.actor_lr);
        let critic_params: Vec<_> = critics.iter().map(|(c, _)| &c.params).collect();
        let critic_opt = Adam::new(&critic_params, algo.critic_lr);
        let settings = Settings {
            gamma: algo.gamma as f32,
            tau: algo.tau,
            policy_delay: algo.policy_delay as u64,
            target_smoothing: algo.target_smoothing,
            target_noise: algo.target_noise as f32,
            noise_clip: algo.noise_clip as f32,
        };
        Ok(Self {
            spec,
            critic_spec,
            settings,
            scale,
            actor,
            actor_targ,
            critics,
            actor_opt,
            critic_opt,
            updates: 0,
            threads,
        })
    }

    pub(crate) fn updates(&self) -> u64 {
        self.updates
    }

    /// The trained actor's parameters.
    pub(crate) fn actor_params(&self) -> &recall_nn::Params {
        &self.actor.params
    }

    /// The actor's frozen view, for acting.
    pub(crate) fn acting_actor(&self) -> Actor {
        self.actor.frozen.clone()
    }

    /// One critic update, and every `policy_delay`-th call an actor update and polyak steps.
    pub(crate) fn update(
        &mut self,
        batch: &Batch,
        rng: &mut ChaCha8Rng,
        phases: &mut PhaseTimes,
    ) -> Result<UpdateReport, AlgoError> {
        let s = &self.settings;
        let (b, act_dim) = (batch.batch_size, self.spec.act_dim);
        // h and h' come from the batch; h' of an episode's first transition is (o_0, a_0) with
        // length 1, as the paper's equation says (the reference code gives zeros there).
        let inputs = self.inputs(batch)?;
        let ((o, _), (critic_o, _)) = (inputs.actor(), inputs.critics());
        let a = matrix(&batch.act, b, act_dim)?;

        // y = r + γ (1 - terminated) min_j Q_j^-(o', a~, h'). When this update will step the
        // actor, the actor's forward pass mu(o, h) runs beside it (its parameters do not change
        // before the actor step).
        let actor_due = (self.updates + 1).is_multiple_of(s.policy_delay);
        let (y, acted) = beside(
            self.threads,
            || self.target(batch, &inputs, rng),
            || actor_due.then(|| self.actor.net.forward(o)).transpose(),
        );
        let (y, acted) = (Tensor::from_vec(y?, b, &Device::Cpu)?, acted?);

        // Critic loss: sum over critics of mean (Q_j(o, a, h) - y)², each critic's part
        // backpropagated on its own (its gradients depend on its part alone).
        let losses = side_by_side(self.threads, &self.critics, |(critic, _)| CriticLoss::of(critic, critic_o, &a, &y));
        let losses = losses.into_iter().collect::<Result<Vec<_>, _>>()?;
        let mut report = UpdateReport { loss_q: losses.iter().map(|part| part.mse).sum(), ..UpdateReport::default() };
        let valued: Vec<Valued> = losses.iter().map(|part| part.valued.clone()).collect();
        report.record_critics(&valued)?;
        phases.backward += CriticLoss::backward_time(&losses, self.threads);
        let grads: Vec<&GradStore> = losses.iter().map(|part| &part.grads).collect();
        if !report.loss_q.is_finite() || phases.optimiser(|| self.critic_opt.step(&grads))? == Step::NonFinite {
            report.skipped_non_finite = true;
            return Ok(report);
        }
        self.updates += 1;
        let Some(acted) = acted else {
            return Ok(report);
        };

        // Actor loss: -mean Q_1(o, mu(o, h), h). Only the actor's parameters step here, so the
        // critic runs through its frozen view and records no gradient for its own parameters.
        let q_pi = self.critics[0].0.frozen.forward(critic_o, &acted.action)?.q;
        let loss_pi = q_pi.mean_all()?.neg()?;
        let loss_pi_value: f32 = loss_pi.to_scalar()?;
        report.loss_pi = Some(loss_pi_value);
        report.record_actor(acted.memory.as_ref())?;
        report.act_saturation = Some(self.actor.net.saturation(&acted.action)?);
        if !loss_pi_value.is_finite() || backward_and_step(&mut self.actor_opt, &loss_pi, phases)? == Step::NonFinite {
            report.skipped_non_finite = true;
            return Ok(report);
        }

        // Polyak: targ ← τ net + (1 - τ) targ, for the actor and every critic.
        phases.optimiser(|| {
            polyak(&self.actor_targ.params, &self.actor.params, s.tau)?;
            for (critic, target) in &self.critics {
                polyak(&target.params, &critic.params, s.tau)?;
            }
            Ok::<_, AlgoError>(())
        })?;
        Ok(report)
    }

    /// The TD target `y = r + γ (1 - terminated) min_j Q_j^-(o', a~, h')` with the target
    /// action `a~ = clamp(mu^-(o', h') + clip(N(0, σ), -c, c))` (noise only with
    /// `target_smoothing`; the minimum over one critic without `double_critic`).
    fn target(&self, batch: &Batch, inputs: &Inputs, rng: &mut ChaCha8Rng) -> Result<Vec<f32>, AlgoError> {
        let s = &self.settings;
        let ((_, o2), (_, critic_o2)) = (inputs.actor(), inputs.critics());
        let mut a2 = self.actor_targ.net.forward(o2)?.action;
        if s.target_smoothing {
            let normal = Normal::new(0.0, s.target_noise).map_err(|e| AlgoError::Config(e.to_string()))?;
            let eps: Vec<f32> =
                (0..a2.elem_count()).map(|_| normal.sample(rng).clamp(-s.noise_clip, s.noise_clip)).collect();
            a2 = (&a2 + Tensor::from_vec(eps, a2.shape(), a2.device())?)?;
        }
        let a2 = self.scale.clamp(&a2)?;
        let targets = side_by_side(self.threads, &self.critics, |(_, target)| {
            Ok::<_, AlgoError>(target.net.forward(critic_o2, &a2)?.q.to_vec1::<f32>()?)
        });
        let mut q_next = vec![f32::INFINITY; batch.batch_size];
        for q in targets {
            min_in_place(&mut q_next, &q?);
        }
        Ok(td_target(&batch.rew, &batch.terminated, &q_next, s.gamma))
    }

    pub(crate) fn save(&self, checkpoint: &mut Checkpoint) -> Result<(), AlgoError> {
        checkpoint.put_params("", &self.actor.params)?;
        checkpoint.put_params("target.", &self.actor_targ.params)?;
        for (critic, target) in &self.critics {
            checkpoint.put_params("", &critic.params)?;
            checkpoint.put_params("target.", &target.params)?;
        }
        self.actor_opt.save(checkpoint, "optim.actor.")?;
        self.critic_opt.save(checkpoint, "optim.critic.")?;
        checkpoint.put_meta("updates", self.updates);
        Ok(())
    }

    pub(crate) fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), AlgoError> {
        checkpoint.restore_params("", &self.actor.params)?;
        checkpoint.restore_params("target.", &self.actor_targ.params)?;
        for (critic, target) in &self.critics {
            checkpoint.restore_params("", &critic.params)?;
            checkpoint.restore_params("target.", &target.params)?;
        }
        self.actor_opt.restore(checkpoint, "optim.actor.")?;
        self.critic_opt.restore(checkpoint, "optim.critic.")?;
        self.updates = checkpoint.meta_parsed("updates")?;
        Ok(())
    }

    /// The batch uploaded for the actor and, where their spec differs, for the critics.
    fn inputs(&self, batch: &Batch) -> Result<Inputs, AlgoError> {
        let critics = self.critic_spec.as_ref().map(|spec| observations(spec, batch)).transpose()?;
        Ok(Inputs { actor: observations(&self.spec, batch)?, critics })
    }

    /// [`Td3::target`] with the batch uploaded first, for tests.
    #[cfg(test)]
    pub(crate) fn target_of_batch(&self, batch: &Batch, rng: &mut ChaCha8Rng) -> Result<Vec<f32>, AlgoError> {
        self.target(batch, &self.inputs(batch)?, rng)
    }

    /// Every parameter of the trained and target networks, for tests.
    #[cfg(test)]
    pub(crate) fn all_params(&self) -> Vec<&recall_nn::Params> {
        let mut all = vec![&self.actor.params, &self.actor_targ.params];
        for (critic, target) in &self.critics {
            all.extend([&critic.params, &target.params]);
        }
        all
    }
}

/// A batch's `(o, h)` and `(o', h')`, uploaded for the actor and, where the critics' spec
/// differs, for the critics.
struct Inputs {
    actor: (Observation, Observation),
    critics: Option<(Observation, Observation)>,
}

impl Inputs {
    fn actor(&self) -> (&Observation, &Observation) {
        (&self.actor.0, &self.actor.1)
    }

    fn critics(&self) -> (&Observation, &Observation) {
        self.critics.as_ref().map_or(self.actor(), |(o, o2)| (o, o2))
    }
}

/// One critic's part of the critic loss, with its gradients.
struct CriticLoss {
    valued: Valued,
    /// `mean (Q_j(o, a, h) - y)²`.
    mse: f32,
    grads: GradStore,
    backward: Duration,
}

impl CriticLoss {
    fn of(critic: &Trained<Critic>, o: &Observation, a: &Tensor, y: &Tensor) -> Result<Self, AlgoError> {
        let valued = critic.net.forward(o, a)?;
        let mse = (&valued.q - y)?.sqr()?.mean_all()?;
        let clock = Instant::now();
        let grads = mse.backward()?;
        let backward = clock.elapsed();
        Ok(Self { valued, mse: mse.to_scalar()?, grads, backward })
    }

    /// The wall time of the critics' backward passes: their sum on one thread, the longest
    /// side by side.
    fn backward_time(parts: &[Self], threads: usize) -> Duration {
        let times = parts.iter().map(|part| part.backward);
        if threads > 1 { times.max().unwrap_or_default() } else { times.sum() }
    }
}

/// `y = r + γ (1 - terminated) q'`. Only a true terminal stops the bootstrap; an episode cut
/// by a time limit (truncated) bootstraps, since `terminated` is 0.0 there.
pub(crate) fn td_target(rew: &[f32], terminated: &[f32], q_next: &[f32], gamma: f32) -> Vec<f32> {
    rew.iter().zip(terminated).zip(q_next).map(|((r, d), q)| r + gamma * (1.0 - d) * q).collect()
}

#[cfg(test)]
mod tests {
    use super::td_target;

    /// r = [1, 2], terminated = [0, 1], γ = 0.5: y = [1 + 0.5 · q'_0, 2].
    #[test]
    fn the_td_target_bootstraps_only_without_a_terminal() {
        assert_eq!(td_target(&[1.0, 2.0], &[0.0, 1.0], &[8.0, 7.0], 0.5), vec![5.0, 2.0]);
        assert_eq!(td_target(&[-1.0], &[0.0], &[0.0], 0.99), vec![-1.0]);
    }
}
