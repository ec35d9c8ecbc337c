//! `fleet reproduce`: every paper scenario of Section 4, one report with all figures, the
//! finite-time versus non-finite-time comparison (Fig 5) and Tables 2 and 3.

use crate::cli::ReproduceArgs;
use anyhow::{Context, Result};
use formation_core::scenario::Scenario;
use formation_sim::Recording;
use formation_sim::output::{self as report, plots};
use std::fmt::Write;

/// The paper scenarios, in report order.
pub const PAPER: &[&str] = &[
    "h1-g1-ft",
    "h1-g1-nft",
    "h2-g1-ft",
    "h2-g1-nft",
    "h3-g1-ft",
    "h3-g1-nft",
    "h4-g1-ft",
    "h4-g2-ft",
    "h4-g2-b1",
    "h4-g2-b2",
];

/// The earliest recorded time after which the formation error stays below `thr` (s).
pub fn time_below(rec: &Recording, thr: f64) -> Option<f64> {
    let last_above = rec.formation_error.iter().rposition(|&e| e >= thr);
    match last_above {
        None => Some(0.0),
        Some(k) if k + 1 < rec.times.len() => Some(rec.times[k + 1]),
        Some(_) => None,
    }
}

/// Mirror check of Remark 3 for a bipartite run: max over i in the φ = -1 group and j in the
/// φ = +1 group of ‖r_i(T) + r_j(T)‖, and the size of the common offset ‖c‖ = mean ‖r_j(T)‖.
pub fn mirror_check(s: &Scenario, rec: &Recording) -> (f64, f64) {
    let last = rec.times.len() - 1;
    let r = |i: usize| {
        let q = rec.at(last, i).q;
        nalgebra::Vector2::new(q[0], q[1]) - s.robots[i].h
    };
    let neg: Vec<usize> = (0..s.len()).filter(|&i| s.gauge.phi[i] < 0.0).collect();
    let pos: Vec<usize> = (0..s.len()).filter(|&i| s.gauge.phi[i] > 0.0).collect();
    let mut worst = 0.0f64;
    for &i in &neg {
        for &j in &pos {
            worst = worst.max((r(i) + r(j)).norm());
        }
    }
    let c = pos.iter().map(|&j| r(j).norm()).sum::<f64>() / pos.len().max(1) as f64;
    (worst, c)
}

struct Run {
    s: Scenario,
    rec: Recording,
    /// The continuous-time controller's run (`--controller both`).
    cont: Option<Recording>,
    /// The sampled run with dopri5 at rtol 1e-10 (`--controller both`).
    accurate: Option<Recording>,
}

/// The scenarios of the sampling study.
pub const STUDY: &[&str] = &["h1-g1-nft", "h4-g2-ft"];
/// Its control periods (s).
pub const STUDY_PERIODS: &[f64] = &[1e-3, 5e-4, 1e-4];

/// Runs `jobs` (closures giving a Recording) on `threads` threads, in the order given (put the
/// longest first), printing a line as each ends.
fn run_all(jobs: Vec<(String, Box<dyn FnOnce() -> Recording + Send + '_>)>, threads: usize) -> Vec<Recording> {
    let n = jobs.len();
    let queue = std::sync::Mutex::new(jobs.into_iter().enumerate().collect::<Vec<_>>().into_iter());
    let done = std::sync::Mutex::new((0..n).map(|_| None).collect::<Vec<Option<Recording>>>());
    std::thread::scope(|sc| {
        for _ in 0..threads.clamp(1, n.max(1)) {
            sc.spawn(|| {
                loop {
                    let next = queue.lock().expect("queue").next();
                    let Some((k, (label, job))) = next else { break };
                    let rec = job();
                    println!(
                        "{label:>22}: formation error at T = {:.3e} rad, wall {:.2} s{}",
                        rec.formation_error_final,
                        rec.wall_time_s,
                        if rec.end.is_some() { format!(" ({})", rec.outcome()) } else { String::new() }
                    );
                    done.lock().expect("results")[k] = Some(rec);
                }
            });
        }
    });
    done.into_inner().expect("results").into_iter().map(|r| r.expect("every job ran")).collect()
}

/// `fleet reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    if a.readme.is_some() && a.controller != "both" {
        anyhow::bail!("--readme: the agreement table needs --controller both (it compares the two)");
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let both = a.controller == "both";
    let mut files = Vec::new();
    for name in PAPER {
        let (mut file, shown) = crate::paper::read(a.scenarios.as_deref(), name)?;
        if a.controller == "continuous" {
            file = continuous(file, &a);
        }
        let s =
            formation_core::scenario::validate(file.clone()).with_context(|| format!("invalid scenario {shown}"))?;
        files.push((file, s));
    }
    let mut variants = Vec::new(); // (label, scenario), longest first
    if both {
        for (f, _) in &files {
            variants.push((
                format!("{} continuous", f.name),
                formation_core::scenario::validate(continuous(f.clone(), &a))?,
            ));
        }
        for (f, _) in &files {
            let mut acc = f.clone();
            acc.simulation.integrator = "dopri5".into();
            acc.simulation.rtol = 1e-10;
            acc.simulation.atol = 1e-12;
            variants.push((format!("{} dopri5", f.name), formation_core::scenario::validate(acc)?));
        }
    }
    for (f, s) in &files {
        variants.push((format!("{} {}", f.name, s.sim.controller.as_str()), s.clone()));
    }
    let threads = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    println!(
        "{} runs on {threads} threads{}",
        variants.len(),
        if both { " (the continuous ones take minutes)" } else { "" }
    );
    let jobs = variants
        .iter()
        .map(|(label, s)| {
            let job: Box<dyn FnOnce() -> Recording + Send> =
                Box::new(move || formation_sim::run(s, &Default::default()));
            (label.clone(), job)
        })
        .collect();
    let mut recs = run_all(jobs, threads).into_iter();
    let n = files.len();
    let conts: Vec<Recording> = if both { recs.by_ref().take(n).collect() } else { Vec::new() };
    let accs: Vec<Recording> = if both { recs.by_ref().take(n).collect() } else { Vec::new() };
    let mut conts = conts.into_iter();
    let mut accs = accs.into_iter();
    let mut runs = Vec::new();
    for ((_, s), rec) in files.into_iter().zip(recs) {
        let metrics = serde_json::to_value(rec.metrics(&s))?;
        report::write_run(&a.out.join(&s.name), &s, &rec, &metrics, !a.no_figures)?;
        let cont = conts.next();
        if let Some(c) = &cont {
            let cs = &variants.iter().find(|(l, _)| *l == format!("{} continuous", s.name)).expect("variant").1;
            let metrics = serde_json::to_value(c.metrics(cs))?;
            report::write_run(&a.out.join(format!("{}-continuous", s.name)), cs, c, &metrics, false)?;
        }
        runs.push(Run { s, rec, cont, accurate: accs.next() });
    }
    let figures = !a.no_figures && plots::font_ready();
    if figures {
        for h in ["h1", "h2", "h3"] {
            let ft = find(&runs, &format!("{h}-g1-ft"));
            let nft = find(&runs, &format!("{h}-g1-nft"));
            let fig = plots::error_curves(
                format!("Fig 5 ({}): formation error, finite-time vs non-finite-time", h.to_uppercase()),
                &[("finite-time".into(), &ft.rec), ("non-finite-time".into(), &nft.rec)],
            );
            plots::save(&fig, &a.out, &format!("fig5_{h}"), (1000, 500))?;
        }
    }
    let studies = if both && !a.no_study {
        let mut out = Vec::new();
        for name in STUDY {
            let (mut file, _) = crate::paper::read(a.scenarios.as_deref(), name)?;
            file.simulation.rtol = a.continuous_rtol;
            file.simulation.atol = a.continuous_atol;
            let st = formation_sim::study::sampling_study(&file, STUDY_PERIODS, a.study_window)
                .with_context(|| format!("sampling study of {name}"))?;
            println!(
                "{:>22}: sampled vs continuous over [0, 1] s: {}",
                format!("{name} study"),
                st.rows
                    .iter()
                    .map(|r| format!("{:.3e} rad at {} ms", r.max_q_difference_first_s, r.control_period_s * 1e3))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            if figures {
                let fig = plots::LogCurves {
                    title: format!("{name}: max |q sampled - q continuous| per control period"),
                    y_desc: "max over robots and joints (rad)".into(),
                    curves: st
                        .rows
                        .iter()
                        .map(|r| (format!("T = {} ms", r.control_period_s * 1e3), r.curve.clone()))
                        .collect(),
                    floor: None,
                    reference: None,
                    marks: Vec::new(),
                };
                plots::save(&fig, &a.out, &format!("sampling_{name}"), (1000, 500))?;
            }
            out.push(st);
        }
        std::fs::write(a.out.join("sampling_study.json"), serde_json::to_string_pretty(&out)?)
            .with_context(|| format!("writing {}/sampling_study.json", a.out.display()))?;
        out
    } else {
        Vec::new()
    };
    let mut text = combined_report(&runs, figures);
    if both {
        let _ = writeln!(
            text,
            "## The continuous-time law beside the sampled controller
"
        );
        let _ = writeln!(
            text,
            "The same law evaluated inside the integrator (`simulation.controller = \"continuous\"`: θ̂ and s̄ \
             states of one ODE, Dormand-Prince at rtol {:e}, atol {:e}, sig^α band {:e}) and sampled at 1 kHz with \
             the torque held (the fleet's controller). Runs in `<scenario>-continuous/`.\n",
            a.continuous_rtol, a.continuous_atol, runs[0].s.sim.continuous_sig_band
        );
        text.push_str(&agreement_table(&runs));
        if !studies.is_empty() {
            text.push_str(&study_section(&studies, figures));
        }
    }
    std::fs::write(a.out.join("report.md"), &text).with_context(|| format!("writing {}/report.md", a.out.display()))?;
    println!("report: {}", a.out.join("report.md").display());
    if let Some(readme) = &a.readme {
        rewrite_readme(readme, &agreement_table(&runs))?;
        println!("agreement table rewritten in {}", readme.display());
    }
    Ok(())
}

/// The scenario with the continuous controller at the tolerances of `a`.
fn continuous(
    mut f: formation_core::scenario::ScenarioFile,
    a: &ReproduceArgs,
) -> formation_core::scenario::ScenarioFile {
    f.simulation.controller = "continuous".into();
    f.simulation.rtol = a.continuous_rtol;
    f.simulation.atol = a.continuous_atol;
    f
}

const BEGIN: &str = "<!-- agreement:begin (fleet reproduce --readme docs/results.md) -->";
const END: &str = "<!-- agreement:end -->";

/// Replaces the text between the agreement markers of a README.
fn rewrite_readme(path: &std::path::Path, table: &str) -> Result<()> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let (Some(b), Some(e)) = (text.find(BEGIN), text.find(END)) else {
        anyhow::bail!("{}: no `{BEGIN}` ... `{END}` block to rewrite", path.display());
    };
    if e < b {
        anyhow::bail!("{}: the agreement markers are out of order", path.display());
    }
    let new = format!("{}{BEGIN}\n{table}{}", &text[..b], &text[e..]);
    std::fs::write(path, new).with_context(|| format!("writing {}", path.display()))
}

/// The latest time at which some coordinate enters the 2e-5 band around q* for good (the whole
/// formation settled), or None when some coordinate never does (or q* is not defined).
fn settled_q_star(rec: &Recording) -> Option<f64> {
    let st = rec.settling_time_q_star_s.as_ref()?;
    st.iter().flat_map(|r| r.iter().copied()).try_fold(0.0f64, |m, t| t.map(|t| m.max(t)))
}

fn sci(x: Option<f64>) -> String {
    x.map_or("–".into(), |v| format!("{v:.1e}"))
}

fn secs(x: Option<f64>) -> String {
    x.map_or("never".into(), |v| format!("{v:.1}"))
}

/// Per scenario, sampled beside continuous, and the integration figures the README states.
fn agreement_table(runs: &[Run]) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "| scenario | RK4 vs dopri5, max \\|Δq\\| (rad) | sampled vs continuous, max \\|Δq\\| (rad) at t (s) | \\|Δq\\| at T | formation error at T, sampled / continuous | distance to q* at T, sampled / continuous | error < 1e-3 from (s) | settled to q* ± 2e-5 (s) | wall (s) |"
    );
    let _ = writeln!(o, "|---|---:|---:|---:|---:|---:|---:|---:|---:|");
    for r in runs {
        let (Some(c), Some(acc)) = (&r.cont, &r.accurate) else { continue };
        let rk = formation_sim::output::max_state_difference(&r.rec, acc).q;
        let curve = formation_sim::study::q_difference(&r.rec, c);
        let (dmax, at) = formation_sim::study::max_until(&curve, f64::INFINITY).unwrap_or((f64::NAN, 0.0));
        let d_end = curve.last().map_or(f64::NAN, |x| x.1);
        let m = r.rec.metrics(&r.s);
        let mc = c.metrics(&r.s);
        let _ = writeln!(
            o,
            "| {} | {rk:.1e} | {dmax:.2} at {at:.1} | {d_end:.1e} | {:.1e} / {:.1e} | {} / {} | {} / {} | {} / {} | {:.1} / {:.1} |",
            r.s.name,
            r.rec.formation_error_final,
            c.formation_error_final,
            sci(m.distance_to_q_star_final),
            sci(mc.distance_to_q_star_final),
            secs(time_below(&r.rec, 1e-3)),
            secs(time_below(c, 1e-3)),
            secs(settled_q_star(&r.rec)),
            secs(settled_q_star(c)),
            r.rec.wall_time_s,
            c.wall_time_s,
        );
    }
    let _ = writeln!(
        o,
        "\nSampled: 1 kHz, torque held, RK4 at 1 ms (the scenario files); RK4 vs dopri5 is the sampled law with \
         the plant integrated by dopri5 at rtol 1e-10. Continuous: the law inside the integrator. \
         \"settled to q*\" is the last coordinate to enter the 2e-5 band around the analytic end point for good \
         (– and never: q* undefined, tracking, or not within the band at T). Regenerate with \
         `fleet reproduce --readme docs/results.md`.\n"
    );
    o
}

fn study_section(studies: &[formation_sim::study::SamplingStudy], figures: bool) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "### Sampling study
"
    );
    let _ = writeln!(
        o,
        "Sampled runs at control periods 1, 0.5 and 0.1 ms (plant RK4 at dt = T) against the continuous run, \
         max over robots and joints of |q_sampled − q_continuous| at every {} ms (`sampling_study.json`).\n",
        studies.first().map_or(1.0, |s| s.record_every_s * 1e3)
    );
    let _ = writeln!(
        o,
        "| scenario | T (ms) | max over [0, 1] s (rad) | fall from the previous T | max over [0, {}] s (rad) at t (s) | formation error at the window's end, sampled (continuous) |",
        studies.first().map_or(0.0, |s| s.window_s)
    );
    let _ = writeln!(o, "|---|---:|---:|---:|---:|---:|");
    for st in studies {
        let ratios = st.ratios();
        for (k, r) in st.rows.iter().enumerate() {
            let fall = if k == 0 { "–".into() } else { format!("{:.2}×", ratios[k - 1]) };
            let _ = writeln!(
                o,
                "| {} | {} | {:.3e} | {fall} | {:.3e} at {:.2} | {:.2e} ({:.2e}) |",
                st.scenario,
                r.control_period_s * 1e3,
                r.max_q_difference_first_s,
                r.max_q_difference,
                r.at_s,
                r.formation_error_end,
                st.continuous_formation_error_end
            );
        }
    }
    let _ = writeln!(o);
    if figures {
        for st in studies {
            img(&mut o, &format!("sampling_{}", st.scenario), &format!("Sampling study, {}", st.scenario));
        }
    }
    o
}

fn find<'a>(runs: &'a [Run], name: &str) -> &'a Run {
    runs.iter().find(|r| r.s.name == name).expect("every paper scenario ran")
}

fn img(out: &mut String, path: &str, caption: &str) {
    let _ = writeln!(out, "![{caption}]({path}.png)\n\n*{caption}* ([SVG]({path}.svg))\n");
}

fn combined_report(runs: &[Run], figures: bool) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "# Reproduction of Section 4\n");
    let _ = writeln!(
        o,
        "Every scenario is a file in `scenarios/paper/` (graphs, initial conditions and θ̂(0) chosen once, see the \
         files and README); the gains are the paper's. Sampled-data control at 1 kHz with RK4 plant steps of 1 ms.\n"
    );
    let _ = writeln!(
        o,
        "| scenario | protocol | Φ | formation error at T (rad) | max speed at T (rad/s) | error < 1e-3 from (s) | peak torque (N·m) | wall (s) |"
    );
    let _ = writeln!(o, "|---|---|---|---:|---:|---:|---:|---:|");
    for r in runs {
        let phi = if r.s.gauge.is_identity() { "I" } else { "diag(-1,-1,-1,1,...)" };
        let speed = r.rec.final_state.iter().map(|x| (x.dq[0].powi(2) + x.dq[1].powi(2)).sqrt()).fold(0.0, f64::max);
        let peak = r.rec.max_abs_torque.iter().flat_map(|t| t.iter().copied()).fold(0.0, f64::max);
        let below = time_below(&r.rec, 1e-3).map_or("never".into(), |t| format!("{t:.2}"));
        let _ = writeln!(
            o,
            "| [{n}]({n}/report.md) | {} | {phi} | {:.3e} | {:.3e} | {below} | {peak:.0} | {:.3} |",
            r.s.protocol.as_str(),
            r.rec.formation_error_final,
            speed,
            r.rec.wall_time_s,
            n = r.s.name
        );
    }
    let stalled: Vec<&str> =
        runs.iter().filter(|r| r.rec.formation_error_final >= 1e-3).map(|r| r.s.name.as_str()).collect();
    if !stalled.is_empty() {
        let _ = writeln!(
            o,
            "\nScenarios whose formation error at T is not below 1e-3: {} (see their reports).",
            stalled.join(", ")
        );
    }

    let _ = writeln!(o, "\n## 4.1 Finite-time formation under G1 (Fig 4) and the comparison (Fig 5)\n");
    if figures {
        for (h, what) in [("h1", "H1, octagon"), ("h2", "H2, number 4"), ("h3", "H3, double square")] {
            img(&mut o, &format!("{h}-g1-ft/plane"), &format!("Fig 4: {what}, finite-time"));
        }
        for h in ["h1", "h2", "h3"] {
            img(
                &mut o,
                &format!("fig5_{h}"),
                &format!("Fig 5: {}, formation error, finite-time vs non-finite-time", h.to_uppercase()),
            );
        }
    }
    let _ = writeln!(o, "### Table 2: iterations of 0.15 s to stabilise within 2e-5, finite-time\n");
    for h in ["h1", "h2", "h3"] {
        let r = find(runs, &format!("{h}-g1-ft"));
        let _ = writeln!(o, "**{}**\n\n{}", h.to_uppercase(), report::markdown_settling(&r.rec, true));
    }
    let _ = writeln!(o, "### Table 3: the same, non-finite-time (K2 = 0, β ε; ERRATA 10)\n");
    for h in ["h1", "h2", "h3"] {
        let r = find(runs, &format!("{h}-g1-nft"));
        let _ = writeln!(o, "**{}**\n\n{}", h.to_uppercase(), report::markdown_settling(&r.rec, true));
    }
    let _ = writeln!(o, "### Does finite-time settle earlier?\n");
    let _ = writeln!(
        o,
        "| formation | mean settling FT (s) | mean settling NFT (s) | coordinates where FT settles earlier | error < 1e-3 FT / NFT (s) | error < 1e-5 FT / NFT (s) |\n|---|---:|---:|---:|---:|---:|"
    );
    for h in ["h1", "h2", "h3"] {
        let ft = &find(runs, &format!("{h}-g1-ft")).rec;
        let nft = &find(runs, &format!("{h}-g1-nft")).rec;
        let (mf, mn, earlier, total) = compare_settling(ft, nft);
        let f = |x: Option<f64>| x.map_or("never".into(), |t| format!("{t:.2}"));
        let _ = writeln!(
            o,
            "| {} | {} | {} | {earlier} of {total} | {} / {} | {} / {} |",
            h.to_uppercase(),
            f(mf),
            f(mn),
            f(time_below(ft, 1e-3)),
            f(time_below(nft, 1e-3)),
            f(time_below(ft, 1e-5)),
            f(time_below(nft, 1e-5))
        );
    }
    let _ = writeln!(o, "\n(Mean over the coordinates that settle in both runs.)\n");

    let _ = writeln!(o, "## 4.2 H4 under G1 and the bipartite G2 (Figs 6-8)\n");
    if figures {
        img(&mut o, "h4-g1-ft/plane", "Fig 6a: H4 under G1");
        img(&mut o, "h4-g2-ft/plane", "Fig 6b: H4 under G2, robots 1-3 mirrored");
        img(&mut o, "h4-g1-ft/displacements", "Fig 7a: displacements under G1");
        img(&mut o, "h4-g2-ft/displacements", "Fig 7b: displacements under G2");
        img(&mut o, "h4-g1-ft/velocities", "Fig 8a: velocities under G1");
        img(&mut o, "h4-g2-ft/velocities", "Fig 8b: velocities under G2");
    }
    let g2 = find(runs, "h4-g2-ft");
    let (worst, c) = mirror_check(&g2.s, &g2.rec);
    let _ = writeln!(
        o,
        "Remark 3 check: under G2 every robot of {{1, 2, 3}} ends at r_i = −c and every robot of {{4, ..., 8}} at \
         r_j = +c, with ‖c‖ = {c:.3} rad and max ‖r_i + r_j‖ = {worst:.2e} rad: robots 1-3 are mirrored through the \
         common offset.\n"
    );

    let _ = writeln!(o, "## 4.3 Tender tracking of J(t) with H4 under G2 (Figs 10-12)\n");
    for (name, what) in [("h4-g2-b1", "B1"), ("h4-g2-b2", "B2")] {
        let r = find(runs, name);
        if figures {
            img(&mut o, &format!("{name}/plane"), &format!("Fig 10: composite formation with tender {what}"));
            img(&mut o, &format!("{name}/displacements"), &format!("Fig 11: displacements, tender {what}"));
            img(&mut o, &format!("{name}/velocities"), &format!("Fig 12: velocities, tender {what}"));
        }
        let _ = writeln!(o, "**Tender {what}**\n\n{}", report::markdown_tracking(&r.rec));
    }
    let _ = writeln!(
        o,
        "The literal ‖r_i − b_i J‖ stays near the size of the common offset even when tracking is perfect (ERRATA \
         13); the formation error of r̄ and the velocity error are the quantities the law drives to zero. The \
         polygons of H3 and H4 are used as printed and are not concentric (ERRATA 9).\n"
    );
    o
}

/// (mean FT, mean NFT, coordinates where FT settles earlier, coordinates compared).
fn compare_settling(ft: &Recording, nft: &Recording) -> (Option<f64>, Option<f64>, usize, usize) {
    let (Some(a), Some(b)) = (&ft.settling_time_s, &nft.settling_time_s) else {
        return (None, None, 0, 0);
    };
    let mut sa = 0.0;
    let mut sb = 0.0;
    let mut both = 0usize;
    let mut earlier = 0usize;
    let mut total = 0usize;
    for (ra, rb) in a.iter().zip(b) {
        for k in 0..2 {
            total += 1;
            match (ra[k], rb[k]) {
                (Some(x), Some(y)) => {
                    sa += x;
                    sb += y;
                    both += 1;
                    if x < y {
                        earlier += 1;
                    }
                }
                (Some(_), None) => earlier += 1,
                _ => {}
            }
        }
    }
    if both == 0 {
        return (None, None, earlier, total);
    }
    (Some(sa / both as f64), Some(sb / both as f64), earlier, total)
}
