//! `recall plot DIRS... --out PREFIX [--finished] [--column NAME] [--seeds]`: learning
//! curves of run directories, one panel per task version and one line per algorithm
//! (mean ± std over seeds, and each seed's own with `--seeds`), as `PREFIX.png` and
//! `PREFIX.svg`. Runs logged before the column existed are left out, and named. The
//! figure is drawn by `recall_lab::plot`.

use recall_lab::curves::learning_curves;
use recall_lab::plot::LearningCurves;

use crate::cli::PlotArgs;

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    let (runs, column) = args.runs.read_with_column(&args.column)?;
    let curves = learning_curves(&runs, &column)?;
    if curves.is_empty() {
        anyhow::bail!("none of the {} runs has a value in {column} yet", runs.len());
    }
    for path in LearningCurves::new(&curves, &column).each_seed(args.seeds).save(&args.out)? {
        println!("wrote {}", path.display());
    }
    Ok(())
}
