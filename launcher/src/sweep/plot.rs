//! The pictures of `fleet sweep`: a heat map of the formation error at T over two parameters
//! (with its colour scale and the convergence boundary drawn), and a line plot over one.
//! Parameters not on the axes are fixed (one value) or marginalised: a cell shows the best
//! (lowest) error over their values, and the caption says which.

use super::{Param, Point, Status, params};
use anyhow::{Result, bail};
use formation_sim::output::plots::{Figure, save};
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// Which parameters the pictures put on their axes (indices into the parameters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Axes {
    /// The heat map's x axis and the line plot's.
    pub x: Option<usize>,
    /// The heat map's y axis (none: only the line plot).
    pub y: Option<usize>,
}

impl Axes {
    /// `--axes X[,Y]` (paths of --param), or the first two parameters with more than one value.
    pub fn choose(params: &[Param], given: &[String]) -> Result<Self> {
        let find = |path: &String| {
            params
                .iter()
                .position(|p| p.path == *path)
                .map_or_else(|| bail!("--axes {path}: not one of the --param paths ({})", paths(params)), Ok)
        };
        let chosen: Vec<usize> = match given.len() {
            0 => (0..params.len()).filter(|&i| params[i].values.len() > 1).take(2).collect(),
            1 | 2 => given.iter().map(find).collect::<Result<_>>()?,
            _ => bail!("--axes: one or two paths"),
        };
        if chosen.len() == 2 && chosen[0] == chosen[1] {
            bail!("--axes: two different parameters");
        }
        Ok(Self { x: chosen.first().copied(), y: chosen.get(1).copied() })
    }

    /// What the pictures do with the parameters not on their axes.
    pub fn caption(&self, params: &[Param]) -> Option<String> {
        let x = self.x?;
        let others: Vec<String> = (0..params.len())
            .filter(|&i| i != x && Some(i) != self.y)
            .map(|i| match params[i].values.len() {
                1 => format!("`{}` fixed at {}", params[i].path, params::label(&params[i].values[0])),
                n => format!("`{}` marginalised (each cell the lowest error of its {n} values)", params[i].path),
            })
            .collect();
        let on = match self.y {
            Some(y) => format!("Heat map: `{}` across, `{}` up", params[x].path, params[y].path),
            None => format!("Line plot over `{}`", params[x].path),
        };
        Some(if others.is_empty() { format!("{on}.") } else { format!("{on}; {}.", others.join("; ")) })
    }
}

/// A value as an axis label: numbers to 4 significant digits (a log range's 166.810053720 is
/// 166.8), the rest as given.
fn short(v: &toml::Value) -> String {
    match v {
        toml::Value::Float(f) if f.is_finite() && *f != 0.0 => {
            let digits = (3 - f.abs().log10().floor() as i32).max(0) as usize;
            let t = format!("{f:.digits$}");
            if t.contains('.') { t.trim_end_matches('0').trim_end_matches('.').to_string() } else { t }
        }
        other => params::label(other),
    }
}

fn paths(params: &[Param]) -> String {
    params.iter().map(|p| p.path.as_str()).collect::<Vec<_>>().join(", ")
}

/// One cell: the best point of those with these axis values.
#[derive(Clone, Copy)]
struct Cell {
    /// log10 of the lowest finite formation error at T; None: every point diverged.
    log_error: Option<f64>,
    converged: bool,
}

fn cell(points: &[Point], matches: impl Fn(&Point) -> bool) -> Option<Cell> {
    let mine: Vec<&Point> = points.iter().filter(|p| matches(p) && p.status != Status::Refused).collect();
    if mine.is_empty() {
        return None;
    }
    let best = mine
        .iter()
        .filter(|p| p.status != Status::Diverged)
        .filter_map(|p| p.formation_error_final)
        .filter(|e| e.is_finite())
        .fold(f64::INFINITY, f64::min);
    Some(Cell {
        log_error: best.is_finite().then(|| best.max(1e-12).log10()),
        converged: mine.iter().any(|p| p.status == Status::Ok),
    })
}

/// The colour of log10 error `lg`: green at 1e-6 rad and below, red at 1 rad and above (also
/// `fleet chaos sweep`'s heat map).
pub(crate) fn colour(lg: f64) -> HSLColor {
    let u = ((lg + 6.0) / 6.0).clamp(0.0, 1.0);
    HSLColor(0.33 * (1.0 - u), 0.8, 0.45)
}

/// Draws the pictures the axes ask for into `dir`; the files written.
pub fn draw(dir: &Path, params: &[Param], points: &[Point], axes: &Axes, tolerance: f64) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let Some(x) = axes.x else { return Ok(out) };
    if let Some(y) = axes.y {
        save(&Heat { params, points, x, y, tolerance }, dir, "heatmap", (1000, 700))?;
        out.push(dir.join("heatmap.png"));
    }
    save(&Line { params, points, x, by: axes.y, tolerance }, dir, "line", (900, 550))?;
    out.push(dir.join("line.png"));
    Ok(out)
}

struct Heat<'a> {
    params: &'a [Param],
    points: &'a [Point],
    x: usize,
    y: usize,
    tolerance: f64,
}

impl Figure for Heat<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let (xs, ys) = (&self.params[self.x].values, &self.params[self.y].values);
        let (nx, ny) = (xs.len(), ys.len());
        let (main, legend) = root.split_horizontally(root.dim_in_pixel().0 as i32 - 130);
        let mut chart = ChartBuilder::on(&main)
            .caption(
                format!(
                    "formation error at T (log10 rad); blue line: the convergence boundary ({:.0e} rad)",
                    self.tolerance
                ),
                ("sans-serif", 20),
            )
            .margin(12)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..nx as f64, 0.0..ny as f64)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(0)
            .y_labels(0)
            .x_desc(self.params[self.x].path.clone())
            .y_desc(self.params[self.y].path.clone())
            .draw()?;
        let font = ("sans-serif", 14).into_font();
        for (i, v) in xs.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(i as f64 + 0.5, 0.0));
            main.draw(&Text::new(short(v), (px - 12, py + 6), font.clone()))?;
        }
        for (j, v) in ys.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(0.0, j as f64 + 0.5));
            main.draw(&Text::new(short(v), (px - 60, py - 7), font.clone()))?;
        }
        let mut grid = vec![vec![None; ny]; nx];
        for (i, xv) in xs.iter().enumerate() {
            for (j, yv) in ys.iter().enumerate() {
                let (lx, ly) = (params::label(xv), params::label(yv));
                grid[i][j] = cell(self.points, |p| p.values[self.x] == lx && p.values[self.y] == ly);
            }
        }
        for (i, col) in grid.iter().enumerate() {
            for (j, c) in col.iter().enumerate() {
                let (x0, y0) = (i as f64, j as f64);
                let (fill, label): (RGBAColor, String) = match c {
                    None => (RGBColor(200, 200, 200).to_rgba(), "refused".into()),
                    Some(Cell { log_error: None, .. }) => (BLACK.to_rgba(), "div".into()),
                    Some(Cell { log_error: Some(lg), .. }) => (colour(*lg).to_rgba(), format!("{lg:.1}")),
                };
                chart.draw_series(std::iter::once(Rectangle::new([(x0, y0), (x0 + 1.0, y0 + 1.0)], fill.filled())))?;
                chart.draw_series(std::iter::once(Text::new(
                    label,
                    (x0 + 0.3, y0 + 0.6),
                    ("sans-serif", 13).into_font().color(&WHITE),
                )))?;
            }
        }
        // The boundary: an edge between a converged cell and one that is not.
        let ok = |i: usize, j: usize| grid[i][j].is_some_and(|c| c.converged);
        let blue = RGBColor(20, 60, 230).stroke_width(4);
        for i in 0..nx {
            for j in 0..ny {
                if i + 1 < nx && ok(i, j) != ok(i + 1, j) {
                    let x = (i + 1) as f64;
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(x, j as f64), (x, j as f64 + 1.0)],
                        blue,
                    )))?;
                }
                if j + 1 < ny && ok(i, j) != ok(i, j + 1) {
                    let y = (j + 1) as f64;
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(i as f64, y), (i as f64 + 1.0, y)],
                        blue,
                    )))?;
                }
            }
        }
        // The colour scale: log10 error from -6 (and below) to 0 (and above), then the others.
        let (w, h) = legend.dim_in_pixel();
        let (top, bottom) = (50i32, h as i32 - 170);
        legend.draw(&Text::new("log10 rad", (10, top - 30), ("sans-serif", 15).into_font()))?;
        let steps = 60;
        for s in 0..steps {
            let lg = -6.0 * s as f64 / steps as f64;
            let y0 = top + (bottom - top) * s / steps;
            let y1 = top + (bottom - top) * (s + 1) / steps;
            legend.draw(&Rectangle::new([(20, y0), (50, y1)], colour(lg).filled()))?;
        }
        for lg in [0, -1, -2, -3, -4, -5, -6] {
            let y = top + (bottom - top) * (-lg) / 6;
            let tag = if lg == 0 {
                "≥ 0".to_string()
            } else if lg == -6 {
                "≤ -6".to_string()
            } else {
                lg.to_string()
            };
            legend.draw(&Text::new(tag, (56, y - 7), ("sans-serif", 14).into_font()))?;
        }
        let lt = (-self.tolerance.log10()).clamp(0.0, 6.0);
        let ty = top + ((bottom - top) as f64 * lt / 6.0) as i32;
        legend.draw(&PathElement::new(vec![(14, ty), (56, ty)], RGBColor(20, 60, 230).stroke_width(3)))?;
        let y = bottom + 20;
        legend.draw(&Rectangle::new([(20, y), (50, y + 20)], BLACK.filled()))?;
        legend.draw(&Text::new("diverged", (56, y + 3), ("sans-serif", 14).into_font()))?;
        legend.draw(&Rectangle::new([(20, y + 30), (50, y + 50)], RGBColor(200, 200, 200).filled()))?;
        legend.draw(&Text::new("refused", (56, y + 33), ("sans-serif", 14).into_font()))?;
        let _ = w;
        Ok(())
    }
}

struct Line<'a> {
    params: &'a [Param],
    points: &'a [Point],
    x: usize,
    /// One line per value of this parameter (at most [`MAX_LINES`]; else the lowest error).
    by: Option<usize>,
    tolerance: f64,
}

/// The most lines one plot draws, one per value of its second parameter.
const MAX_LINES: usize = 8;

impl Figure for Line<'_> {
    fn draw<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
    ) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
        root.fill(&WHITE)?;
        let xs = &self.params[self.x].values;
        // The series: one per value of `by` (few enough), else one of the lowest errors.
        let by = self.by.filter(|&b| self.params[b].values.len() <= MAX_LINES);
        let series: Vec<(String, Vec<Option<Cell>>)> = match by {
            Some(b) => self.params[b]
                .values
                .iter()
                .map(|bv| {
                    let bl = params::label(bv);
                    let cells = xs
                        .iter()
                        .map(|v| {
                            let l = params::label(v);
                            cell(self.points, |p| p.values[self.x] == l && p.values[b] == bl)
                        })
                        .collect();
                    (format!("{} = {}", self.params[b].path, short(bv)), cells)
                })
                .collect(),
            None => vec![(
                "error at T".to_string(),
                xs.iter()
                    .map(|v| {
                        let l = params::label(v);
                        cell(self.points, |p| p.values[self.x] == l)
                    })
                    .collect(),
            )],
        };
        let cells: Vec<Option<Cell>> = series.iter().flat_map(|(_, c)| c.iter().copied()).collect();
        let finite: Vec<f64> = cells.iter().flatten().filter_map(|c| c.log_error).collect();
        let lt = self.tolerance.log10();
        let lo = finite.iter().copied().fold(lt, f64::min).floor() - 0.5;
        let hi = finite.iter().copied().fold(lt, f64::max).ceil() + 0.5;
        let n = xs.len().max(1);
        let mut chart = ChartBuilder::on(root)
            .caption(
                if by.is_some() {
                    "formation error at T"
                } else {
                    "formation error at T (lowest over the other parameters)"
                },
                ("sans-serif", 20),
            )
            .margin(14)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), lo..hi)?;
        let labels: Vec<String> = xs.iter().map(short).collect();
        chart
            .configure_mesh()
            .x_labels(n.min(20))
            .x_label_formatter(&|x: &f64| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .y_label_formatter(&|y: &f64| {
                if (y - y.round()).abs() < 1e-6 { format!("1e{y:.0}") } else { String::new() }
            })
            .x_desc(self.params[self.x].path.clone())
            .y_desc("formation error at T (rad, log scale)")
            .draw()?;
        chart
            .draw_series(LineSeries::new(
                vec![(-0.5, lt), (n as f64 - 0.5, lt)],
                RGBColor(20, 60, 230).stroke_width(2),
            ))?
            .label(format!("tolerance {:.0e} rad", self.tolerance))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RGBColor(20, 60, 230)));
        for (k, (name, cs)) in series.iter().enumerate() {
            let line = formation_sim::output::plots::colour(k);
            let pts: Vec<(f64, f64)> = cs
                .iter()
                .enumerate()
                .filter_map(|(i, c)| c.and_then(|c| c.log_error).map(|lg| (i as f64, lg)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), line.stroke_width(2)))?
                .label(name.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], line));
            chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, line.filled())))?;
            let div: Vec<(f64, f64)> = cs
                .iter()
                .enumerate()
                .filter(|(_, c)| c.is_some_and(|c| c.log_error.is_none()))
                .map(|(i, _)| (i as f64, hi - 0.3))
                .collect();
            chart.draw_series(div.iter().map(|&p| Cross::new(p, 7, line.stroke_width(3))))?;
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw()?;
        Ok(())
    }
}
