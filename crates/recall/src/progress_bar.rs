//! The progress bars of long commands, drawn alike: the time so far, a bar, then what the
//! command counts. Without a terminal indicatif hides them.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` steps; `counts` is the rest of its indicatif template, e.g.
/// `"{pos}/{len} runs  eta {eta}"`.
pub fn progress_bar(len: u64, counts: &str) -> ProgressBar {
    let template = format!("{{elapsed_precise}} [{{bar:30}}] {counts}");
    let style = ProgressStyle::with_template(&template).expect("a valid template").progress_chars("=> ");
    ProgressBar::new(len).with_style(style)
}
