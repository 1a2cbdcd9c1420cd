//! The evaluation figures of the paper, from [`EvalSummary`]s (mean ± std over seeds):
//!
//! - [`CrossEvaluation`] (Fig. 6): one panel per training task version; bars of the
//!   return on each evaluation task version, one bar per algorithm, with error bars; the
//!   bar evaluated where it was trained is outlined;
//! - [`HistoryEvaluation`] (Fig. 7): one panel per task version (trained and evaluated
//!   on it); return against the history length used at evaluation, one line per
//!   algorithm, a large marker at the history length it was trained with.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{
    Drawn, Figure, Header, Ticks, colour, distinct, font, light_lines, panel_chart, save, value_label, value_range,
};
use crate::LabError;
use crate::eval::EvalSummary;
use crate::runs::task_version_order;

/// The summaries a figure draws, its panels (training task versions) and its legend.
struct Panels<'a> {
    summaries: Vec<&'a EvalSummary>,
    tasks: Vec<String>,
    algorithms: Vec<String>,
}

impl<'a> Panels<'a> {
    fn new(summaries: Vec<&'a EvalSummary>) -> Self {
        let mut tasks = distinct(summaries.iter().map(|s| s.trained_task.clone()));
        tasks.sort_by_key(|t| task_version_order(t));
        let algorithms = distinct(summaries.iter().map(|s| s.algorithm.clone()));
        Self { summaries, tasks, algorithms }
    }

    /// The panel's summaries and the algorithms among them, each with its legend colour.
    fn panel(&self, index: usize) -> (Vec<&'a EvalSummary>, Vec<(String, RGBColor)>) {
        let rows: Vec<&EvalSummary> =
            self.summaries.iter().copied().filter(|s| s.trained_task == self.tasks[index]).collect();
        let algorithms = self
            .algorithms
            .iter()
            .enumerate()
            .filter(|(_, a)| rows.iter().any(|s| &s.algorithm == *a))
            .map(|(i, a)| (a.clone(), colour(i)))
            .collect();
        (rows, algorithms)
    }
}

/// Return on each evaluation task version, for agents evaluated with the history length
/// they were trained with.
pub struct CrossEvaluation<'a> {
    panels: Panels<'a>,
}

impl<'a> CrossEvaluation<'a> {
    /// One panel per training task version evaluated on two task versions or more (so not
    /// POMDP-RV, whose smaller observation meets no other); `None` when there is none.
    pub fn new(summaries: &'a [EvalSummary]) -> Option<Self> {
        let own_length: Vec<&EvalSummary> =
            summaries.iter().filter(|s| s.history_length == s.trained_history_length).collect();
        let compared: Vec<&EvalSummary> = own_length
            .iter()
            .copied()
            .filter(|a| own_length.iter().any(|b| a.trained_task == b.trained_task && a.task != b.task))
            .collect();
        (!compared.is_empty()).then(|| Self { panels: Panels::new(compared) })
    }

    pub fn save(&self, prefix: &Path) -> Result<Vec<PathBuf>, LabError> {
        save(self, prefix)
    }
}

impl Figure for CrossEvaluation<'_> {
    fn header(&self) -> Header<'_> {
        Header {
            title: "Cross-evaluation: average test return on each sensor model".into(),
            note: "Bars: mean over seeds; error bars: ± one standard deviation; outlined: evaluated where it was trained.",
            algorithms: &self.panels.algorithms,
        }
    }

    fn panel_count(&self) -> usize {
        self.panels.tasks.len()
    }

    fn draw_panel<DB: DrawingBackend>(&self, index: usize, area: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let trained = &self.panels.tasks[index];
        let (rows, algorithms) = self.panels.panel(index);
        let mut categories = distinct(rows.iter().map(|s| s.task.clone()));
        categories.sort_by_key(|t| task_version_order(t));
        // Labels drop the task name when it is the training task's, leaving the sensor model.
        let prefix = format!("{}/", trained.split_once('/').map_or(trained.as_str(), |(name, _)| name));
        let labels: Vec<&str> = categories.iter().map(|t| t.strip_prefix(&prefix).unwrap_or(t)).collect();
        let keys: Vec<f64> = (0..categories.len()).map(|i| i as f64).collect();
        let x = Ticks::new(-0.5..categories.len() as f64 - 0.5, keys);
        let y = value_range(rows.iter().map(|s| (s.mean - s.std, s.mean + s.std)), true);
        let y_span = y.end - y.start;
        let mut chart = panel_chart(area, &format!("trained on {trained}"), x, y)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc("evaluated on")
            .y_desc("average test return")
            .x_label_formatter(&|x| labels.get(x.round() as usize).map_or(String::new(), |l| l.to_string()))
            .y_label_formatter(&|v| value_label(*v, y_span))
            .light_line_style(light_lines())
            .label_style(font(13))
            .axis_desc_style(font(14))
            .draw()?;
        let slot = 0.8 / algorithms.len() as f64;
        for (k, (algorithm, c)) in algorithms.iter().enumerate() {
            for s in rows.iter().filter(|s| &s.algorithm == algorithm) {
                let j = categories.iter().position(|t| t == &s.task).expect("every row's task is a category") as f64;
                let (x0, x1) = (j - 0.4 + k as f64 * slot, j - 0.4 + (k as f64 + 0.9) * slot);
                chart.draw_series(std::iter::once(Rectangle::new([(x0, 0.0), (x1, s.mean)], c.filled())))?;
                if s.task == s.trained_task {
                    chart.draw_series(std::iter::once(Rectangle::new(
                        [(x0, 0.0), (x1, s.mean)],
                        BLACK.stroke_width(2),
                    )))?;
                }
                error_bar(&mut chart, (x0 + x1) / 2.0, slot * 0.2, s)?;
            }
        }
        Ok(())
    }
}

/// Return against the history length at evaluation, for agents evaluated on the task
/// version they were trained on.
pub struct HistoryEvaluation<'a> {
    panels: Panels<'a>,
}

impl<'a> HistoryEvaluation<'a> {
    /// `None` when no agent was evaluated with two history lengths or more.
    pub fn new(summaries: &'a [EvalSummary]) -> Option<Self> {
        let own_task: Vec<&EvalSummary> = summaries.iter().filter(|s| s.task == s.trained_task).collect();
        let compares = own_task.iter().any(|a| {
            own_task.iter().any(|b| {
                (&a.algorithm, &a.trained_task) == (&b.algorithm, &b.trained_task)
                    && a.history_length != b.history_length
            })
        });
        compares.then(|| Self { panels: Panels::new(own_task) })
    }

    pub fn save(&self, prefix: &Path) -> Result<Vec<PathBuf>, LabError> {
        save(self, prefix)
    }
}

impl Figure for HistoryEvaluation<'_> {
    fn header(&self) -> Header<'_> {
        Header {
            title: "Evaluation with other history lengths: average test return".into(),
            note: "Lines: mean over seeds; error bars: ± one standard deviation; large marker: the training history length.",
            algorithms: &self.panels.algorithms,
        }
    }

    fn panel_count(&self) -> usize {
        self.panels.tasks.len()
    }

    fn draw_panel<DB: DrawingBackend>(&self, index: usize, area: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let (rows, algorithms) = self.panels.panel(index);
        let lengths = distinct(rows.iter().map(|s| s.history_length));
        let (first, last) = (lengths[0] as f64, lengths[lengths.len() - 1] as f64);
        let x = Ticks::new(first - 0.5..last + 0.5, lengths.iter().map(|&l| l as f64).collect());
        let y = value_range(rows.iter().map(|s| (s.mean - s.std, s.mean + s.std)), false);
        let y_span = y.end - y.start;
        let mut chart = panel_chart(area, &self.panels.tasks[index], x, y)?;
        chart
            .configure_mesh()
            .x_desc("history length at evaluation")
            .y_desc("average test return")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|v| value_label(*v, y_span))
            .light_line_style(light_lines())
            .label_style(font(13))
            .axis_desc_style(font(14))
            .draw()?;
        for (algorithm, c) in &algorithms {
            let mut points: Vec<&EvalSummary> = rows.iter().copied().filter(|s| &s.algorithm == algorithm).collect();
            points.sort_by_key(|s| s.history_length);
            chart.draw_series(LineSeries::new(
                points.iter().map(|s| (s.history_length as f64, s.mean)),
                c.stroke_width(2),
            ))?;
            for s in points {
                error_bar(&mut chart, s.history_length as f64, 0.06, s)?;
                let at = (s.history_length as f64, s.mean);
                if s.history_length == s.trained_history_length {
                    chart.draw_series([Circle::new(at, 8, c.filled()), Circle::new(at, 8, BLACK.stroke_width(2))])?;
                } else {
                    chart.draw_series(std::iter::once(Circle::new(at, 4, c.filled())))?;
                }
            }
        }
        Ok(())
    }
}

/// A vertical bar from `mean - std` to `mean + std` at `x`, with caps `half_cap` wide each way.
fn error_bar<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<Ticks, RangedCoordf64>>,
    x: f64,
    half_cap: f64,
    s: &EvalSummary,
) -> Drawn
where
    DB::ErrorType: 'static,
{
    let (low, high) = (s.mean - s.std, s.mean + s.std);
    let style = BLACK.stroke_width(1);
    chart.draw_series([
        PathElement::new(vec![(x, low), (x, high)], style),
        PathElement::new(vec![(x - half_cap, low), (x + half_cap, low)], style),
        PathElement::new(vec![(x - half_cap, high), (x + half_cap, high)], style),
    ])?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn summary(trained_task: &str, task: &str, history_length: usize) -> EvalSummary {
        EvalSummary {
            algorithm: "LSTM-TD3(5)".into(),
            trained_task: trained_task.into(),
            trained_history_length: 5,
            task: task.into(),
            history_length,
            mean: 100.0,
            std: 1.0,
            runs: 3,
        }
    }

    #[test]
    fn the_cross_evaluation_draws_only_training_tasks_evaluated_on_two_versions() {
        let summaries = [
            summary("Pendulum/MDP", "Pendulum/MDP", 5),
            summary("Pendulum/MDP", "Pendulum/POMDP-FLK(0.2)", 5),
            summary("Pendulum/POMDP-RV", "Pendulum/POMDP-RV", 5),
            summary("Pendulum/POMDP-RV", "Pendulum/POMDP-RV", 3),
        ];
        let figure = CrossEvaluation::new(&summaries).expect("the MDP run was evaluated on two versions");
        assert_eq!(figure.panel_count(), 1);
        assert!(CrossEvaluation::new(&summaries[2..]).is_none(), "POMDP-RV meets no other version");
        assert!(HistoryEvaluation::new(&summaries[2..]).is_some(), "but it was evaluated with two lengths");
    }
}
