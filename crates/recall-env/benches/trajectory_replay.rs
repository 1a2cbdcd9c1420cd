//! Replays on a rapier3d walker an episode recorded on PyBullet's (`pybullet_td3.py
//! --record`): the same start pose, then PyBullet's actions one by one, open loop. It
//! prints where the two observations part: both observations and reward terms of the
//! first 5 steps, and for the first 20 each step's largest difference and its entry; then each entry's mean absolute difference over the first
//! 10 and 50 steps, with the entries' meanings. Run with
//! `cargo bench -p recall-env --bench trajectory_replay -- FILE`.

use recall_env::Env;
use recall_env::tasks::locomotion::{MAX_EPISODE_STEPS, Walker, WalkerDescription};
use recall_env::tasks::{ant, half_cheetah, hopper, walker2d};

/// A recorded step: the action, the observation after it, and the reward terms (alive,
/// progress, electricity with stall, joints at limit).
struct Recorded {
    action: Vec<f32>,
    obs: Vec<f32>,
    terms: Vec<f32>,
}

/// A recorded episode: the task, the joints' start offsets, and its steps.
struct Recording {
    description: &'static WalkerDescription,
    offsets: Vec<f32>,
    steps: Vec<Recorded>,
}

fn numbers(text: &str) -> Vec<f32> {
    text.split_whitespace().map(|n| n.parse().unwrap_or_else(|_| panic!("`{n}` is not a number"))).collect()
}

fn read(path: &str) -> Recording {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {path}: {e}"));
    let mut lines = text.lines();
    let task = lines.next().expect("a task name on the first line");
    let description = match task {
        "Hopper" => &hopper::DESCRIPTION,
        "Walker2D" => &walker2d::DESCRIPTION,
        "HalfCheetah" => &half_cheetah::DESCRIPTION,
        "Ant" => &ant::DESCRIPTION,
        other => panic!("{path}: `{other}` is not a walker"),
    };
    let offsets = numbers(lines.next().expect("the start offsets on the second line"));
    let steps = lines
        .map(|line| {
            let parts: Vec<&str> = line.split('|').collect();
            let [action, obs, terms] = parts[..] else {
                panic!("{path}: `action | observation | reward terms` on every step's line");
            };
            Recorded { action: numbers(action), obs: numbers(obs), terms: numbers(terms) }
        })
        .collect();
    Recording { description, offsets, steps }
}

/// What observation entry `i` of a walker with `joints` joints means.
fn entry_name(i: usize, joints: usize) -> String {
    const HEAD: [&str; 8] = ["dz", "sin heading", "cos heading", "0.3 vx", "0.3 vy", "0.3 vz", "roll", "pitch"];
    match i {
        0..8 => HEAD[i].to_string(),
        _ if i < 8 + 2 * joints => {
            format!("joint {} {}", (i - 8) / 2, if i.is_multiple_of(2) { "position" } else { "speed" })
        }
        _ => format!("foot {} contact", i - 8 - 2 * joints),
    }
}

fn main() {
    let path = std::env::args().skip(1).find(|a| !a.starts_with('-')).expect("usage: trajectory_replay FILE");
    let recording = read(&path);
    let joints = recording.description.power_coefs.len();
    let mut env = Walker::new(recording.description, MAX_EPISODE_STEPS);
    let mut obs = vec![0.0f32; env.spec().obs_dim];
    env.reset_to_pose(&recording.offsets, &mut obs).expect("a walker resets");
    let mut differences: Vec<Vec<f32>> = Vec::new();
    let mut ended = None;
    for (t, recorded) in recording.steps.iter().enumerate() {
        let step = env.step(&recorded.action, &mut obs).expect("a walker steps");
        let difference: Vec<f32> = obs.iter().zip(&recorded.obs).map(|(ours, theirs)| (ours - theirs).abs()).collect();
        if t < 5 {
            let show = |o: &[f32]| o.iter().map(|x| format!("{x:6.3}")).collect::<Vec<_>>().join(" ");
            let terms = env.reward_terms();
            let ours = [terms.alive, terms.progress, terms.electricity + terms.stall, terms.joints_at_limit];
            println!("step {:>2}, PyBullet: {}\n          ours:     {}", t + 1, show(&recorded.obs), show(&obs));
            println!(
                "          reward terms (alive, progress, electricity, joints at limit), PyBullet: {}, ours: {}",
                show(&recorded.terms),
                show(&ours.map(|x| x as f32))
            );
        }
        if t < 20 {
            let (worst, by) =
                difference.iter().enumerate().fold((0, 0.0f32), |best, (i, &d)| if d > best.1 { (i, d) } else { best });
            println!("step {:>2}: largest difference {by:.3} in {}", t + 1, entry_name(worst, joints));
        }
        differences.push(difference);
        if step.done() {
            ended = Some(t + 1);
            break;
        }
    }
    println!(
        "{}: PyBullet's episode lasted {} steps; replayed open loop on ours, {}",
        recording.description.name,
        recording.steps.len(),
        ended.map_or("it ran all of them".to_string(), |t| format!("it ended after {t}"))
    );
    for horizon in [10, 50] {
        let rows = &differences[..horizon.min(differences.len())];
        println!("mean absolute difference over the first {} steps:", rows.len());
        for i in 0..obs.len() {
            let mean = rows.iter().map(|row| row[i]).sum::<f32>() / rows.len() as f32;
            println!("  {:>2} {:<22} {mean:.3}", i, entry_name(i, joints));
        }
    }
}
