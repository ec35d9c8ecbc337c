//! `fleet sweep SCENARIO --param PATH=VALUES ...`: a grid over any scenario parameters, each
//! point a scenario file validated as `fleet sim` validates it (a refused point is reported
//! with the reason and not run) and run in process as `fleet sim` runs it (single-threaded,
//! the points in parallel over the cores), so a point's numbers are `fleet sim`'s of its
//! `points/<id>/scenario.toml`. Resumable: a point whose folder already holds its result for
//! the same scenario text is not run again.

mod params;
pub(crate) mod plot;

use crate::cli::SweepArgs;
use anyhow::{Context, Result, bail};
use formation_core::scenario::{Scenario, ScenarioFile, validate};
use formation_sim::{Recording, RunOptions};
use indicatif::{ProgressBar, ProgressStyle};
pub use params::Param;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicUsize, Ordering};

pub use crate::cli::Derived;

/// What became of one grid point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Status {
    /// Formation error at T below the tolerance, finite all along.
    Ok,
    /// Finite, but the formation error at T is at or above the tolerance.
    NotConverged,
    /// The run left the finite numbers (or the state bound).
    Diverged,
    /// The point's scenario did not validate: not run.
    Refused,
}

impl Status {
    /// As in the tables.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::NotConverged => "not converged",
            Self::Diverged => "diverged",
            Self::Refused => "refused",
        }
    }
}

/// One grid point and what it measured (None where it does not apply).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Point {
    /// Its place in the grid (0-based, the first parameter outermost).
    pub index: usize,
    /// Each parameter's value, as given.
    pub values: Vec<String>,
    pub status: Status,
    /// Why it was refused.
    pub refused: Option<String>,
    /// Formation error at T (rad).
    pub formation_error_final: Option<f64>,
    /// Distance to the limit configuration q* at T (rad), where q* is defined.
    pub distance_to_q_star_final: Option<f64>,
    /// From when the formation error stays below the tolerance (s; None: it never does).
    pub settling_time_s: Option<f64>,
    /// The last robot joint's settling against q* (s; None where q* is not defined or a joint
    /// never settles).
    pub settling_time_q_star_s: Option<f64>,
    /// Peak |τ| applied to any joint (N·m).
    pub peak_abs_torque: Option<f64>,
    /// Share of the recorded samples (robot, joint) at the torque limit (None without one).
    pub saturated_share: Option<f64>,
    /// Peak |q̇| recorded (rad/s).
    pub peak_abs_dq: Option<f64>,
    /// Sim time the run diverged at (s).
    pub diverged_at_s: Option<f64>,
    /// The largest formation error from the end of the last chaos fault on (rad; None
    /// without faults, or when one of them lasts the whole run).
    #[serde(default)]
    pub peak_error_after_faults: Option<f64>,
    /// Its folder under the output folder.
    pub dir: String,
}

/// `fleet sweep`: runs the grid, writes the outputs and returns the points in grid order.
pub fn run(a: &SweepArgs) -> Result<Vec<Point>> {
    if !(a.tolerance.is_finite() && a.tolerance > 0.0) {
        bail!("--tolerance {}: must be a positive number of radians", a.tolerance);
    }
    let params = a.params.iter().map(|p| Param::parse(p)).collect::<Result<Vec<_>>>()?;
    for (i, p) in params.iter().enumerate() {
        if params[..i].iter().any(|q| q.path == p.path) {
            bail!("--param {}: given twice", p.path);
        }
    }
    let grid = params::grid(&params)?;
    let mut base = crate::sim::read_file(&a.scenario)?;
    if let Some(h) = a.horizon {
        if !(h.is_finite() && h > 0.0) {
            bail!("--horizon {h}: must be a positive number of seconds");
        }
        base = base.with_horizon(h);
    }
    validate(base.clone()).with_context(|| format!("invalid scenario {}", a.scenario.display()))?;
    let base = toml::Value::try_from(&base).context("the scenario as TOML")?;
    let axes = plot::Axes::choose(&params, &a.axes)?;
    std::fs::create_dir_all(a.out.join("points"))
        .with_context(|| format!("creating {}", a.out.join("points").display()))?;
    let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())).max(1);
    let bar = ProgressBar::new(grid.len() as u64);
    bar.set_style(
        ProgressStyle::with_template("sweep [{bar:30}] {pos}/{len} points ({elapsed}, ~{eta} left) {msg}")
            .expect("static template")
            .progress_chars("=> "),
    );
    let (next, resumed) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let results: Mutex<Vec<Option<Point>>> = Mutex::new(vec![None; grid.len()]);
    let failure: Mutex<Option<anyhow::Error>> = Mutex::new(None);
    std::thread::scope(|sc| {
        for _ in 0..jobs.min(grid.len()) {
            sc.spawn(|| {
                loop {
                    let k = next.fetch_add(1, Ordering::Relaxed);
                    let Some(values) = grid.get(k) else { break };
                    match point(a, &base, &params, k, values) {
                        Ok((p, again)) => {
                            if again {
                                resumed.fetch_add(1, Ordering::Relaxed);
                            }
                            if let Ok(mut r) = results.lock() {
                                r[k] = Some(p);
                            }
                        }
                        Err(e) => {
                            if let Ok(mut f) = failure.lock() {
                                f.get_or_insert(e);
                            }
                            next.store(grid.len(), Ordering::Relaxed);
                        }
                    }
                    bar.inc(1);
                }
            });
        }
    });
    bar.finish_and_clear();
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e.context("the sweep stopped (points done so far are kept and not run again)"));
    }
    let points: Vec<Point> = results.into_inner().unwrap_or_default().into_iter().flatten().collect();
    if points.iter().all(|p| p.status == Status::Refused) {
        bail!(
            "every point of the sweep was refused, e.g. point 0: {}",
            points.first().and_then(|p| p.refused.clone()).unwrap_or_default()
        );
    }
    write_outputs(a, &params, &points, &axes)?;
    let count = |s: Status| points.iter().filter(|p| p.status == s).count();
    println!(
        "{} points ({} run before and kept): {} ok, {} not converged (error at T ≥ {:e} rad), {} DIVERGED, {} refused -> {}",
        points.len(),
        resumed.load(Ordering::Relaxed),
        count(Status::Ok),
        count(Status::NotConverged),
        a.tolerance,
        count(Status::Diverged),
        count(Status::Refused),
        a.out.join("report.md").display()
    );
    Ok(points)
}

/// The grid point `values`: its scenario, then its result (from its folder when it ran before
/// with the same scenario text; true then).
fn point(
    a: &SweepArgs,
    base: &toml::Value,
    params: &[Param],
    index: usize,
    values: &[toml::Value],
) -> Result<(Point, bool)> {
    let labels: Vec<String> = values.iter().map(params::label).collect();
    let mut p = Point {
        index,
        values: labels.clone(),
        status: Status::Refused,
        refused: None,
        formation_error_final: None,
        distance_to_q_star_final: None,
        settling_time_s: None,
        settling_time_q_star_s: None,
        peak_abs_torque: None,
        saturated_share: None,
        peak_abs_dq: None,
        diverged_at_s: None,
        peak_error_after_faults: None,
        dir: String::new(),
    };
    let (text, s) = match scenario_of(base, params, values, &a.derived) {
        Ok(x) => x,
        Err(e) => {
            p.refused = Some(format!("{e:#}"));
            return Ok((p, false));
        }
    };
    let dir = Path::new("points").join(format!("{:016x}", fnv1a(text.as_bytes())));
    p.dir = dir.display().to_string();
    let folder = a.out.join(&dir);
    let done = folder.join("point.json");
    if std::fs::read_to_string(folder.join("scenario.toml")).is_ok_and(|t| t == text)
        && let Some(mut old) = std::fs::read_to_string(&done).ok().and_then(|t| serde_json::from_str::<Point>(&t).ok())
        && old.refused.is_none()
    {
        // The same scenario text ran before: its result, under this grid's index.
        old.index = index;
        old.values = labels;
        return Ok((old, true));
    }
    std::fs::create_dir_all(&folder).with_context(|| format!("creating {}", folder.display()))?;
    std::fs::write(folder.join("scenario.toml"), &text)?;
    // As `fleet sim` runs it (crate::sim::run_with_progress), on one thread.
    let rec = formation_sim::run(&s, &RunOptions { settling_history: true, threads: 1, ..Default::default() });
    let metrics = rec.metrics(&s);
    measure(&mut p, &s, &rec, &metrics, a.tolerance);
    let mut m = serde_json::to_value(&metrics)?;
    m["sweep"] = serde_json::to_value(&p)?;
    std::fs::write(folder.join("metrics.json"), serde_json::to_vec_pretty(&m)?)?;
    // Last, so that a point interrupted before it is run again.
    std::fs::write(&done, serde_json::to_vec_pretty(&p)?)?;
    Ok((p, false))
}

/// The scenario of a grid point: the base with every parameter set, as the TOML text a user
/// can run with `fleet sim`, and validated.
fn scenario_of(
    base: &toml::Value,
    params: &[Param],
    values: &[toml::Value],
    derived: &[Derived],
) -> Result<(String, Scenario)> {
    let with = |as_pair: bool| -> Result<toml::Value> {
        let mut v = base.clone();
        for (p, x) in params.iter().zip(values) {
            params::set(&mut v, &p.path, x, as_pair).with_context(|| format!("{}={}", p.path, params::label(x)))?;
        }
        for d in derived {
            let of = params::number_at(&v, &d.of).with_context(|| format!("{d}: `{}` is not a number", d.of))?;
            params::set(&mut v, &d.path, &toml::Value::Float(d.factor * of), as_pair)?;
        }
        Ok(v)
    };
    let mut text = toml::to_string(&with(false)?)?;
    let mut file = ScenarioFile::parse(&text);
    if file.is_err() {
        // A number for an absent per-joint field (plant.torque_limit=300): [300, 300].
        let t = toml::to_string(&with(true)?)?;
        if let Ok(f) = ScenarioFile::parse(&t) {
            (text, file) = (t, Ok(f));
        }
    }
    let s = validate(file?)?;
    Ok((text, s))
}

/// A point's numbers from its run.
fn measure(p: &mut Point, s: &Scenario, rec: &Recording, m: &formation_sim::Metrics, tolerance: f64) {
    let fe = rec.formation_error_final;
    p.formation_error_final = Some(fe);
    p.distance_to_q_star_final = m.distance_to_q_star_final;
    p.status = match &rec.end {
        Some(formation_sim::record::End::Diverged(d)) => {
            p.diverged_at_s = Some(d.t_s);
            Status::Diverged
        }
        _ if fe < tolerance => Status::Ok,
        _ => Status::NotConverged,
    };
    // The formation error below the tolerance from then on.
    p.settling_time_s = match rec.formation_error.iter().rposition(|e| e.is_nan() || *e >= tolerance) {
        None => rec.times.first().copied(),
        Some(i) => rec.times.get(i + 1).copied(),
    };
    p.settling_time_q_star_s = m
        .settling_time_q_star_s
        .as_ref()
        .and_then(|v| v.iter().flatten().try_fold(0.0f64, |acc, t| t.map(|t| acc.max(t))));
    let faults_end = s.chaos.faults.iter().map(|f| f.until_s).fold(f64::NAN, f64::max);
    p.peak_error_after_faults = (faults_end.is_finite()).then(|| {
        rec.times
            .iter()
            .zip(&rec.formation_error)
            .filter(|(t, _)| **t >= faults_end - 1e-12)
            .map(|(_, e)| *e)
            .fold(0.0, |m: f64, e| if e.is_nan() || m.is_nan() { f64::NAN } else { m.max(e) })
    });
    p.peak_abs_torque = Some(rec.max_abs_torque.iter().flatten().fold(0.0, |a: f64, &t| a.max(t)));
    p.peak_abs_dq = Some(rec.rows.iter().flat_map(|r| r.dq).fold(0.0, |a: f64, d| a.max(d.abs())));
    p.saturated_share = s.torque_limit.map(|limit| {
        let (mut at, mut all) = (0usize, 0usize);
        for r in rec.rows.iter().filter(|r| r.tau.iter().all(|t| t.is_finite())) {
            for j in 0..2 {
                all += 1;
                if r.tau[j].abs() >= limit[j] * (1.0 - 1e-9) {
                    at += 1;
                }
            }
        }
        if all == 0 { 0.0 } else { at as f64 / all as f64 }
    });
}

/// FNV-1a, 64 bits: a point's folder name from its scenario text (stable across builds).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

fn write_outputs(a: &SweepArgs, params: &[Param], points: &[Point], axes: &plot::Axes) -> Result<()> {
    let opt = |x: Option<f64>| x.map_or_else(String::new, |v| format!("{v:e}"));
    let mut csv = String::from("index,");
    for p in params {
        csv.push_str(&csv_field(&p.path));
        csv.push(',');
    }
    csv.push_str(
        "status,formation_error_final,distance_to_q_star_final,settling_time_s,settling_time_q_star_s,\
         peak_abs_torque,saturated_share,peak_abs_dq,diverged_at_s,peak_error_after_faults,refused,dir\n",
    );
    for p in points {
        csv.push_str(&format!("{},", p.index));
        for v in &p.values {
            csv.push_str(&csv_field(v));
            csv.push(',');
        }
        csv.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            p.status.as_str(),
            opt(p.formation_error_final),
            opt(p.distance_to_q_star_final),
            opt(p.settling_time_s),
            opt(p.settling_time_q_star_s),
            opt(p.peak_abs_torque),
            opt(p.saturated_share),
            opt(p.peak_abs_dq),
            opt(p.diverged_at_s),
            opt(p.peak_error_after_faults),
            csv_field(p.refused.as_deref().unwrap_or_default()),
            p.dir
        ));
    }
    std::fs::write(a.out.join("sweep.csv"), csv)?;
    let json = serde_json::json!({
        "scenario": a.scenario.display().to_string(),
        "tolerance": a.tolerance,
        "horizon_s": a.horizon,
        "derived": a.derived,
        "params": params.iter().map(|p| serde_json::json!({
            "path": p.path, "values": p.values.iter().map(params::label).collect::<Vec<_>>()
        })).collect::<Vec<_>>(),
        "points": points,
    });
    std::fs::write(a.out.join("sweep.json"), serde_json::to_vec_pretty(&json)?)?;
    let pictures = if a.no_figures || !formation_sim::output::plots::font_ready() {
        Vec::new()
    } else {
        plot::draw(&a.out, params, points, axes, a.tolerance)?
    };
    std::fs::write(a.out.join("report.md"), report(a, params, points, axes, &pictures))?;
    Ok(())
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) { format!("\"{}\"", s.replace('"', "\"\"")) } else { s.to_string() }
}

fn report(a: &SweepArgs, params: &[Param], points: &[Point], axes: &plot::Axes, pictures: &[PathBuf]) -> String {
    let count = |s: Status| points.iter().filter(|p| p.status == s).count();
    let mut md = format!(
        "# Sweep of {}\n\n{} points: **{} ok** (formation error at T below {:e} rad), {} not converged, **{} diverged**, \
         {} refused. Each point ran in process as `fleet sim` runs its `points/<id>/scenario.toml`{}.\n\n",
        a.scenario.display(),
        points.len(),
        count(Status::Ok),
        a.tolerance,
        count(Status::NotConverged),
        count(Status::Diverged),
        count(Status::Refused),
        a.horizon.map_or_else(String::new, |h| format!(" (horizon {h} s)"))
    );
    md.push_str("Parameters:\n\n");
    for p in params {
        let v: Vec<String> = p.values.iter().map(params::label).collect();
        md.push_str(&format!("- `{}`: {}\n", p.path, v.join(", ")));
    }
    for d in &a.derived {
        md.push_str(&format!("- {d} at every point\n"));
    }
    for pic in pictures {
        let name = pic.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        md.push_str(&format!("\n![{name}]({name})\n"));
    }
    if let Some(caption) = axes.caption(params) {
        md.push_str(&format!("\n{caption}\n"));
    }
    md.push_str("\n| # |");
    for p in params {
        md.push_str(&format!(" `{}` |", p.path));
    }
    let after = points.iter().any(|p| p.peak_error_after_faults.is_some());
    md.push_str(" outcome | error at T (rad) | settled (s) | peak \\|τ\\| (N·m) | saturated | peak \\|q̇\\| (rad/s) |");
    if after {
        md.push_str(" peak error after the faults (rad) |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(params.len()));
    md.push_str("---|---:|---:|---:|---:|---:|");
    if after {
        md.push_str("---:|");
    }
    md.push('\n');
    let num = |x: Option<f64>, f: &dyn Fn(f64) -> String| x.map_or_else(|| "-".to_string(), f);
    for p in points {
        md.push_str(&format!("| {} |", p.index));
        for v in &p.values {
            md.push_str(&format!(" {v} |"));
        }
        let outcome = match (p.status, p.diverged_at_s, &p.refused) {
            (Status::Diverged, Some(t), _) => format!("**DIVERGED** at {t} s"),
            (Status::Refused, _, Some(why)) => format!("refused: {}", why.replace('|', "\\|").replace('\n', " ")),
            (s, _, _) => s.as_str().to_string(),
        };
        md.push_str(&format!(
            " {outcome} | {} | {} | {} | {} | {} |",
            num(p.formation_error_final, &|x| format!("{x:.2e}")),
            num(p.settling_time_s.filter(|_| p.status == Status::Ok), &|x| format!("{x:.2}")),
            num(p.peak_abs_torque, &|x| format!("{x:.0}")),
            num(p.saturated_share, &|x| format!("{:.1} %", x * 100.0)),
            num(p.peak_abs_dq, &|x| format!("{x:.2}")),
        ));
        if after {
            md.push_str(&format!(" {} |", num(p.peak_error_after_faults, &|x| format!("{x:.2e}"))));
        }
        md.push('\n');
    }
    md
}
