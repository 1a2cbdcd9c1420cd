//! `recall table DIRS... [--finished] [--csv PATH] [--markdown PATH] [--last N]`: the
//! paper's table of maximum average test returns (mean ± std over seeds, best per task
//! version in bold) from run directories, or of each run's last N epochs' mean. Prints
//! Markdown unless told to write files. The maths is in `recall_lab::table`.

use std::io::Write;

use recall_lab::table::{ResultTable, RunStatistic};

use crate::cli::TableArgs;

pub fn run(args: TableArgs) -> anyhow::Result<()> {
    let runs = args.runs.read()?;
    let statistic = args.last.map_or(RunStatistic::BestEpoch, |n| RunStatistic::LastEpochs(n as usize));
    let table = ResultTable::from_runs(&runs, statistic)?;
    for dir in &table.without_test_return {
        eprintln!("left out {}: no epoch has a test return yet", dir.display());
    }
    if table.tasks.is_empty() {
        anyhow::bail!("none of the {} runs has a test return yet", runs.len());
    }
    if let Some(path) = &args.csv {
        std::fs::write(path, table.csv())?;
        eprintln!("wrote {}", path.display());
    }
    match &args.markdown {
        Some(path) => {
            std::fs::write(path, table.markdown())?;
            eprintln!("wrote {}", path.display());
        }
        None if args.csv.is_none() => write!(std::io::stdout().lock(), "{}", table.markdown())?,
        None => {}
    }
    Ok(())
}
