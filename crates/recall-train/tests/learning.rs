//! Proof that the algorithms learn, on fixed seeds and small budgets (release build).
//!
//! The margins: an untrained or random policy on Pendulum scores about −1 200 per
//! 200-step episode (−1 000 to −1 600 over start states), and the first epoch's test
//! return of each run below is measured before it has learned anything useful. A policy
//! only gets above −400 on average by swinging the pendulum up and holding it in most
//! test episodes, so these thresholds cannot be met by chance.

use recall_config::RunConfig;
use recall_run::EpochRecord;
use recall_train::Trainer;

/// A short Pendulum run: 1 000 random start steps, then one update per step.
fn config(algo: &str, task: &str, total_steps: usize, overrides: &[&str]) -> RunConfig {
    let mut all = vec![
        format!("task={task}"),
        format!("train.total_steps={total_steps}"),
        "train.start_steps=1000".into(),
        "train.steps_per_epoch=1000".into(),
        "train.test_episodes=5".into(),
        "seed=1".into(),
    ];
    all.extend(overrides.iter().map(|s| s.to_string()));
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/algos").join(format!("{algo}.toml"));
    RunConfig::load(Some(&path), &all).unwrap()
}

fn test_returns(config: RunConfig) -> Vec<f64> {
    let name = format!("{} on {}", config.exp_name, config.task);
    let records = Trainer::new(config, None).unwrap().run(&mut ()).unwrap();
    let returns: Vec<f64> = records.iter().map(|r: &EpochRecord| r.average_test_return().unwrap()).collect();
    eprintln!("{name}: test returns by epoch {returns:.0?}");
    returns
}

/// The mean of the last two epochs' test returns: the level a run has reached.
fn reached(returns: &[f64]) -> f64 {
    returns[returns.len() - 2..].iter().sum::<f64>() / 2.0
}

fn assert_learns_pendulum(returns: &[f64], threshold: f64) {
    let level = reached(returns);
    assert!(returns[0] < -900.0, "the first epoch should still be untrained: {returns:?}");
    assert!(level > threshold, "expected better than {threshold} by the end: {returns:.0?}");
}

#[test]
fn td3_swings_up_pendulum() {
    assert_learns_pendulum(&test_returns(config("td3", "Pendulum", 10_000, &[])), -400.0);
}

#[test]
fn ddpg_swings_up_pendulum() {
    assert_learns_pendulum(&test_returns(config("ddpg", "Pendulum", 10_000, &[])), -400.0);
}

#[test]
fn sac_swings_up_pendulum() {
    assert_learns_pendulum(&test_returns(config("sac", "Pendulum", 10_000, &[])), -400.0);
}

/// POMDP-FLK blanks the whole observation 20% of the time. TD3 sees only the current
/// (possibly blank) observation; LSTM-TD3(5) remembers the last five observations and
/// actions, enough to carry the state through a blank. The authors' code, on this
/// machine, reaches about −150 by 10 000 steps here while its memoryless LSTM-TD3(0)
/// stays at −900 to −1 200; ours reaches about −125, and TD3 about −1 100. The asserted
/// gap of 400 is a third of that difference.
#[test]
fn memory_matters_when_the_sensor_flickers() {
    let seed0 = ["seed=0"];
    let lstm = test_returns(config("lstm-td3-5", "Pendulum/POMDP-FLK(0.2)", 10_000, &seed0));
    let td3 = test_returns(config("td3", "Pendulum/POMDP-FLK(0.2)", 10_000, &seed0));
    assert_learns_pendulum(&lstm, -400.0);
    let gap = reached(&lstm) - reached(&td3);
    assert!(gap > 400.0, "LSTM-TD3(5) should beat TD3 by more than 400 on POMDP-FLK: {lstm:.0?} vs {td3:.0?}");
}
