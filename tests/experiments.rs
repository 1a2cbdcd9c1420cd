//! The paper's evaluations through the `recall` binary as a user runs them: a tiny grid
//! (`configs/experiments/ci-tiny.toml`) run, resumed, tabled, plotted and cross-evaluated;
//! and the table of hand-made progress files against numbers computed by hand.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

use serde_json::Value;

const CI_GRID: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/experiments/ci-tiny.toml");

fn recall(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_recall")).args(args).current_dir(dir).output().expect("recall runs")
}

fn succeeded(output: &Output) -> (String, String) {
    let (stdout, stderr) =
        (String::from_utf8_lossy(&output.stdout).into_owned(), String::from_utf8_lossy(&output.stderr).into_owned());
    assert!(output.status.success(), "recall failed:\n{stdout}\n{stderr}");
    (stdout, stderr)
}

fn failed(output: &Output) -> String {
    assert!(!output.status.success(), "recall should have failed");
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Width and height from a PNG's header, after checking its signature.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{} is a PNG", path.display());
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    assert!(bytes.len() > 10_000, "{} has a drawing in it, not just a header", path.display());
    (be(16), be(20))
}

fn modified(path: &Path) -> SystemTime {
    std::fs::metadata(path).and_then(|m| m.modified()).unwrap()
}

const RUNS: [&str; 8] = [
    "TD3_Pendulum_MDP_s0",
    "LSTM-TD3_5_Pendulum_MDP_s0",
    "TD3_Pendulum_POMDP-FLK_0.2_s0",
    "LSTM-TD3_5_Pendulum_POMDP-FLK_0.2_s0",
    "TD3_Pendulum_MDP_s1",
    "LSTM-TD3_5_Pendulum_MDP_s1",
    "TD3_Pendulum_POMDP-FLK_0.2_s1",
    "LSTM-TD3_5_Pendulum_POMDP-FLK_0.2_s1",
];

#[test]
fn a_tiny_grid_runs_resumes_and_gives_a_table_plots_and_evaluations() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let grid = dir.join("grid");
    let grid_arg = grid.to_str().unwrap();
    let (_, stderr) = succeeded(&recall(&["experiment", CI_GRID, "--jobs", "2", "--out", grid_arg], dir));
    assert!(stderr.contains("8 runs, 0 finished, 8 to run"), "{stderr}");
    for run in RUNS {
        let run_dir = grid.join(run);
        assert!(run_dir.join("done").is_file() && run_dir.join("train.log").is_file(), "{run} finished");
        assert!(run_dir.join("eval.jsonl").is_file(), "{run} was evaluated as the grid's [eval] asks");
        assert_eq!(std::fs::read_to_string(run_dir.join("progress.txt")).unwrap().lines().count(), 4, "3 epochs");
    }

    // Resuming runs only what is missing: a run without its marker and a deleted run.
    let untouched: Vec<(PathBuf, SystemTime)> =
        RUNS[2..].iter().map(|r| grid.join(r).join("progress.txt")).map(|p| (p.clone(), modified(&p))).collect();
    std::fs::remove_file(grid.join(RUNS[0]).join("done")).unwrap();
    std::fs::remove_dir_all(grid.join(RUNS[1])).unwrap();
    let (_, stderr) = succeeded(&recall(&["experiment", CI_GRID, "--jobs", "2", "--out", grid_arg], dir));
    assert!(stderr.contains("8 runs, 6 finished, 2 to run"), "{stderr}");
    assert!(RUNS[..2].iter().all(|r| grid.join(r).join("done").is_file()));
    // A finished run without its stored evaluations is evaluated, not trained again.
    std::fs::remove_file(grid.join(RUNS[3]).join("eval.jsonl")).unwrap();
    let (_, stderr) = succeeded(&recall(&["experiment", CI_GRID, "--out", grid_arg], dir));
    assert!(
        stderr.contains("8 runs, 8 finished, 0 to run") && stderr.contains("1 finished runs have no stored"),
        "{stderr}"
    );
    assert!(grid.join(RUNS[3]).join("eval.jsonl").is_file());
    for (path, time) in untouched {
        assert_eq!(modified(&path), time, "{} was not run again", path.display());
    }
    let (stdout, _) = succeeded(&recall(&["experiment", CI_GRID, "--out", grid_arg, "--dry-run"], dir));
    assert_eq!(stdout.lines().filter(|l| l.starts_with("finished\t")).count(), 8, "{stdout}");

    // A finished run whose config the grid no longer asks for is an error naming the key.
    let changed = std::fs::read_to_string(CI_GRID)
        .unwrap()
        .replace("../algos/", &format!("{}/../../configs/algos/", env!("CARGO_MANIFEST_DIR")))
        .replace("train.total_steps = 600", "train.total_steps = 400");
    std::fs::write(dir.join("changed.toml"), changed).unwrap();
    let error = failed(&recall(&["experiment", "changed.toml", "--out", grid_arg, "--dry-run"], dir));
    assert!(error.contains("differs from the grid's in `train.total_steps`"), "{error}");

    // A finished run made on other dynamics of its task, as its signature tells, is named
    // with where the signatures part, and kept.
    let config_json = grid.join(RUNS[2]).join("config.json");
    let kept = std::fs::read_to_string(&config_json).unwrap();
    let mut config: serde_json::Value = serde_json::from_str(&kept).unwrap();
    let first = &mut config["task_signature"][0];
    *first = serde_json::json!(first.as_f64().unwrap() * 1.01 - 0.1);
    std::fs::write(&config_json, config.to_string()).unwrap();
    let (stdout, stderr) = succeeded(&recall(&["experiment", CI_GRID, "--out", grid_arg, "--dry-run"], dir));
    assert!(stderr.contains("8 runs, 8 finished, 0 to run"), "{stderr}");
    let warning = stderr.lines().find(|l| l.starts_with("warning: ")).unwrap_or_else(|| panic!("{stderr}"));
    assert!(warning.contains(RUNS[2]) && warning.contains("other dynamics of Pendulum/"), "{warning}");
    assert!(warning.contains("step 1's reward was"), "{warning}");
    assert_eq!(stderr.matches("warning: ").count(), 1, "{stderr}");
    assert_eq!(stdout.lines().filter(|l| l.starts_with("finished\t")).count(), 8, "{stdout}");
    std::fs::write(&config_json, kept).unwrap();

    // The table: one row per sensor model, one column per algorithm, two seeds each.
    succeeded(&recall(&["table", grid_arg, "--csv", "table.csv", "--markdown", "table.md"], dir));
    let markdown = std::fs::read_to_string(dir.join("table.md")).unwrap();
    assert!(markdown.contains("over 2 seeds"), "{markdown}");
    assert!(markdown.contains("| task | LSTM-TD3(5) | TD3 |"), "{markdown}");
    for task in ["Pendulum/MDP", "Pendulum/POMDP-FLK(0.2)"] {
        let row =
            markdown.lines().find(|l| l.starts_with(&format!("| {task} |"))).unwrap_or_else(|| panic!("{markdown}"));
        assert_eq!(row.matches('±').count(), 2, "{row}");
        assert_eq!(row.matches("**").count(), 2, "one best per task version: {row}");
    }
    let error = failed(&recall(&["table", grid_arg, "--csv", "no-such-folder/table.csv"], dir));
    assert!(error.contains("cannot write no-such-folder/table.csv: "), "the file is named: {error}");
    let csv = std::fs::read_to_string(dir.join("table.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let cells: Vec<(&str, &str, &str)> = rows.iter().map(|r| (r[0], r[1], r[2])).collect();
    assert_eq!(
        cells,
        [
            ("Pendulum/MDP", "LSTM-TD3(5)", "2"),
            ("Pendulum/MDP", "TD3", "2"),
            ("Pendulum/POMDP-FLK(0.2)", "LSTM-TD3(5)", "2"),
            ("Pendulum/POMDP-FLK(0.2)", "TD3", "2"),
        ]
    );

    // Learning curves, and the extracted memory of the actor.
    let (stdout, _) = succeeded(&recall(&["plot", grid_arg, "--out", "figures/curves"], dir));
    assert!(stdout.contains("curves.png") && stdout.contains("curves.svg"), "{stdout}");
    let (width, height) = png_size(&dir.join("figures/curves.png"));
    assert!(width >= 800 && height >= 400, "two panels side by side: {width}x{height}");
    let svg = std::fs::read_to_string(dir.join("figures/curves.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("Pendulum/POMDP-FLK(0.2)") && svg.contains("LSTM-TD3(5)"));
    // With --seeds, one more line per run (8 runs) beside the means.
    succeeded(&recall(&["plot", grid_arg, "--out", "figures/seeds", "--seeds"], dir));
    let lines = |svg: &str| svg.matches("<polyline").count();
    let with_seeds = std::fs::read_to_string(dir.join("figures/seeds.svg")).unwrap();
    assert_eq!(lines(&with_seeds), lines(&svg) + 8, "one line per seed");
    assert!(with_seeds.contains("thin lines: each seed"));
    succeeded(&recall(&["plot", grid_arg, "--out", "memory", "--column", "ActExtractedMemory"], dir));
    assert!(std::fs::read_to_string(dir.join("memory.svg")).unwrap().contains("AverageActExtractedMemory"));
    let error = failed(&recall(&["plot", grid_arg, "--out", "x", "--column", "Nope"], dir));
    assert!(error.contains("no progress column `Nope`"), "{error}");

    // Cross-evaluation on both sensor models with two history lengths: TD3 reads no
    // history, so it is evaluated with its own only.
    let eval = [
        "eval",
        grid_arg,
        "--tasks",
        "MDP,POMDP-FLK(0.2)",
        "--history-lengths",
        "0,5",
        "--episodes",
        "1",
        "--json",
        "--out",
        "eval",
    ];
    let (stdout, stderr) = succeeded(&recall(&eval, dir));
    let lines: Vec<Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4 * 2 * 2 + 4 * 2, "LSTM-TD3 runs × 2 tasks × 2 lengths, TD3 runs × 2 tasks");
    assert!(lines.iter().all(|l| l["returns"].as_array().unwrap().len() == 1 && l["mean"].is_number()));
    assert!(stderr.contains("reads no history"), "{stderr}");
    assert_eq!(std::fs::read_to_string(dir.join("eval.csv")).unwrap().lines().count(), 1 + lines.len());
    for figure in ["eval-sensors.png", "eval-history.png"] {
        png_size(&dir.join(figure));
    }

    // Without `--json`: first the mean over the two seeds of each combination, then each run.
    let (stdout, _) = succeeded(&recall(&["eval", grid_arg, "--tasks", "MDP", "--episodes", "1"], dir));
    let over_seeds: Vec<Vec<&str>> = stdout
        .lines()
        .take_while(|line| !line.is_empty())
        .skip(2)
        .map(|row| row.split('|').map(str::trim).collect())
        .collect();
    assert_eq!(over_seeds.len(), 4, "2 algorithms × 2 trained-on task versions: {stdout}");
    assert!(over_seeds.iter().all(|row| row[4] == "Pendulum/MDP" && row[6] == "2"), "2 runs each: {stdout}");

    // A checkpoint outside its run directory has no config to rebuild the agent from.
    std::fs::copy(grid.join(RUNS[1]).join("checkpoints/latest.safetensors"), dir.join("stray.safetensors")).unwrap();
    let error = failed(&recall(&["eval", "stray.safetensors", "--task", "MDP"], dir));
    assert!(error.contains("stray.safetensors is not in a run directory's checkpoints/ folder"), "{error}");

    // One checkpoint on a sensor model with another observation size cannot be evaluated.
    let checkpoint = grid.join(RUNS[1]).join("checkpoints/latest.safetensors");
    let error = failed(&recall(&["eval", checkpoint.to_str().unwrap(), "--task", "POMDP-RV"], dir));
    assert!(error.contains("observation and action sizes") && error.contains("nothing to evaluate"), "{error}");

    // The evaluations the grid stored are these, and draw the same figures without a checkpoint.
    for run in RUNS {
        std::fs::remove_dir_all(grid.join(run).join("checkpoints")).unwrap();
    }
    let (stdout, _) = succeeded(&recall(&["eval", grid_arg, "--stored", "--json", "--out", "stored"], dir));
    let stored: Vec<Value> = stdout.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let key =
        |l: &Value| format!("{} {} {} {} {}", l["run_dir"], l["task"], l["history_length"], l["returns"], l["mean"]);
    let (mut fresh, mut stored): (Vec<String>, Vec<String>) =
        (lines.iter().map(key).collect(), stored.iter().map(key).collect());
    fresh.sort();
    stored.sort();
    assert_eq!(stored, fresh);
    for figure in ["stored-sensors.png", "stored-history.png"] {
        png_size(&dir.join(figure));
    }
    let error = failed(&recall(&["eval", grid_arg, "--stored", "--tasks", "MDP"], dir));
    assert!(error.contains("cannot be used with"), "{error}");
    let error = failed(&recall(&["eval", grid_arg, "--stored", "--out", "table.md/stored"], dir));
    assert!(error.contains("cannot create table.md: "), "the file in the way is named: {error}");
}

/// A run directory with a `config.json` and a progress table of (steps, test return) rows.
fn hand_made_run(dir: &Path, exp_name: &str, task: &str, seed: u64, returns: &[&str]) {
    std::fs::create_dir_all(dir).unwrap();
    let config = serde_json::json!({ "exp_name": exp_name, "task": task, "seed": seed });
    std::fs::write(dir.join("config.json"), config.to_string()).unwrap();
    let mut progress = String::from("Epoch\tAverageTestEpRet\tTotalEnvInteracts\n");
    for (i, ret) in returns.iter().enumerate() {
        progress += &format!("{}\t{ret}\t{}\n", i + 1, (i + 1) * 1000);
    }
    std::fs::write(dir.join("progress.txt"), progress).unwrap();
}

#[test]
fn the_table_of_hand_made_runs_has_the_hand_computed_numbers() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let runs = dir.join("runs");
    hand_made_run(&runs.join("a/td3-mdp-0"), "TD3", "Pendulum/MDP", 0, &["-300", "-120", "-200"]);
    hand_made_run(&runs.join("a/td3-mdp-1"), "TD3", "Pendulum/MDP", 1, &["-80", "-90"]);
    hand_made_run(&runs.join("b/lstm-mdp-0"), "LSTM-TD3(5)", "Pendulum/MDP", 0, &["-90", "nan"]);
    hand_made_run(&runs.join("b/lstm-mdp-1"), "LSTM-TD3(5)", "Pendulum/MDP", 1, &["-100", "-70"]);
    hand_made_run(&runs.join("b/lstm-mdp-2"), "LSTM-TD3(5)", "Pendulum/MDP", 2, &["-50"]);
    hand_made_run(&runs.join("b/td3-flk-0"), "TD3", "Pendulum/POMDP-FLK(0.2)", 0, &["-400"]);
    hand_made_run(&runs.join("b/lstm-flk-0"), "LSTM-TD3(5)", "Pendulum/POMDP-FLK(0.2)", 0, &["-150"]);
    hand_made_run(&runs.join("b/lstm-flk-1"), "LSTM-TD3(5)", "Pendulum/POMDP-FLK(0.2)", 1, &["-300", "-250"]);
    // A run directory named twice (itself and through its parent) counts once.
    let (stdout, _) = succeeded(&recall(&["table", "runs", "runs/a/td3-mdp-0"], dir));
    // TD3 on MDP: maxima -120 and -80, mean -100, population std 20.
    // LSTM-TD3(5) on MDP: maxima -90, -70, -50, mean -70, std sqrt(800/3) = 16.33.
    // FLK: TD3 -400 (one seed, std 0); LSTM-TD3(5) -150 and -250, mean -200, std 50.
    assert!(stdout.contains("over 1 to 3 seeds"), "{stdout}");
    assert!(stdout.contains("| task | LSTM-TD3(5) | TD3 |\n| --- | --- | --- |\n"), "{stdout}");
    assert!(stdout.contains("| Pendulum/MDP | **-70.0 ± 16.3** | -100.0 ± 20.0 |\n"), "{stdout}");
    assert!(stdout.contains("| Pendulum/POMDP-FLK(0.2) | **-200.0 ± 50.0** | -400.0 ± 0.0 |\n"), "{stdout}");
    // A run that stops short of its total steps is named; one that reaches them is not.
    let with_total = |run: &str, total: u64| {
        let config = serde_json::json!({ "exp_name": "LSTM-TD3(5)", "task": "Pendulum/POMDP-FLK(0.2)", "train": { "total_steps": total } });
        std::fs::write(runs.join(run).join("config.json"), config.to_string()).unwrap();
    };
    with_total("b/lstm-flk-0", 3000);
    with_total("b/lstm-flk-1", 2000);
    let (_, stderr) = succeeded(&recall(&["table", "runs"], dir));
    assert!(stderr.contains("note: 1 runs end before their train.total_steps"), "{stderr}");
    assert!(stderr.contains("lstm-flk-0") && !stderr.contains("lstm-flk-1"), "{stderr}");
    // --finished leaves it out: LSTM-TD3(5) on FLK is then lstm-flk-1's -250 alone.
    let (stdout, stderr) = succeeded(&recall(&["table", "runs", "--finished"], dir));
    assert!(stderr.contains("left out 1 runs that end before their train.total_steps: runs/b/lstm-flk-0"), "{stderr}");
    assert!(stdout.contains("| Pendulum/POMDP-FLK(0.2) | **-250.0 ± 0.0** | -400.0 ± 0.0 |\n"), "{stdout}");
    std::fs::write(runs.join("b/lstm-flk-0/done"), "finished in 1.0 s\n").unwrap();
    let (stdout, stderr) = succeeded(&recall(&["table", "runs", "--finished"], dir));
    assert!(!stderr.contains("left out"), "a run its grid marked done is finished: {stderr}");
    assert!(stdout.contains("| Pendulum/POMDP-FLK(0.2) | **-200.0 ± 50.0** |"), "{stdout}");

    // The last two epochs instead of the best. TD3 on MDP: (-120 - 200) / 2 and (-80 - 90) / 2,
    // mean -122.5, std 37.5. LSTM-TD3(5): -90 (its nan epoch is skipped), -85 and -50, mean
    // -75, std sqrt(950/3) = 17.8.
    let (stdout, _) = succeeded(&recall(&["table", "runs", "--last", "2"], dir));
    assert!(stdout.starts_with("Average test return over the last 2 epochs"), "{stdout}");
    assert!(stdout.contains("| Pendulum/MDP | **-75.0 ± 17.8** | -122.5 ± 37.5 |\n"), "{stdout}");
    assert!(failed(&recall(&["table", "runs", "--last", "0"], dir)).contains("--last"));
    // One epoch: each run's second epoch. TD3 on MDP: -120 and -90, mean -105, std 15.
    // LSTM-TD3(5): -70 alone (lstm-mdp-0's second epoch is nan, lstm-mdp-2 has one epoch).
    let (stdout, stderr) = succeeded(&recall(&["table", "runs", "--epoch", "2"], dir));
    assert!(stdout.starts_with("Average test return at epoch 2 (each run's AverageTestEpRet at epoch 2"), "{stdout}");
    assert!(stdout.contains("| Pendulum/MDP | **-70.0 ± 0.0** | -105.0 ± 15.0 |\n"), "{stdout}");
    assert!(stdout.contains("| Pendulum/POMDP-FLK(0.2) | **-250.0 ± 0.0** | – |\n"), "{stdout}");
    for run in ["b/lstm-mdp-0", "b/lstm-mdp-2", "b/td3-flk-0", "b/lstm-flk-0"] {
        let line = format!("left out runs/{run}: no value in AverageTestEpRet at epoch 2");
        assert!(stderr.contains(&line), "{stderr}");
    }
    let error = failed(&recall(&["table", "runs", "--epoch", "9"], dir));
    assert!(error.contains("none of the 8 runs is in the table: no value in AverageTestEpRet at epoch 9"), "{error}");
    assert!(failed(&recall(&["table", "runs", "--epoch", "2", "--last", "2"], dir)).contains("cannot be used with"));
    // Another column: each run's most steps. TD3 on MDP: 3000 and 2000; LSTM-TD3(5): 2000
    // (its nan epoch has steps), 2000 and 1000, mean 1666.7, std 471.4.
    let (stdout, _) = succeeded(&recall(&["table", "runs", "--column", "TotalEnvInteracts"], dir));
    assert!(stdout.starts_with("Maximum TotalEnvInteracts (the maximum over epochs of TotalEnvInteracts)"), "{stdout}");
    assert!(stdout.contains("| Pendulum/MDP | 1666.7 ± 471.4 | **2500.0 ± 500.0** |\n"), "{stdout}");
    let error = failed(&recall(&["table", "runs", "--column", "Distance"], dir));
    assert!(error.contains("no progress column `Distance` (nor `AverageDistance`)"), "{error}");
    succeeded(&recall(&["table", "runs", "--csv", "table.csv"], dir));
    let csv = std::fs::read_to_string(dir.join("table.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "task,algorithm,runs,mean,std,best,statistic");
    assert!(lines[1].starts_with("Pendulum/MDP,LSTM-TD3(5),3,-70,16.329931618554"), "{csv}");
    assert!(lines[1].ends_with(",true,best_epoch"), "{csv}");
    assert_eq!(
        lines[2..],
        [
            "Pendulum/MDP,TD3,2,-100,20,false,best_epoch",
            "Pendulum/POMDP-FLK(0.2),LSTM-TD3(5),2,-200,50,true,best_epoch",
            "Pendulum/POMDP-FLK(0.2),TD3,1,-400,0,false,best_epoch"
        ]
    );
    let (stdout, _) = succeeded(&recall(&["table", "runs", "--last", "2", "--per-run", "per-run.csv"], dir));
    assert!(stdout.is_empty(), "a written file replaces the printed table: {stdout}");
    let per_run = std::fs::read_to_string(dir.join("per-run.csv")).unwrap();
    let lines: Vec<&str> = per_run.lines().collect();
    assert_eq!(lines[0], "task,algorithm,run,value,statistic");
    let td3_mdp: Vec<&str> = lines.iter().copied().filter(|l| l.starts_with("Pendulum/MDP,TD3,")).collect();
    assert_eq!(td3_mdp.len(), 2, "{per_run}");
    assert!(
        td3_mdp.iter().all(|l| l.ends_with(",-160,last_2_epochs") || l.ends_with(",-85,last_2_epochs")),
        "{per_run}"
    );

    std::fs::create_dir_all(dir.join("empty")).unwrap();
    let error = failed(&recall(&["table", "empty"], dir));
    assert!(error.contains("no run directory (a directory with progress.txt) under empty"), "{error}");
    std::fs::remove_file(runs.join("a/td3-mdp-1/config.json")).unwrap();
    let error = failed(&recall(&["table", "runs"], dir));
    assert!(error.contains("td3-mdp-1/config.json"), "{error}");
}

#[test]
fn a_plot_leaves_out_and_names_the_runs_logged_without_its_column_or_still_going() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    hand_made_run(&dir.join("runs/older"), "TD3", "Pendulum/MDP", 0, &["-300", "-200"]);
    hand_made_run(&dir.join("runs/newer"), "TD3", "Pendulum/MDP", 1, &["-250"]);
    let progress =
        "Epoch\tAverageTestEpRet\tTotalEnvInteracts\tActSaturation\n1\t-250\t1000\t0.5\n2\t-150\t2000\t0.25\n";
    std::fs::write(dir.join("runs/newer/progress.txt"), progress).unwrap();
    let (stdout, stderr) =
        succeeded(&recall(&["plot", "runs", "--out", "saturation", "--column", "ActSaturation"], dir));
    assert!(stderr.contains("left out 1 runs logged without ActSaturation: runs/older"), "{stderr}");
    assert!(stdout.contains("saturation.svg"), "{stdout}");
    let svg = std::fs::read_to_string(dir.join("saturation.svg")).unwrap();
    assert!(svg.contains("ActSaturation"), "the axis names the column");
    let still_going =
        serde_json::json!({ "exp_name": "TD3", "task": "Pendulum/MDP", "train": { "total_steps": 5000 } });
    std::fs::write(dir.join("runs/newer/config.json"), still_going.to_string()).unwrap();
    let (_, stderr) = succeeded(&recall(&["plot", "runs", "--out", "finished", "--finished"], dir));
    assert!(stderr.contains("left out 1 runs that end before their train.total_steps: runs/newer"), "{stderr}");
}
