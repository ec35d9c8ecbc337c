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
}

/// `fleet reproduce`.
pub fn run(a: ReproduceArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let mut runs = Vec::new();
    for name in PAPER {
        let path = a.scenarios.join(format!("{name}.toml"));
        let s = crate::load_scenario(&path)?;
        let rec = crate::sim::run_with_progress(&s, name);
        let metrics = serde_json::to_value(rec.metrics(&s))?;
        report::write_run(&a.out.join(name), &s, &rec, &metrics, !a.no_figures)?;
        println!(
            "{name:>10}: formation error at T = {:.3e} rad, wall {:.3} s",
            rec.formation_error_final, rec.wall_time_s
        );
        runs.push(Run { s, rec });
    }
    let figures = !a.no_figures && plots::font_ready();
    if figures {
        for h in ["h1", "h2", "h3"] {
            let ft = find(&runs, &format!("{h}-g1-ft"));
            let nft = find(&runs, &format!("{h}-g1-nft"));
            let fig = plots::ErrorCurves {
                title: format!("Fig 5 ({}): formation error, finite-time vs non-finite-time", h.to_uppercase()),
                curves: vec![("finite-time".into(), &ft.rec), ("non-finite-time".into(), &nft.rec)],
            };
            plots::save(&fig, &a.out, &format!("fig5_{h}"), (1000, 500))?;
        }
    }
    let text = combined_report(&runs, figures);
    std::fs::write(a.out.join("report.md"), text).with_context(|| format!("writing {}/report.md", a.out.display()))?;
    println!("report: {}", a.out.join("report.md").display());
    Ok(())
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
