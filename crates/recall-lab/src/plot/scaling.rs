//! Throughput against the number of actors (`recall bench scaling`): one panel per rate
//! (environment steps per second, learner updates per second), one line per case (an
//! algorithm and the environments each actor drives).

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::{
    Drawn, Figure, Header, Ticks, colour, distinct, font, light_lines, panel_chart, save, value_label, value_range,
};
use crate::LabError;

/// One measured run of a scaling sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct ScalingPoint {
    /// The legend entry, e.g. `TD3, 8 envs per actor`.
    pub case: String,
    pub actors: usize,
    pub steps_per_sec: f64,
    pub updates_per_sec: f64,
}

pub struct Scaling<'a> {
    points: &'a [ScalingPoint],
    title: String,
    cases: Vec<String>,
}

impl<'a> Scaling<'a> {
    pub fn new(points: &'a [ScalingPoint], title: String) -> Self {
        let mut cases: Vec<String> = Vec::new();
        for point in points {
            if !cases.contains(&point.case) {
                cases.push(point.case.clone());
            }
        }
        Self { points, title, cases }
    }

    pub fn save(&self, prefix: &Path) -> Result<Vec<PathBuf>, LabError> {
        save(self, prefix)
    }
}

const PANELS: [&str; 2] = ["environment steps per second", "learner updates per second"];

impl Figure for Scaling<'_> {
    fn header(&self) -> Header<'_> {
        Header {
            title: self.title.clone(),
            note: "Each point is one run, measured over its steady state; the x axis is the number of actor processes.",
            algorithms: &self.cases,
        }
    }

    fn panel_count(&self) -> usize {
        PANELS.len()
    }

    fn draw_panel<DB: DrawingBackend>(&self, index: usize, area: &DrawingArea<DB, Shift>) -> Drawn
    where
        DB::ErrorType: 'static,
    {
        let value = |p: &ScalingPoint| if index == 0 { p.steps_per_sec } else { p.updates_per_sec };
        let actors = distinct(self.points.iter().map(|p| p.actors));
        let (first, last) = (actors[0] as f64, actors[actors.len() - 1] as f64);
        // Actor counts double, so a log-2 axis spaces them evenly.
        let x = Ticks::new(first.log2() - 0.3..last.log2() + 0.3, actors.iter().map(|&a| (a as f64).log2()).collect());
        let y = value_range(self.points.iter().map(|p| (value(p), value(p))), true);
        let y_span = y.end - y.start;
        let mut chart = panel_chart(area, PANELS[index], x, y)?;
        chart
            .configure_mesh()
            .x_desc("actors")
            .y_desc(if index == 0 { "steps/s" } else { "updates/s" })
            .x_label_formatter(&|x| format!("{:.0}", x.exp2()))
            .y_label_formatter(&|v| value_label(*v, y_span))
            .light_line_style(light_lines())
            .label_style(font(13))
            .axis_desc_style(font(14))
            .draw()?;
        for (i, case) in self.cases.iter().enumerate() {
            let c = colour(i);
            let mut points: Vec<&ScalingPoint> = self.points.iter().filter(|p| &p.case == case).collect();
            points.sort_by_key(|p| p.actors);
            let at = |p: &ScalingPoint| ((p.actors as f64).log2(), value(p));
            chart.draw_series(LineSeries::new(points.iter().map(|p| at(p)), c.stroke_width(2)))?;
            chart.draw_series(points.iter().map(|p| Circle::new(at(p), 4, c.filled())))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sweep_draws_as_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let points: Vec<ScalingPoint> = [1, 2, 4]
            .iter()
            .flat_map(|&actors| {
                ["TD3, 1 env per actor", "TD3, 8 envs per actor"].map(|case| ScalingPoint {
                    case: case.into(),
                    actors,
                    steps_per_sec: 100.0 * actors as f64,
                    updates_per_sec: 90.0,
                })
            })
            .collect();
        let written = Scaling::new(&points, "Scaling".into()).save(&dir.path().join("scaling")).unwrap();
        assert_eq!(written.len(), 2);
        for path in written {
            assert!(std::fs::metadata(&path).unwrap().len() > 1000, "{}", path.display());
        }
    }
}
