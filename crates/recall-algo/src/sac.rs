//! Soft actor-critic as in Spinning Up (Haarnoja et al. 2018): two critics with targets, a
//! squashed Gaussian policy, an entropy coefficient `α` that is fixed (`sac_alpha`) or
//! learned toward the target entropy `-A` (`sac_auto_alpha`). The policy and the targets step
//! on every update; SAC has no target policy.

use candle_core::{Device, Tensor};
use candle_nn::{Init, VarBuilder};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use recall_config::AlgoConfig;
use recall_nn::{ActionScale, Checkpoint, Critic, GaussianActor, NetSpec, Params, SeededInit};
use recall_replay::Batch;

use crate::networks::{Stream, Target, Trained, matrix, min_in_place, observations, seeded};
use crate::optim::{Adam, PhaseTimes, Step, backward_and_step, polyak};
use crate::td3::td_target;
use crate::{AlgoError, UpdateReport};

/// The entropy coefficient.
enum Temperature {
    Fixed(f32),
    /// `log α` as a parameter, stepped by its own Adam on
    /// `loss_α = -mean(log α · (log π(ã|o) + target_entropy))`.
    Learned {
        log_alpha: Params,
        opt: Adam,
        target_entropy: f32,
    },
}

impl Temperature {
    fn alpha(&self) -> Result<f32, AlgoError> {
        Ok(match self {
            Temperature::Fixed(alpha) => *alpha,
            Temperature::Learned { log_alpha, .. } => log_alpha_var(log_alpha).as_tensor().exp()?.to_vec1::<f32>()?[0],
        })
    }
}

fn log_alpha_var(params: &Params) -> &candle_core::Var {
    params.iter().next().expect("the temperature has one parameter").1
}

/// A SAC learner.
pub(crate) struct Sac {
    spec: NetSpec,
    gamma: f32,
    tau: f64,
    actor: Trained<GaussianActor>,
    critics: Vec<(Trained<Critic>, Target<Critic>)>,
    actor_opt: Adam,
    critic_opt: Adam,
    temperature: Temperature,
    updates: u64,
}

impl Sac {
    pub(crate) fn new(algo: &AlgoConfig, spec: NetSpec, scale: ActionScale, seed: u64) -> Result<Self, AlgoError> {
        let build_critic = |vb: VarBuilder| Critic::new(&spec, vb);
        let actor = Trained::new(seed, Stream::Actor, "actor", |vb| GaussianActor::new(&spec, scale.clone(), vb))?;
        let critics = [("critic1", Stream::Critic1), ("critic2", Stream::Critic2)]
            .into_iter()
            .map(|(name, stream)| {
                let critic = Trained::new(seed, stream, name, build_critic)?;
                let target = critic.target(name, build_critic)?;
                Ok((critic, target))
            })
            .collect::<Result<Vec<_>, AlgoError>>()?;
        let actor_opt = Adam::new(&[&actor.params], algo.actor_lr);
        let critic_opt = Adam::new(&[&critics[0].0.params, &critics[1].0.params], algo.critic_lr);
        let temperature = if algo.sac_auto_alpha {
            let init = SeededInit::new(seeded(seed, Stream::Temperature));
            init.builder().get_with_hints(1, "sac.log_alpha", Init::Const(algo.sac_alpha.ln()))?;
            let log_alpha = init.into_params();
            // The temperature learns at the actor's rate, as in Spinning Up's successors.
            let opt = Adam::new(&[&log_alpha], algo.actor_lr);
            Temperature::Learned { log_alpha, opt, target_entropy: -(spec.act_dim as f32) }
        } else {
            Temperature::Fixed(algo.sac_alpha as f32)
        };
        Ok(Self {
            gamma: algo.gamma as f32,
            tau: algo.tau,
            spec,
            actor,
            critics,
            actor_opt,
            critic_opt,
            temperature,
            updates: 0,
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
    pub(crate) fn acting_actor(&self) -> GaussianActor {
        self.actor.frozen.clone()
    }

    /// One update of the critics, the policy, the temperature (when learned) and the targets.
    pub(crate) fn update(
        &mut self,
        batch: &Batch,
        rng: &mut ChaCha8Rng,
        phases: &mut PhaseTimes,
    ) -> Result<UpdateReport, AlgoError> {
        let (b, act_dim) = (batch.batch_size, self.spec.act_dim);
        let (o, o2) = observations(&self.spec, batch)?;
        let a = matrix(&batch.act, b, act_dim)?;
        let alpha = self.temperature.alpha()?;

        // y = r + γ (1 - terminated) (min_j Q_j^-(o', a') - α log π(a'|o')), a' ~ π(·|o').
        let next = self.actor.frozen.sample(&o2, &standard_normal(rng, b, act_dim)?)?;
        let mut q_next = vec![f32::INFINITY; b];
        for (_, target) in &self.critics {
            min_in_place(&mut q_next, &target.net.forward(&o2, &next.action)?.q.to_vec1::<f32>()?);
        }
        let soft: Vec<f32> =
            q_next.iter().zip(next.log_prob.to_vec1::<f32>()?).map(|(q, log_p)| q - alpha * log_p).collect();
        let y = Tensor::from_vec(td_target(&batch.rew, &batch.terminated, &soft, self.gamma), b, &Device::Cpu)?;

        // Critic loss: sum over both critics of mean (Q_j(o, a) - y)².
        let valued = self.critics.iter().map(|(c, _)| c.net.forward(&o, &a)).collect::<Result<Vec<_>, _>>()?;
        let loss_q = ((&valued[0].q - &y)?.sqr()?.mean_all()? + (&valued[1].q - &y)?.sqr()?.mean_all()?)?;
        let mut report = UpdateReport { loss_q: loss_q.to_scalar()?, alpha: Some(alpha), ..UpdateReport::default() };
        report.record_critics(&valued)?;
        if !report.loss_q.is_finite() || backward_and_step(&mut self.critic_opt, &loss_q, phases)? == Step::NonFinite {
            report.skipped_non_finite = true;
            return Ok(report);
        }
        self.updates += 1;

        // Policy loss: mean(α log π(ã|o) - min_j Q_j(o, ã)), ã reparameterised; the critics run
        // through their frozen views, so only the policy's parameters record gradients.
        let pi = self.actor.net.sample(&o, &standard_normal(rng, b, act_dim)?)?;
        let q1_pi = self.critics[0].0.frozen.forward(&o, &pi.action)?.q;
        let q2_pi = self.critics[1].0.frozen.forward(&o, &pi.action)?.q;
        let loss_pi = ((&pi.log_prob * f64::from(alpha))? - q1_pi.minimum(&q2_pi)?)?.mean_all()?;
        let loss_pi_value: f32 = loss_pi.to_scalar()?;
        report.loss_pi = Some(loss_pi_value);
        let log_p = pi.log_prob.detach();
        report.entropy = Some(-log_p.mean_all()?.to_scalar::<f32>()?);
        report.act_saturation = Some(self.actor.net.saturation(&pi.action)?);
        if !loss_pi_value.is_finite() || backward_and_step(&mut self.actor_opt, &loss_pi, phases)? == Step::NonFinite {
            report.skipped_non_finite = true;
            return Ok(report);
        }

        if let Temperature::Learned { log_alpha, opt, target_entropy } = &mut self.temperature {
            let log_alpha_t = log_alpha_var(log_alpha).as_tensor();
            let loss_alpha = (log_alpha_t.broadcast_mul(&(log_p + f64::from(*target_entropy))?)?.mean_all()?.neg())?;
            if backward_and_step(opt, &loss_alpha, phases)? == Step::NonFinite {
                report.skipped_non_finite = true;
            }
        }

        // Polyak: targ ← τ net + (1 - τ) targ, for both critics.
        phases.optimiser(|| {
            for (critic, target) in &self.critics {
                polyak(&target.params, &critic.params, self.tau)?;
            }
            Ok::<_, AlgoError>(())
        })?;
        Ok(report)
    }

    pub(crate) fn save(&self, checkpoint: &mut Checkpoint) -> Result<(), AlgoError> {
        checkpoint.put_params("", &self.actor.params)?;
        for (critic, target) in &self.critics {
            checkpoint.put_params("", &critic.params)?;
            checkpoint.put_params("target.", &target.params)?;
        }
        self.actor_opt.save(checkpoint, "optim.actor.")?;
        self.critic_opt.save(checkpoint, "optim.critic.")?;
        if let Temperature::Learned { log_alpha, opt, .. } = &self.temperature {
            checkpoint.put_params("", log_alpha)?;
            opt.save(checkpoint, "optim.alpha.")?;
        }
        checkpoint.put_meta("updates", self.updates);
        Ok(())
    }

    pub(crate) fn restore(&mut self, checkpoint: &Checkpoint) -> Result<(), AlgoError> {
        checkpoint.restore_params("", &self.actor.params)?;
        for (critic, target) in &self.critics {
            checkpoint.restore_params("", &critic.params)?;
            checkpoint.restore_params("target.", &target.params)?;
        }
        self.actor_opt.restore(checkpoint, "optim.actor.")?;
        self.critic_opt.restore(checkpoint, "optim.critic.")?;
        if let Temperature::Learned { log_alpha, opt, .. } = &mut self.temperature {
            checkpoint.restore_params("", log_alpha)?;
            opt.restore(checkpoint, "optim.alpha.")?;
        }
        self.updates = checkpoint.meta_parsed("updates")?;
        Ok(())
    }

    /// Every parameter of the trained and target networks, for tests.
    #[cfg(test)]
    pub(crate) fn all_params(&self) -> Vec<&Params> {
        let mut all = vec![&self.actor.params];
        for (critic, target) in &self.critics {
            all.extend([&critic.params, &target.params]);
        }
        if let Temperature::Learned { log_alpha, .. } = &self.temperature {
            all.push(log_alpha);
        }
        all
    }
}

/// `[B, A]` draws of `N(0, 1)` from the host generator.
pub(crate) fn standard_normal(rng: &mut ChaCha8Rng, batch: usize, act_dim: usize) -> Result<Tensor, AlgoError> {
    Ok(Tensor::from_vec(normal_draws(rng, batch * act_dim), (batch, act_dim), &Device::Cpu)?)
}

/// `n` draws of `N(0, 1)` from the host generator.
pub(crate) fn normal_draws(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}
