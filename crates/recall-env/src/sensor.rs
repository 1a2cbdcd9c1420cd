//! The paper's POMDP sensor models, applied where a real sensor would corrupt the
//! signal: between the simulator and whoever reads the observation.
//!
//! | stage | name | effect |
//! | --- | --- | --- |
//! | [`SensorStage::RemoveVelocities`] | `POMDP-RV` | drops the task's velocity entries (the observation shrinks) |
//! | [`SensorStage::Flicker`] | `POMDP-FLK(p)` | zeroes the whole observation with probability `p` (default 0.2) |
//! | [`SensorStage::RandomNoise`] | `POMDP-RN(σ)` | adds `N(0, σ)` to every entry (default 0.1) |
//! | [`SensorStage::RandomSensorMissing`] | `POMDP-RSM(p)` | zeroes each entry independently with probability `p` (default 0.1) |
//!
//! Stages compose left to right with `+` (`POMDP-RV+POMDP-FLK(0.2)`); `MDP` is the
//! empty model. The `POMDP-` prefix is optional and names are case-insensitive.
//! The randomness of every stage is drawn from a stream seeded by the episode's reset
//! seed, so the same seed gives the same corrupted observations.

use std::fmt;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::env::{Env, EnvError, Step, TaskSpec, check_sizes};

/// One corruption of the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SensorStage {
    RemoveVelocities,
    Flicker { p: f64 },
    RandomNoise { sigma: f64 },
    RandomSensorMissing { p: f64 },
}

/// An ordered list of stages; empty means the fully observed MDP.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SensorModel {
    pub stages: Vec<SensorStage>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SensorError {
    #[error(
        "unknown sensor model `{0}`; known: MDP, POMDP-RV, POMDP-FLK(p), POMDP-RN(sigma), POMDP-RSM(p), joined with `+`"
    )]
    Unknown(String),
    #[error("`{model}` takes {expected}, got `{got}`")]
    BadParameter { model: &'static str, expected: &'static str, got: String },
    #[error("`{model}`: {name} = {value} is out of range, it must lie in {range}")]
    OutOfRange { model: &'static str, name: &'static str, value: f64, range: &'static str },
}

impl SensorStage {
    fn short_name(&self) -> &'static str {
        match self {
            Self::RemoveVelocities => "POMDP-RV",
            Self::Flicker { .. } => "POMDP-FLK",
            Self::RandomNoise { .. } => "POMDP-RN",
            Self::RandomSensorMissing { .. } => "POMDP-RSM",
        }
    }

    /// Parses one stage such as `POMDP-FLK(0.2)`, `flk(p=0.5)` or `RV`.
    fn parse(text: &str) -> Result<Self, SensorError> {
        let (head, arg) = match text.split_once('(') {
            Some((head, rest)) => {
                let arg = rest.strip_suffix(')').ok_or_else(|| SensorError::Unknown(text.into()))?;
                (head.trim(), Some(arg.trim()))
            }
            None => (text.trim(), None),
        };
        let upper = head.to_ascii_uppercase();
        let kind = upper.strip_prefix("POMDP-").unwrap_or(&upper);
        let probability = |model, default| parse_parameter(model, "p", arg, default, 0.0..=1.0, "[0, 1]");
        match kind {
            "RV" if arg.is_none() => Ok(Self::RemoveVelocities),
            "FLK" => Ok(Self::Flicker { p: probability("POMDP-FLK", 0.2)? }),
            "RSM" => Ok(Self::RandomSensorMissing { p: probability("POMDP-RSM", 0.1)? }),
            "RN" => Ok(Self::RandomNoise {
                sigma: parse_parameter("POMDP-RN", "sigma", arg, 0.1, 0.0..=f64::MAX, "[0, ∞)")?,
            }),
            _ => Err(SensorError::Unknown(text.into())),
        }
    }
}

/// Reads `0.2` or `name=0.2`, or the default when there are no parentheses.
fn parse_parameter(
    model: &'static str,
    name: &'static str,
    arg: Option<&str>,
    default: f64,
    range: std::ops::RangeInclusive<f64>,
    range_text: &'static str,
) -> Result<f64, SensorError> {
    let Some(arg) = arg else { return Ok(default) };
    let number = match arg.split_once('=') {
        Some((key, value)) if key.trim() == name => value.trim(),
        Some(_) => return Err(SensorError::BadParameter { model, expected: name_hint(name), got: arg.into() }),
        None => arg,
    };
    let value: f64 =
        number.parse().map_err(|_| SensorError::BadParameter { model, expected: name_hint(name), got: arg.into() })?;
    if !range.contains(&value) {
        return Err(SensorError::OutOfRange { model, name, value, range: range_text });
    }
    Ok(value)
}

fn name_hint(name: &str) -> &'static str {
    if name == "p" { "one number p, as `(0.2)` or `(p=0.2)`" } else { "one number sigma, as `(0.1)` or `(sigma=0.1)`" }
}

impl std::str::FromStr for SensorModel {
    type Err = SensorError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        if text.trim().eq_ignore_ascii_case("MDP") {
            return Ok(Self::default());
        }
        let stages = text.split('+').map(SensorStage::parse).collect::<Result<_, _>>()?;
        Ok(Self { stages })
    }
}

impl fmt::Display for SensorStage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::RemoveVelocities => write!(f, "{}", self.short_name()),
            Self::Flicker { p } | Self::RandomSensorMissing { p } => write!(f, "{}({p})", self.short_name()),
            Self::RandomNoise { sigma } => write!(f, "{}({sigma})", self.short_name()),
        }
    }
}

impl fmt::Display for SensorModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.stages.is_empty() {
            return write!(f, "MDP");
        }
        for (i, stage) in self.stages.iter().enumerate() {
            if i > 0 {
                write!(f, "+")?;
            }
            write!(f, "{stage}")?;
        }
        Ok(())
    }
}

/// A task seen through a sensor model. Its spec is the task's with the observation
/// size and velocity entries the sensor model leaves.
pub struct Sensed {
    inner: Box<dyn Env>,
    stages: Vec<SensorStage>,
    spec: TaskSpec,
    /// Entries RV keeps, as indices into the observation at that stage.
    kept_by_rv: Vec<usize>,
    /// The uncorrupted observation, and the scratch space the stages work in.
    raw: Vec<f32>,
    rng: ChaCha8Rng,
}

impl Sensed {
    pub fn new(inner: Box<dyn Env>, model: SensorModel) -> Self {
        let task = inner.spec().clone();
        let kept_by_rv = (0..task.obs_dim).filter(|i| !task.velocity_entries.contains(i)).collect::<Vec<_>>();
        let mut spec = task.clone();
        for stage in &model.stages {
            if *stage == SensorStage::RemoveVelocities {
                spec.obs_dim -= spec.velocity_entries.len();
                spec.velocity_entries.clear();
            }
        }
        spec.name = format!("{}/{}", task.name, model);
        Self {
            inner,
            stages: model.stages,
            spec,
            kept_by_rv,
            raw: vec![0.0; task.obs_dim],
            rng: ChaCha8Rng::seed_from_u64(0),
        }
    }

    /// Runs the stages over `self.raw` and writes the result into `obs`.
    fn corrupt(&mut self, obs: &mut [f32]) {
        let mut len = self.raw.len();
        let mut velocities_removed = false;
        for stage in &self.stages {
            let values = &mut self.raw[..len];
            match *stage {
                SensorStage::RemoveVelocities if !velocities_removed => {
                    for (to, &from) in self.kept_by_rv.iter().enumerate() {
                        values[to] = values[from];
                    }
                    len = self.kept_by_rv.len();
                    velocities_removed = true;
                }
                SensorStage::RemoveVelocities => {}
                SensorStage::Flicker { p } => {
                    if self.rng.random_bool(p) {
                        values.fill(0.0);
                    }
                }
                SensorStage::RandomNoise { sigma } => {
                    for v in values.iter_mut() {
                        let noise: f64 = StandardNormal.sample(&mut self.rng);
                        *v += (sigma * noise) as f32;
                    }
                }
                SensorStage::RandomSensorMissing { p } => {
                    for v in values.iter_mut() {
                        if self.rng.random_bool(p) {
                            *v = 0.0;
                        }
                    }
                }
            }
        }
        obs.copy_from_slice(&self.raw[..len]);
    }
}

/// Separates the sensor's random stream from the task's, which is seeded by the same seed.
fn sensor_stream_seed(seed: u64) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5E45_0A5E_5E45_0A5E
}

impl Env for Sensed {
    fn spec(&self) -> &TaskSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64, obs: &mut [f32]) -> Result<(), EnvError> {
        check_sizes(&self.spec, None, obs)?;
        self.inner.reset(seed, &mut self.raw)?;
        self.rng = ChaCha8Rng::seed_from_u64(sensor_stream_seed(seed));
        self.corrupt(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, EnvError> {
        check_sizes(&self.spec, None, obs)?;
        let step = self.inner.step(action, &mut self.raw)?;
        self.corrupt(obs);
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::Pendulum;

    fn sensed(model: &str) -> Sensed {
        Sensed::new(Box::new(Pendulum::new(100_000)), model.parse().unwrap())
    }

    /// Runs `steps` steps with a fixed action and returns every observation.
    fn stream(env: &mut Sensed, seed: u64, steps: usize) -> Vec<Vec<f32>> {
        let mut obs = vec![0.0; env.spec().obs_dim];
        env.reset(seed, &mut obs).unwrap();
        let mut out = vec![obs.clone()];
        for i in 0..steps {
            env.step(&[((i as f32) * 0.1).sin()], &mut obs).unwrap();
            out.push(obs.clone());
        }
        out
    }

    #[test]
    fn names_round_trip_and_defaults_are_the_papers() {
        for (text, canonical) in [
            ("MDP", "MDP"),
            ("POMDP-RV", "POMDP-RV"),
            ("flk", "POMDP-FLK(0.2)"),
            ("POMDP-RN", "POMDP-RN(0.1)"),
            ("RSM", "POMDP-RSM(0.1)"),
            ("POMDP-RV+POMDP-FLK(p=0.5)", "POMDP-RV+POMDP-FLK(0.5)"),
            ("RN(sigma=0.3)+RSM(0.05)", "POMDP-RN(0.3)+POMDP-RSM(0.05)"),
        ] {
            let model: SensorModel = text.parse().unwrap();
            assert_eq!(model.to_string(), canonical);
            assert_eq!(canonical.parse::<SensorModel>().unwrap(), model);
        }
    }

    #[test]
    fn bad_names_and_parameters_are_clear_errors() {
        assert!(matches!("POMDP-XY".parse::<SensorModel>(), Err(SensorError::Unknown(_))));
        assert!(matches!("FLK(1.5)".parse::<SensorModel>(), Err(SensorError::OutOfRange { name: "p", .. })));
        assert!(matches!("RSM(-0.1)".parse::<SensorModel>(), Err(SensorError::OutOfRange { .. })));
        assert!(matches!("RN(-1)".parse::<SensorModel>(), Err(SensorError::OutOfRange { name: "sigma", .. })));
        assert!(matches!("FLK(abc)".parse::<SensorModel>(), Err(SensorError::BadParameter { .. })));
        assert!(matches!("FLK(sigma=0.1)".parse::<SensorModel>(), Err(SensorError::BadParameter { .. })));
        assert!(matches!("FLK(0.2".parse::<SensorModel>(), Err(SensorError::Unknown(_))));
        let message = "FLK(2)".parse::<SensorModel>().unwrap_err().to_string();
        assert!(message.contains("[0, 1]"), "{message}");
    }

    #[test]
    fn rv_removes_exactly_the_velocity_entries() {
        let mut env = sensed("RV");
        assert_eq!(env.spec().obs_dim, 2);
        assert!(env.spec().velocity_entries.is_empty());
        let mut plain = Pendulum::new(100_000);
        let mut full = [0.0f32; 3];
        plain.reset(5, &mut full).unwrap();
        let got = stream(&mut env, 5, 0);
        assert_eq!(got[0], full[..2].to_vec());
    }

    #[test]
    fn flicker_rate_is_p_within_four_standard_errors() {
        for p in [0.05, 0.2, 0.5, 0.8] {
            let mut env = sensed(&format!("FLK({p})"));
            let n = 20_000;
            let blanks = stream(&mut env, 11, n).iter().filter(|o| o.iter().all(|v| *v == 0.0)).count();
            let rate = blanks as f64 / (n + 1) as f64;
            let se = (p * (1.0 - p) / n as f64).sqrt();
            assert!((rate - p).abs() < 4.0 * se, "p = {p}: flicker rate {rate}");
        }
    }

    #[test]
    fn missing_sensor_rate_is_p_per_entry() {
        let p = 0.1;
        let mut env = sensed("RSM(0.1)");
        let n = 20_000;
        let zeros = stream(&mut env, 2, n).iter().flatten().filter(|v| **v == 0.0).count();
        let trials = 3 * (n + 1);
        let rate = zeros as f64 / trials as f64;
        let se = (p * (1.0 - p) / trials as f64).sqrt();
        assert!((rate - p).abs() < 4.0 * se, "missing rate {rate}");
    }

    #[test]
    fn noise_has_zero_mean_and_sigma_spread() {
        let sigma = 0.3;
        let n = 20_000;
        let clean = stream(&mut sensed("MDP"), 9, n);
        let noisy = stream(&mut sensed("RN(0.3)"), 9, n);
        let residuals: Vec<f64> =
            clean.iter().flatten().zip(noisy.iter().flatten()).map(|(c, x)| (*x - *c) as f64).collect();
        let m = residuals.len() as f64;
        let mean = residuals.iter().sum::<f64>() / m;
        let var = residuals.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (m - 1.0);
        assert!(mean.abs() < 4.0 * sigma / m.sqrt(), "mean {mean}");
        // The sample variance of m normals has standard error σ²·sqrt(2/(m-1)).
        assert!((var - sigma * sigma).abs() < 4.0 * sigma * sigma * (2.0 / (m - 1.0)).sqrt(), "variance {var}");
    }

    #[test]
    fn stages_compose_in_order() {
        // RV then FLK: two entries, flickering. FLK then RN: blank frames get noise, so none stay all-zero.
        let mut env = sensed("RV+FLK(0.5)");
        assert_eq!(env.spec().obs_dim, 2);
        assert!(stream(&mut env, 1, 200).iter().any(|o| o.iter().all(|v| *v == 0.0)));
        let mut env = sensed("FLK(0.5)+RN(0.1)");
        assert!(stream(&mut env, 1, 200).iter().all(|o| o.iter().any(|v| *v != 0.0)));
        let mut env = sensed("RN(0.1)+FLK(0.5)");
        assert!(stream(&mut env, 1, 200).iter().any(|o| o.iter().all(|v| *v == 0.0)));
    }

    #[test]
    fn the_same_seed_gives_the_same_corrupted_stream() {
        let model = "RN(0.1)+RSM(0.2)+FLK(0.2)";
        let a = stream(&mut sensed(model), 42, 500);
        assert_eq!(a, stream(&mut sensed(model), 42, 500));
        assert_ne!(a, stream(&mut sensed(model), 43, 500));
    }
}
