//! Task names and the registry that builds them.
//!
//! A task is named `Task[(key=value, ...)][/SensorModel]`, for example `Pendulum`,
//! `Pendulum/POMDP-RV`, `Pendulum(max_steps=400)/POMDP-RV+POMDP-FLK(0.2)`. Task names
//! are case-insensitive; the sensor model syntax is in [`crate::sensor`]. Every task
//! takes `max_steps` (its time limit); other parameters are the task's own.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::env::Env;
use crate::sensor::{Sensed, SensorError, SensorModel};
use crate::tasks::{
    InvertedDoublePendulum, InvertedPendulum, Pendulum, ant, half_cheetah, hopper, inverted_double_pendulum,
    inverted_pendulum, locomotion, pendulum, walker2d,
};

/// One entry of the registry.
pub struct TaskEntry {
    pub name: &'static str,
    pub summary: &'static str,
    pub default_max_steps: usize,
    /// Builds the task with its time limit.
    build: fn(usize) -> Box<dyn Env>,
}

const TASKS: &[TaskEntry] = &[
    TaskEntry {
        name: "Pendulum",
        summary: "Gymnasium Pendulum-v1 swing-up: obs [cos θ, sin θ, θ̇], torque in [-2, 2]",
        default_max_steps: pendulum::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(Pendulum::new(max_steps)),
    },
    TaskEntry {
        name: "InvertedPendulum",
        summary: "PyBullet InvertedPendulumBulletEnv on rapier3d: obs [x, ẋ, cos θ, sin θ, θ̇], push in [-1, 1]",
        default_max_steps: inverted_pendulum::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(InvertedPendulum::new(max_steps)),
    },
    TaskEntry {
        name: "InvertedDoublePendulum",
        summary: "PyBullet InvertedDoublePendulumBulletEnv on rapier3d: obs 9 (cart, tip x, two hinges), push in [-1, 1]",
        default_max_steps: inverted_double_pendulum::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(InvertedDoublePendulum::new(max_steps)),
    },
    TaskEntry {
        name: "Hopper",
        summary: "PyBullet HopperBulletEnv on rapier3d: planar one-legged hopper, obs 15, torques on 3 joints",
        default_max_steps: locomotion::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(hopper::hopper(max_steps)),
    },
    TaskEntry {
        name: "HalfCheetah",
        summary: "PyBullet HalfCheetahBulletEnv on rapier3d: planar runner, obs 26, torques on 6 joints",
        default_max_steps: locomotion::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(half_cheetah::half_cheetah(max_steps)),
    },
    TaskEntry {
        name: "Walker2D",
        summary: "PyBullet Walker2DBulletEnv on rapier3d: planar biped, obs 22, torques on 6 joints",
        default_max_steps: locomotion::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(walker2d::walker2d(max_steps)),
    },
    TaskEntry {
        name: "Ant",
        summary: "PyBullet AntBulletEnv on rapier3d: quadruped free in 3D, obs 28, torques on 8 joints",
        default_max_steps: locomotion::MAX_EPISODE_STEPS,
        build: |max_steps| Box::new(ant::ant(max_steps)),
    },
];

/// Every task the registry can build.
pub fn known_tasks() -> &'static [TaskEntry] {
    TASKS
}

fn known_names() -> String {
    TASKS.iter().map(|t| t.name).collect::<Vec<_>>().join(", ")
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RegistryError {
    #[error("unknown task `{0}`; known tasks: {known}", known = known_names())]
    UnknownTask(String),
    #[error("task `{task}` has no parameter `{key}`; it takes: max_steps")]
    UnknownParameter { task: String, key: String },
    #[error("task parameter `{key}` of `{task}` must be {expected}, got `{got}`")]
    BadParameter { task: String, key: String, expected: &'static str, got: String },
    #[error("malformed task name `{0}`; expected Task[(key=value, ...)][/SensorModel], e.g. Pendulum/POMDP-FLK(0.2)")]
    Malformed(String),
    #[error("in task name `{name}`: {reason}")]
    Sensor { name: String, reason: SensorError },
}

/// A task, its parameters and its sensor model: everything needed to build it.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskId {
    /// The registry's spelling of the task name.
    pub task: &'static str,
    /// The time limit, when it differs from the task's own.
    pub max_steps: Option<usize>,
    pub sensor: SensorModel,
}

impl TaskId {
    fn entry(&self) -> &'static TaskEntry {
        TASKS.iter().find(|t| t.name == self.task).expect("a TaskId only names registered tasks")
    }

    /// The time limit this task runs with.
    pub fn max_steps(&self) -> usize {
        self.max_steps.unwrap_or(self.entry().default_max_steps)
    }
}

/// Builds the named task with its sensor model.
pub fn build(id: &TaskId) -> Box<dyn Env> {
    let task = (id.entry().build)(id.max_steps());
    if id.sensor.stages.is_empty() { task } else { Box::new(Sensed::new(task, id.sensor.clone())) }
}

impl FromStr for TaskId {
    type Err = RegistryError;

    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let text = text.trim();
        let (task_part, sensor_part) = match text.find(['/', '(']) {
            Some(i) if text.as_bytes()[i] == b'(' => {
                let close = text.find(')').ok_or_else(|| RegistryError::Malformed(text.into()))?;
                let rest = &text[close + 1..];
                let sensor = match rest.strip_prefix('/') {
                    Some(sensor) => Some(sensor),
                    None if rest.is_empty() => None,
                    None => return Err(RegistryError::Malformed(text.into())),
                };
                (&text[..=close], sensor)
            }
            Some(i) => (&text[..i], Some(&text[i + 1..])),
            None => (text, None),
        };
        let (name, params) = match task_part.split_once('(') {
            Some((name, params)) => (name.trim(), Some(params.strip_suffix(')').unwrap_or(params))),
            None => (task_part.trim(), None),
        };
        let entry = TASKS
            .iter()
            .find(|t| t.name.eq_ignore_ascii_case(name))
            .ok_or_else(|| RegistryError::UnknownTask(name.into()))?;
        let mut max_steps = None;
        for pair in params.into_iter().flat_map(|p| p.split(',')).filter(|p| !p.trim().is_empty()) {
            let (key, value) = pair.split_once('=').ok_or_else(|| RegistryError::Malformed(text.into()))?;
            match key.trim() {
                "max_steps" => {
                    let steps = value.trim().parse::<usize>().ok().filter(|s| *s > 0);
                    max_steps = Some(steps.ok_or_else(|| RegistryError::BadParameter {
                        task: entry.name.into(),
                        key: "max_steps".into(),
                        expected: "a whole number above 0",
                        got: value.trim().into(),
                    })?);
                }
                other => return Err(RegistryError::UnknownParameter { task: entry.name.into(), key: other.into() }),
            }
        }
        let sensor = match sensor_part {
            Some(s) => s.parse().map_err(|reason| RegistryError::Sensor { name: text.into(), reason })?,
            None => SensorModel::default(),
        };
        Ok(Self { task: entry.name, max_steps, sensor })
    }
}

impl fmt::Display for TaskId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.task)?;
        if let Some(steps) = self.max_steps {
            write!(f, "(max_steps={steps})")?;
        }
        write!(f, "/{}", self.sensor)
    }
}

impl Serialize for TaskId {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for TaskId {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let text = String::deserialize(deserializer)?;
        text.parse().map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_with_parameters_and_sensor_models() {
        let id: TaskId = "pendulum(max_steps=400)/POMDP-RV+FLK(0.2)".parse().unwrap();
        assert_eq!(id.task, "Pendulum");
        assert_eq!(id.max_steps(), 400);
        assert_eq!(id.to_string(), "Pendulum(max_steps=400)/POMDP-RV+POMDP-FLK(0.2)");
        assert_eq!(id.to_string().parse::<TaskId>().unwrap(), id);
        let plain: TaskId = "Pendulum".parse().unwrap();
        assert_eq!(plain.max_steps(), 200);
        assert_eq!(plain.to_string(), "Pendulum/MDP");
        let env = build(&"Pendulum/POMDP-RV".parse().unwrap());
        assert_eq!((env.spec().obs_dim, env.spec().name.as_str()), (2, "Pendulum/POMDP-RV"));
    }

    #[test]
    fn an_unknown_task_lists_the_known_ones() {
        let err = "Pendlum/MDP".parse::<TaskId>().unwrap_err();
        assert_eq!(err.to_string(), format!("unknown task `Pendlum`; known tasks: {}", known_names()));
        assert!(err.to_string().contains("Pendulum"));
    }

    #[test]
    fn bad_parameters_and_syntax_are_named() {
        assert!(matches!("Pendulum(mass=2)".parse::<TaskId>(), Err(RegistryError::UnknownParameter { .. })));
        assert!(matches!("Pendulum(max_steps=0)".parse::<TaskId>(), Err(RegistryError::BadParameter { .. })));
        assert!(matches!("Pendulum(max_steps=10".parse::<TaskId>(), Err(RegistryError::Malformed(_))));
        assert!(matches!("Pendulum/FLK(3)".parse::<TaskId>(), Err(RegistryError::Sensor { .. })));
    }

    #[test]
    fn rv_leaves_every_task_without_velocities() {
        for entry in known_tasks() {
            let full = build(&entry.name.parse().unwrap());
            let rv = build(&format!("{}/POMDP-RV", entry.name).parse().unwrap());
            assert!(!full.spec().velocity_entries.is_empty(), "{} declares no velocity entries", entry.name);
            assert_eq!(rv.spec().obs_dim, full.spec().obs_dim - full.spec().velocity_entries.len());
            assert!(rv.spec().velocity_entries.is_empty());
        }
    }
}
