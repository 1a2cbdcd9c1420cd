//! The all-in-one run over Zenoh against the single-process trainer: with one actor
//! and the sync schedule they must produce the same learning curve for the same seed.

use recall_config::RunConfig;
use recall_node::StopSignal;
use recall_node::all_in_one::{Embedded, train};
use recall_train::Trainer;

fn small_config(algo: &str, history_length: usize) -> RunConfig {
    let overrides: Vec<String> = [
        format!("algo.name=\"{algo}\""),
        format!("algo.history_length={history_length}"),
        "task=\"Pendulum/POMDP-FLK(0.2)\"".into(),
        "seed=3".into(),
        "network.memory_pre=[16]".into(),
        "network.memory_size=16".into(),
        "network.current=[16]".into(),
        "network.integrate=[16]".into(),
        "network.mlp=[32, 32]".into(),
        "train.total_steps=1300".into(),
        "train.start_steps=300".into(),
        "train.update_after=200".into(),
        "train.update_every=50".into(),
        "train.steps_per_epoch=400".into(),
        "train.test_episodes=2".into(),
    ]
    .into();
    RunConfig::from_toml("test", "", &overrides).unwrap()
}

fn same_curve(algo: &str, history_length: usize) {
    let config = small_config(algo, history_length);
    let expected = Trainer::new(config.clone(), None).unwrap().run(&mut ()).unwrap();
    let embedded = Embedded { run: format!("reproduce-{algo}"), listen: Vec::new() };
    let actual = train(config, &embedded, None, StopSignal::default(), &mut ()).unwrap();
    assert_eq!(actual.len(), expected.len(), "epochs");
    assert_eq!(expected.len(), 4, "1300 steps of 400 make 4 epochs, the last one short");
    for (a, e) in actual.iter().zip(&expected) {
        assert_eq!(a.total_env_interacts, e.total_env_interacts);
        assert_eq!(a.updates, e.updates, "epoch {}", e.epoch);
        assert_eq!(a.test_ep_ret, e.test_ep_ret, "epoch {}: test returns", e.epoch);
        assert_eq!(a.ep_ret, e.ep_ret, "epoch {}: training returns", e.epoch);
        assert_eq!(a.loss_q, e.loss_q, "epoch {}: LossQ", e.epoch);
        assert_eq!(a.loss_pi, e.loss_pi, "epoch {}: LossPi", e.epoch);
        assert_eq!(a.q1_vals, e.q1_vals, "epoch {}: Q1Vals", e.epoch);
        assert_eq!(a.act_extracted_memory, e.act_extracted_memory, "epoch {}: ActExtractedMemory", e.epoch);
    }
}

#[test]
fn one_actor_in_sync_reproduces_the_sequential_trainer_lstm_td3() {
    same_curve("lstm-td3", 3);
}

#[test]
fn one_actor_in_sync_reproduces_the_sequential_trainer_sac() {
    same_curve("sac", 0);
}
