//! `recall table DIRS... [--finished] [--csv PATH] [--per-run PATH] [--markdown PATH]
//! [--last N | --epoch N] [--column NAME]`: the paper's table of maximum average test
//! returns (mean ± std over seeds, best per task version in bold) from run directories, or
//! of each run's last N epochs' mean or its value at epoch N, or of another progress column,
//! and each run's entry on its own line. Prints Markdown unless told to write files. The
//! maths is in `recall_lab::table`.

use std::io::Write;

use recall_lab::table::{ResultTable, RunStatistic};

use crate::cli::TableArgs;

pub fn run(args: TableArgs) -> anyhow::Result<()> {
    let (runs, column) = args.runs.read_with_column(&args.column)?;
    let statistic = match (args.last, args.epoch) {
        (Some(n), _) => RunStatistic::LastEpochs(n as usize),
        (None, Some(n)) => RunStatistic::AtEpoch(n),
        (None, None) => RunStatistic::BestEpoch,
    };
    let table = ResultTable::from_runs(&runs, &column, statistic)?;
    for dir in &table.without_value {
        eprintln!("left out {}: {}", dir.display(), statistic.left_out_because(&column));
    }
    if table.tasks.is_empty() {
        anyhow::bail!("none of the {} runs is in the table: {}", runs.len(), statistic.left_out_because(&column));
    }
    let files = [(&args.csv, table.csv()), (&args.per_run, table.per_run_csv()), (&args.markdown, table.markdown())];
    let mut wrote_any = false;
    for (path, text) in files {
        if let Some(path) = path {
            recall_lab::write_file(path, text)?;
            eprintln!("wrote {}", path.display());
            wrote_any = true;
        }
    }
    if !wrote_any {
        write!(std::io::stdout().lock(), "{}", table.markdown())?;
    }
    Ok(())
}
