//! Figures like the paper's, drawn with plotters into PNG and SVG:
//! the (q1, q2) plane with start, end and final formation (Figs 4, 6, 10), displacements and
//! velocities against time (Figs 7, 8, 11, 12), and the formation error on a log scale.
//!
//! Text needs a TrueType font: `FLEET_FONT`, else DejaVu Sans or Liberation Sans from the usual
//! system folders (Debian: fonts-dejavu-core). Without one, figures are skipped with a warning.

use crate::Recording;
use anyhow::{Result, anyhow};
use formation_core::scenario::Scenario;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu-sans-fonts/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/System/Library/Fonts/Supplemental/Arial.ttf",
];

/// Registers a font once; false when none can be found.
pub fn font_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    *READY.get_or_init(|| {
        let env = std::env::var("FLEET_FONT").ok();
        let paths = env.iter().map(String::as_str).chain(FONT_CANDIDATES.iter().copied());
        for p in paths {
            if let Ok(bytes) = std::fs::read(p) {
                let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, leaked).is_ok() {
                    return true;
                }
            }
        }
        tracing::warn!("no TrueType font found (set FLEET_FONT or install fonts-dejavu-core): figures are skipped");
        false
    })
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// Something that can be drawn on any plotters backend.
pub trait Figure {
    /// Draws the figure.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB>;
}

/// Saves `fig` as `<dir>/<stem>.png` and `<dir>/<stem>.svg`.
pub fn save(fig: &impl Figure, dir: &Path, stem: &str, size: (u32, u32)) -> Result<()> {
    let png = dir.join(format!("{stem}.png"));
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        fig.draw(&root).map_err(|e| anyhow!("drawing {}: {e}", png.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        fig.draw(&root).map_err(|e| anyhow!("drawing {}: {e}", svg.display()))?;
        root.present().map_err(|e| anyhow!("writing {}: {e}", svg.display()))?;
    }
    Ok(())
}

/// Draws every figure of one run; false when no font was found.
pub fn draw_run(dir: &Path, s: &Scenario, rec: &Recording) -> Result<bool> {
    if !font_ready() {
        return Ok(false);
    }
    save(&Plane { s, rec }, dir, "plane", (900, 800))?;
    save(&TimeSeries { rec, title: &s.name, what: Quantity::Displacement }, dir, "displacements", (1100, 800))?;
    save(&TimeSeries { rec, title: &s.name, what: Quantity::Velocity }, dir, "velocities", (1100, 800))?;
    let mut fig = error_curves(format!("{}: formation error", s.name), &[(s.name.clone(), rec)]);
    fig.marks = switches(s);
    save(&fig, dir, "formation_error", (1000, 500))?;
    Ok(true)
}

/// The times a run's conditions change, labelled: every tender phase's start (who tracks J)
/// and end, and every topology switch.
pub fn switches(s: &Scenario) -> Vec<(f64, String)> {
    let mut marks: Vec<(f64, String)> = Vec::new();
    let robots = |v: &[usize]| v.iter().map(|i| (i + 1).to_string()).collect::<Vec<_>>().join(",");
    if let Some(t) = &s.tracking {
        for p in &t.tenders.phases {
            marks.push((p.from, format!("tender: {} track J", robots(&p.robots))));
        }
        for p in &t.tenders.phases {
            let starts_another = t.tenders.phases.iter().any(|q| (q.from - p.until).abs() < 1e-9);
            if p.until < s.sim.horizon && !starts_another {
                marks.push((p.until, "tender: nobody tracks".into()));
            }
        }
    }
    for ph in s.topologies.iter().filter(|p| p.from_s > 0.0) {
        marks.push((ph.from_s, "graph switch".into()));
    }
    marks.sort_by(|a, b| a.0.total_cmp(&b.0));
    marks
}

/// The i-th colour of the figures' line palette (cycles).
pub fn colour(i: usize) -> RGBColor {
    const C: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.06).max(1e-3);
    (lo - pad, hi + pad)
}

/// Robots drawn individually with a legend up to this many; beyond, no legend.
const LEGEND_MAX: usize = 16;

struct Plane<'a> {
    s: &'a Scenario,
    rec: &'a Recording,
}

impl Figure for Plane<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let rec = self.rec;
        root.fill(&WHITE)?;
        let (x0, x1) = range(rec.rows.iter().map(|r| r.q[0]));
        let (y0, y1) = range(rec.rows.iter().map(|r| r.q[1]));
        let mut chart = ChartBuilder::on(root)
            .caption(format!("{}: trajectories in the (q1, q2) plane", self.s.name), ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart.configure_mesh().x_desc("q1 (rad)").y_desc("q2 (rad)").draw()?;
        let last = rec.times.len() - 1;
        // The final formation: the preset's polygons through the final positions (octagon,
        // two squares, triangle and pentagon, circle); otherwise the graph's edges.
        let at = |i: usize| (rec.at(last, i).q[0], rec.at(last, i).q[1]);
        match formation_polygons(self.s) {
            Some(polys) => {
                for poly in polys {
                    let mut pts: Vec<(f64, f64)> = poly.iter().map(|&i| at(i)).collect();
                    pts.push(at(poly[0]));
                    chart.draw_series(LineSeries::new(pts, BLACK.mix(0.6).stroke_width(2)))?;
                }
            }
            None => {
                for e in self.s.topology_at(self.s.sim.horizon).graph.edges() {
                    let style = if e.weight < 0.0 {
                        RGBColor(200, 60, 60).mix(0.5).stroke_width(1)
                    } else {
                        BLACK.mix(0.35).stroke_width(1)
                    };
                    chart.draw_series(LineSeries::new([at(e.from), at(e.to)], style))?;
                }
            }
        }
        for i in 0..rec.n {
            let c = colour(i);
            let pts = (0..rec.times.len()).map(|k| (rec.at(k, i).q[0], rec.at(k, i).q[1]));
            let series = chart.draw_series(LineSeries::new(pts, c.stroke_width(2)))?;
            if rec.n <= LEGEND_MAX {
                series
                    .label(format!("robot {}", formation_core::RobotId::from_index(i)))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
            }
            let s0 = rec.at(0, i);
            let s1 = rec.at(last, i);
            chart.draw_series([Circle::new((s0.q[0], s0.q[1]), 5, c.stroke_width(2))])?;
            chart.draw_series([Circle::new((s1.q[0], s1.q[1]), 6, c.filled())])?;
        }
        if rec.n <= LEGEND_MAX {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::UpperRight)
                .draw()?;
        }
        Ok(())
    }
}

/// Closed polygons (0-based robot indices) that outline a preset formation.
fn formation_polygons(s: &Scenario) -> Option<Vec<Vec<usize>>> {
    let n = s.len();
    match s.file.formation.preset.as_deref()? {
        "H1" if n == 8 => Some(vec![(0..8).collect()]),
        "H3" if n == 8 => Some(vec![(0..4).collect(), (4..8).collect()]),
        "H4" if n == 8 => Some(vec![(0..3).collect(), (3..8).collect()]),
        "circle" if n >= 3 => Some(vec![(0..n).collect()]),
        _ => None,
    }
}

#[derive(Clone, Copy)]
enum Quantity {
    Displacement,
    Velocity,
}

struct TimeSeries<'a> {
    rec: &'a Recording,
    title: &'a str,
    what: Quantity,
}

impl Figure for TimeSeries<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        let rec = self.rec;
        root.fill(&WHITE)?;
        let panels = root.split_evenly((2, 1));
        let t1 = *rec.times.last().unwrap_or(&1.0);
        for (k, area) in panels.iter().enumerate() {
            let val = |r: &crate::record::RobotSample| match self.what {
                Quantity::Displacement => r.q[k],
                Quantity::Velocity => r.dq[k],
            };
            let (sym, unit) = match self.what {
                Quantity::Displacement => (format!("q_i{}", k + 1), "rad"),
                Quantity::Velocity => (format!("dq_i{}", k + 1), "rad/s"),
            };
            let (y0, y1) = range(rec.rows.iter().map(val));
            let mut chart = ChartBuilder::on(area)
                .caption(format!("{}: {sym}", self.title), ("sans-serif", 18))
                .margin(8)
                .x_label_area_size(35)
                .y_label_area_size(55)
                .build_cartesian_2d(0.0..t1, y0..y1)?;
            chart.configure_mesh().x_desc("t (s)").y_desc(format!("{sym} ({unit})")).draw()?;
            for i in 0..rec.n {
                let c = colour(i);
                let pts = rec.times.iter().enumerate().map(|(m, &t)| (t, val(rec.at(m, i))));
                let series = chart.draw_series(LineSeries::new(pts, c.stroke_width(1)))?;
                if rec.n <= LEGEND_MAX && k == 0 {
                    series
                        .label(format!("robot {}", formation_core::RobotId::from_index(i)))
                        .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
                }
            }
            if rec.n <= LEGEND_MAX && k == 0 {
                chart
                    .configure_series_labels()
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .position(SeriesLabelPosition::UpperRight)
                    .draw()?;
            }
        }
        Ok(())
    }
}

/// Formation error curves of several runs on one log-scale chart (Fig 5 style), with the 1e-3
/// line.
pub fn error_curves(title: String, runs: &[(String, &Recording)]) -> LogCurves {
    LogCurves {
        title,
        y_desc: "max over edges |phi_i r_i - phi_j r_j| (rad)".into(),
        curves: runs
            .iter()
            .map(|(label, r)| (label.clone(), r.times.iter().copied().zip(r.formation_error.iter().copied()).collect()))
            .collect(),
        floor: None,
        reference: Some(1e-3),
        marks: Vec::new(),
    }
}

/// Curves (t, y) of any quantity on one log-scale chart, e.g. the sampling study's
/// max |q_sampled − q_continuous| per control period.
pub struct LogCurves {
    /// Chart title.
    pub title: String,
    /// The y axis.
    pub y_desc: String,
    /// (label, points).
    pub curves: Vec<(String, Vec<(f64, f64)>)>,
    /// Lowest y shown (values below are drawn on it); None: from the data.
    pub floor: Option<f64>,
    /// A horizontal reference line at this y (red, labelled with its value), kept in range.
    pub reference: Option<f64>,
    /// Vertical marks (t, label): the tender phases and topology switches of a run.
    pub marks: Vec<(f64, String)>,
}

impl Figure for LogCurves {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> DrawResult<DB> {
        root.fill(&WHITE)?;
        let finite = || self.curves.iter().flat_map(|(_, c)| c.iter().copied()).filter(|(_, y)| y.is_finite());
        let t1 = finite().map(|(t, _)| t).fold(1e-3, f64::max);
        // Fitted to the data (and the reference line): half the smallest positive value to
        // twice the largest, on whole decades.
        let decade_down = |v: f64| 10f64.powf(v.log10().floor());
        let decade_up = |v: f64| 10f64.powf(v.log10().ceil());
        let floor = self.floor.unwrap_or_else(|| {
            let hi = finite().map(|(_, y)| y).fold(1e-12, f64::max);
            let lo = finite().map(|(_, y)| y).filter(|&y| y > 0.0).fold(hi, f64::min).max(hi * 1e-12);
            decade_down(self.reference.map_or(lo, |r| lo.min(r)) * 0.5)
        });
        let top = finite().map(|(_, y)| y).fold(floor * 10.0, f64::max);
        let hi = decade_up(self.reference.map_or(top, |r| top.max(r)) * 1.5);
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(65)
            .build_cartesian_2d(0.0..t1, (floor..hi).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("t (s)")
            .y_desc(self.y_desc.as_str())
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()?;
        for (m, (label, pts)) in self.curves.iter().enumerate() {
            let c = colour(m);
            let pts = pts.iter().filter(|(_, y)| y.is_finite()).map(|&(t, y)| (t, y.max(floor)));
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))?
                .label(label.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2)));
        }
        if let Some(r) = self.reference {
            let red = RGBColor(214, 39, 40);
            chart
                .draw_series(DashedLineSeries::new([(0.0, r), (t1, r)], 10, 6, red.stroke_width(2)))?
                .label(format!("{r:.0e} rad: in formation below"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], red.stroke_width(2)));
        }
        let grey = BLACK.mix(0.55);
        for (k, (t, label)) in self.marks.iter().enumerate() {
            chart.draw_series(DashedLineSeries::new([(*t, floor), (*t, hi)], 6, 4, grey.stroke_width(1)))?;
            // Labels step down so that marks close in time do not overwrite each other.
            let (px, py) = chart.backend_coord(&(*t, hi));
            root.draw(&Text::new(
                label.clone(),
                (px + 4, py + 4 + 16 * (k as i32 % 3)),
                ("sans-serif", 13).into_font(),
            ))?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
        Ok(())
    }
}
