//! Outputs of a run: trajectory.csv, metrics.json, figures (PNG and SVG) and report.md.

mod csv;
mod markdown;
pub mod plots;

pub use markdown::{run_report, settling_table as markdown_settling, tracking_table as markdown_tracking};

use crate::Recording;
use anyhow::{Context, Result};
use formation_core::scenario::Scenario;
use std::path::Path;

/// Writes every output of one run into `dir`.
///
/// metrics.json first (small: the outcome survives a disk that fills up), then trajectory.csv
/// written whole or not at all (to `trajectory.csv.partial`, renamed when complete; removed on
/// an error, so no truncated table is left to be mistaken for the run), then figures and
/// report.md. Every error names the file.
pub fn write_run(dir: &Path, s: &Scenario, rec: &Recording, metrics: &serde_json::Value, figures: bool) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let json = serde_json::to_string_pretty(metrics)?;
    std::fs::write(dir.join("metrics.json"), json)
        .with_context(|| format!("writing {}/metrics.json", dir.display()))?;
    let (csv_path, partial) = (dir.join("trajectory.csv"), dir.join("trajectory.csv.partial"));
    if let Err(e) = csv::write_trajectory(&partial, rec) {
        let _ = std::fs::remove_file(&partial);
        return Err(e.context(format!("{} not written (metrics.json was)", csv_path.display())));
    }
    std::fs::rename(&partial, &csv_path).with_context(|| format!("renaming {} into place", partial.display()))?;
    let drawn = figures && plots::draw_run(dir, s, rec)?;
    std::fs::write(dir.join("report.md"), run_report(s, rec, metrics, drawn))
        .with_context(|| format!("writing {}/report.md", dir.display()))?;
    Ok(())
}

/// Largest absolute differences between two recordings of the same scenario.
#[derive(Debug, Clone, Copy)]
pub struct StateDifference {
    /// max |Δq| (rad).
    pub q: f64,
    /// max |Δq̇| (rad/s).
    pub dq: f64,
}

/// Compares two recordings row by row (same record times).
pub fn max_state_difference(a: &Recording, b: &Recording) -> StateDifference {
    let mut d = StateDifference { q: 0.0, dq: 0.0 };
    for (x, y) in a.rows.iter().zip(&b.rows) {
        for k in 0..2 {
            d.q = d.q.max((x.q[k] - y.q[k]).abs());
            d.dq = d.dq.max((x.dq[k] - y.dq[k]).abs());
        }
    }
    d
}
