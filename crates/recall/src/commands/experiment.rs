//! `recall experiment GRID [--jobs N] [--out DIR] [--dry-run]`: every run of a grid file
//! (`configs/experiments/`), each a child `recall train`, `N` at a time, with a progress
//! bar over the whole grid. Finished runs are skipped, so running it again after a kill
//! continues the grid. A grid with an `[eval]` table evaluates each run once trained (and
//! finished runs not yet evaluated). The logic is in `recall_lab::{grid, runner}`.

use std::collections::BTreeSet;
use std::io::Write;
use std::time::Duration;

use anyhow::Context;
use recall_lab::grid;
use recall_lab::runner::{self, RunEvent};

use crate::cli::ExperimentArgs;
use crate::progress_bar::progress_bar;

pub fn run(args: ExperimentArgs) -> anyhow::Result<()> {
    if args.jobs == 0 {
        anyhow::bail!("--jobs must be at least 1");
    }
    let plans = grid::load(&args.grid)?;
    let out = args.out.clone().unwrap_or_else(|| runner::default_out_dir(&args.grid));
    let state = runner::state(&plans, &out)?;
    eprintln!(
        "{}: {} runs, {} finished, {} to run ({} at a time); run directories in {}",
        args.grid.display(),
        plans.len(),
        state.finished.len(),
        state.to_run.len(),
        args.jobs,
        out.display()
    );
    for (plan, difference) in &state.other_dynamics {
        eprintln!(
            "warning: {} was made on other dynamics of {} than this build computes ({difference}): the task's \
             model, reward or sensor model changed since, or this CPU computes them differently. It stays \
             finished; delete it to run it again.",
            out.join(&plan.name).display(),
            plan.config.task
        );
    }
    if !state.to_evaluate.is_empty() && !args.dry_run {
        eprintln!("{} finished runs have no stored evaluations yet; evaluating them", state.to_evaluate.len());
        for plan in &state.to_evaluate {
            runner::evaluate(plan, &out).map_err(|e| anyhow::anyhow!("evaluating {}: {e}", plan.name))?;
        }
    }
    if args.dry_run {
        let mut stdout = std::io::stdout().lock();
        for plan in &plans {
            let status = if state.finished.iter().any(|p| p.name == plan.name) { "finished" } else { "to run" };
            let command: Vec<String> = plan.train_args(&out).iter().map(|arg| shell_quoted(arg)).collect();
            writeln!(stdout, "{status}\t{}\trecall {}", plan.name, command.join(" "))?;
        }
        return Ok(());
    }
    let ran_now = if state.to_run.is_empty() {
        0
    } else {
        let program = std::env::current_exe().context("finding the recall executable to run the grid with")?;
        let outcome =
            run_with_progress_bar(&state.to_run, plans.len(), state.finished.len(), &out, &program, args.jobs);
        if !outcome.failed.is_empty() {
            let failures: Vec<String> =
                outcome.failed.iter().map(|(name, reason)| format!("{name}: {reason}")).collect();
            anyhow::bail!(
                "{} of {} runs failed (run the grid again to retry them):\n  {}",
                failures.len(),
                state.to_run.len(),
                failures.join("\n  ")
            );
        }
        outcome.finished
    };
    println!(
        "grid finished: {} runs in {dir}, {ran_now} of them run now; read them with `recall table {dir}` and \
         `recall plot {dir} --out {dir}/curves`",
        plans.len(),
        dir = out.display()
    );
    Ok(())
}

fn run_with_progress_bar(
    to_run: &[&grid::RunPlan],
    total: usize,
    finished: usize,
    out: &std::path::Path,
    program: &std::path::Path,
    jobs: usize,
) -> runner::GridOutcome {
    let bar = progress_bar(total as u64, "{pos}/{len} runs  eta {eta}  {msg}");
    bar.set_position(finished as u64);
    bar.enable_steady_tick(Duration::from_millis(500));
    // Without a terminal the bar is hidden, and each run's end is logged instead.
    let say = |line: String| if bar.is_hidden() { eprintln!("{line}") } else { bar.println(line) };
    let mut running = BTreeSet::new();
    let outcome = runner::run(to_run, out, program, jobs, |event| match event {
        RunEvent::Started(plan) => {
            running.insert(plan.name.clone());
            bar.set_message(format!("running {}", running.iter().cloned().collect::<Vec<_>>().join(", ")));
        }
        RunEvent::Finished { plan, seconds } => {
            running.remove(&plan.name);
            bar.inc(1);
            say(format!("finished {} in {seconds:.0} s", plan.name));
        }
        RunEvent::Failed { plan, reason } => {
            running.remove(&plan.name);
            bar.inc(1);
            say(format!("FAILED {}: {reason}", plan.name));
        }
    });
    bar.finish_and_clear();
    outcome
}

/// An argument as a shell reads it back: in single quotes unless it is plain.
fn shell_quoted(arg: &str) -> String {
    let plain = |c: char| c.is_ascii_alphanumeric() || "-_./=,:+".contains(c);
    if arg.chars().all(plain) { arg.to_string() } else { format!("'{}'", arg.replace('\'', "'\\''")) }
}
