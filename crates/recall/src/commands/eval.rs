//! `recall eval PATHS... [--task T,...] [--history-length L,...] [--episodes K] [--seed S]
//! [--json] [--out PREFIX]`: deterministic test episodes of trained agents on other sensor
//! models (cross-evaluation) and with other history lengths, every run × task × history
//! length. Combinations an agent cannot run (another observation size, or a history
//! length for a network without a memory) are skipped with the reason. Prints the mean
//! over seeds of every combination, then every run's own. With `--out` it writes the
//! evaluations as CSV and draws the paper's Fig. 6 and Fig. 7 from them. `recall eval
//! PATHS... --stored` does the same with the evaluations a grid's `[eval]` stored in its
//! run directories, running none. The logic is in `recall_lab::eval`.

use std::io::Write;
use std::path::Path;

use anyhow::Context;
use recall_env::TaskId;
use recall_lab::eval::{
    EvalSummary, EvalTask, Evaluation, TrainedAgent, evaluations_csv, find_trained_runs, read_stored, summarize,
};
use recall_lab::plot::{CrossEvaluation, HistoryEvaluation};

use crate::cli::EvalArgs;
use crate::progress_bar::progress_bar;

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let evaluations = if args.stored { read_stored(&args.paths)? } else { evaluate(&args)? };
    // Files first: a reader that closes standard output early (`| head`) loses nothing.
    if let Some(prefix) = &args.out {
        write_outputs(&evaluations, prefix)?;
    }
    let mut out = std::io::stdout().lock();
    if args.json {
        for evaluation in &evaluations {
            writeln!(out, "{}", serde_json::to_string(evaluation)?)?;
        }
    } else {
        write!(out, "{}", over_seeds_markdown(&summarize(&evaluations)))?;
        writeln!(out)?;
        write!(out, "{}", markdown(&evaluations))?;
    }
    Ok(())
}

/// Every run × task × history length asked for, skipping with the reason what a run cannot do.
fn evaluate(args: &EvalArgs) -> anyhow::Result<Vec<Evaluation>> {
    if args.episodes == 0 {
        anyhow::bail!("--episodes must be at least 1");
    }
    let targets: Vec<EvalTask> = args.tasks.iter().map(|t| t.parse()).collect::<Result<_, _>>()?;
    let agents: Vec<TrainedAgent> =
        find_trained_runs(&args.paths)?.iter().map(|p| TrainedAgent::load(p)).collect::<Result<_, _>>()?;
    let mut jobs: Vec<(&TrainedAgent, TaskId, usize)> = Vec::new();
    for agent in &agents {
        let (runnable, skipped) = agent.combinations(&targets, &args.history_lengths);
        skipped.iter().for_each(|line| eprintln!("{line}"));
        jobs.extend(runnable.into_iter().map(|(task, length)| (agent, task, length)));
    }
    if jobs.is_empty() {
        anyhow::bail!("nothing to evaluate: every combination of run, task and history length was skipped");
    }
    let bar = progress_bar(jobs.len() as u64, "{pos}/{len} evaluations");
    let mut evaluations = Vec::new();
    for (agent, task, length) in jobs {
        evaluations.push(agent.evaluate(&task, length, args.episodes, args.seed)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(evaluations)
}

/// The table a paper shows: each combination's return, mean ± std over the runs (seeds)
/// of the mean over their episodes.
fn over_seeds_markdown(summaries: &[EvalSummary]) -> String {
    let mut out =
        "| algorithm | trained on | l trained | evaluated on | l evaluated | runs | return (mean ± std over runs) |\n"
            .to_string();
    out += "| --- | --- | --- | --- | --- | --- | --- |\n";
    for s in summaries {
        out += &format!(
            "| {} | {} | {} | {} | {} | {} | {:.1} ± {:.1} |\n",
            s.algorithm, s.trained_task, s.trained_history_length, s.task, s.history_length, s.runs, s.mean, s.std
        );
    }
    out
}

fn markdown(evaluations: &[Evaluation]) -> String {
    let mut out =
        "| run | algorithm | trained on | l trained | evaluated on | l evaluated | episodes | return (mean ± std over episodes) |\n"
            .to_string();
    out += "| --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for e in evaluations {
        out += &format!(
            "| {} | {} | {} | {} | {} | {} | {} | {:.1} ± {:.1} |\n",
            e.run_dir.display(),
            e.algorithm,
            e.trained_task,
            e.trained_history_length,
            e.task,
            e.history_length,
            e.returns.len(),
            e.mean,
            e.std
        );
    }
    out
}

/// `<prefix>.csv`, and the figures that have something to compare.
fn write_outputs(evaluations: &[Evaluation], prefix: &Path) -> anyhow::Result<()> {
    let with_suffix = |suffix: &str| {
        let mut name = prefix.as_os_str().to_os_string();
        name.push(suffix);
        std::path::PathBuf::from(name)
    };
    if let Some(parent) = prefix.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).with_context(|| format!("cannot create {}", parent.display()))?;
    }
    let csv = with_suffix(".csv");
    recall_lab::write_file(&csv, evaluations_csv(evaluations))?;
    let mut written = vec![csv];
    let summaries = summarize(evaluations);
    match CrossEvaluation::new(&summaries) {
        Some(figure) => written.extend(figure.save(&with_suffix("-sensors"))?),
        None => eprintln!("no cross-evaluation figure: no run was evaluated on two task versions"),
    }
    match HistoryEvaluation::new(&summaries) {
        Some(figure) => written.extend(figure.save(&with_suffix("-history"))?),
        None => eprintln!("no history-length figure: no run was evaluated with two history lengths"),
    }
    for path in written {
        eprintln!("wrote {}", path.display());
    }
    Ok(())
}
