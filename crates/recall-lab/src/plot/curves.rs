//! Learning curves (the paper's Fig. 4): one panel per task version, one line per
//! algorithm (its mean over seeds, a dot per epoch) inside a band of ± one standard
//! deviation, against environment steps; optionally each seed's own curve as a thin line,
//! for runs whose seeds part ways (one stuck, one solved) where a band would hide it.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{
    Drawn, Figure, Header, colour, distinct, font, light_lines, panel_chart, save, steps_label, value_label,
    value_range,
};
use crate::LabError;
use crate::curves::Curve;
use crate::runs::STEPS;
use crate::table::TEST_RETURN;

pub struct LearningCurves<'a> {
    curves: &'a [Curve],
    /// The progress column on the y axis.
    column: &'a str,
    /// Panels, in the curves' order.
    tasks: Vec<String>,
    /// Legend entries.
    algorithms: Vec<String>,
    /// Draw each seed's curve too.
    each_seed: bool,
}

impl<'a> LearningCurves<'a> {
    pub fn new(curves: &'a [Curve], column: &'a str) -> Self {
        let mut tasks: Vec<String> = Vec::new();
        for curve in curves {
            if !tasks.contains(&curve.task) {
                tasks.push(curve.task.clone());
            }
        }
        Self {
            curves,
            column,
            tasks,
            algorithms: distinct(curves.iter().map(|c| c.algorithm.clone())),
            each_seed: false,
        }
    }

    /// Draws each seed's curve as a thin line under the mean.
    pub fn each_seed(self, each_seed: bool) -> Self {
        Self { each_seed, ..self }
    }

    /// Writes `<prefix>.png` and `<prefix>.svg`.
    pub fn save(&self, prefix: &Path) -> Result<Vec<PathBuf>, LabError> {
        save(self, prefix)
    }

    fn y_label(&self) -> String {
        if self.column == TEST_RETURN {
            format!("average test return ({TEST_RETURN})")
        } else {
            self.column.to_string()
        }
    }
}

impl Figure for LearningCurves<'_> {
    fn header(&self) -> Header<'_> {
        Header {
            title: format!("Learning curves: {}", self.y_label()),
            note: if self.each_seed {
                "Lines: mean over seeds (dots: epochs); thin lines: each seed; bands: ± one std over seeds."
            } else {
                "Lines: mean over seeds, one dot per epoch; bands: ± one standard deviation over seeds."
            },
            algorithms: &self.algorithms,
        }
    }

    fn panel_count(&self) -> usize {
        self.tasks.len()
    }

    fn draw_panel<DB: DrawingBackend>(&self, index: usize, area: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let task = &self.tasks[index];
        let curves: Vec<&Curve> = self.curves.iter().filter(|c| &c.task == task).collect();
        let points = || curves.iter().flat_map(|c| &c.points);
        let last_step = points().map(|p| p.steps).fold(1.0, f64::max);
        let seed_values = || curves.iter().filter(|_| self.each_seed).flat_map(|c| c.seeds.iter().flatten());
        let y = value_range(
            points().map(|p| (p.mean - p.std, p.mean + p.std)).chain(seed_values().map(|&(_, v)| (v, v))),
            false,
        );
        let y_span = y.end - y.start;
        let mut chart = panel_chart(area, task, 0.0..last_step, y)?;
        chart
            .configure_mesh()
            .x_desc(format!("environment steps ({STEPS})"))
            .y_desc(self.y_label())
            .x_label_formatter(&|x| steps_label(*x))
            .x_labels(6)
            .y_label_formatter(&|v| value_label(*v, y_span))
            .light_line_style(light_lines())
            .label_style(font(13))
            .axis_desc_style(font(14))
            .draw()?;
        for curve in curves {
            let c = colour(self.algorithms.iter().position(|a| a == &curve.algorithm).unwrap_or(0));
            let upper = curve.points.iter().map(|p| (p.steps, p.mean + p.std));
            let lower = curve.points.iter().rev().map(|p| (p.steps, p.mean - p.std));
            chart.draw_series(std::iter::once(Polygon::new(
                upper.chain(lower).collect::<Vec<_>>(),
                c.mix(0.18).filled(),
            )))?;
            if self.each_seed {
                for seed in &curve.seeds {
                    chart.draw_series(LineSeries::new(seed.iter().copied(), c.mix(0.6).stroke_width(1)))?;
                }
            }
            chart.draw_series(LineSeries::new(curve.points.iter().map(|p| (p.steps, p.mean)), c.stroke_width(2)))?;
            chart.draw_series(curve.points.iter().map(|p| Circle::new((p.steps, p.mean), 3, c.filled())))?;
        }
        Ok(())
    }
}
