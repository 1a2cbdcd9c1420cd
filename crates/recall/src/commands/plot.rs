//! `recall plot DIRS... --out PREFIX [--column NAME] [--seeds]`: learning curves of run
//! directories, one panel per task version and one line per algorithm (mean ± std over
//! seeds, and each seed's own with `--seeds`), as `PREFIX.png` and `PREFIX.svg`. The figure is drawn by `recall_lab::plot`.

use recall_lab::curves::{learning_curves, resolve_column};
use recall_lab::plot::LearningCurves;
use recall_lab::runs::read_runs;

use crate::cli::PlotArgs;

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    let runs = read_runs(&args.dirs)?;
    let column = resolve_column(&runs, &args.column)?;
    let curves = learning_curves(&runs, &column)?;
    if curves.is_empty() {
        anyhow::bail!("none of the {} runs has a value in {column} yet", runs.len());
    }
    for path in LearningCurves::new(&curves, &column).each_seed(args.seeds).save(&args.out)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}
