//! The same seed and config give the same learning curve; another seed gives another.

use recall_config::RunConfig;
use recall_run::EpochRecord;
use recall_train::Trainer;

fn tiny(seed: u64, algo: &str) -> RunConfig {
    let overrides: Vec<String> = [
        "train.total_steps=700",
        "train.start_steps=300",
        "train.update_after=200",
        "train.update_every=25",
        "train.steps_per_epoch=350",
        "train.test_episodes=2",
        "algo.batch_size=32",
        "network.memory_pre=[16]",
        "network.memory_size=16",
        "network.current=[16]",
        "network.integrate=[16]",
        "network.mlp=[32, 32]",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([format!("seed={seed}"), format!("algo.name={algo}"), "task=Pendulum/POMDP-RN(0.1)".into()])
    .collect();
    RunConfig::from_toml("test", "", &overrides).unwrap()
}

/// Every column but the wall-clock time.
fn curve(config: RunConfig) -> Vec<Vec<u64>> {
    let records = Trainer::new(config, None).unwrap().run(&mut ()).unwrap();
    records.iter().map(|r: &EpochRecord| r.row()[..r.row().len() - 1].iter().map(|v| v.to_bits()).collect()).collect()
}

#[test]
fn the_same_seed_gives_the_same_learning_curve() {
    for algo in ["lstm-td3", "sac"] {
        let first = curve(tiny(5, algo));
        assert_eq!(first, curve(tiny(5, algo)), "{algo}: two runs with seed 5 differ");
        assert_ne!(first, curve(tiny(6, algo)), "{algo}: seeds 5 and 6 gave the same run");
    }
}
