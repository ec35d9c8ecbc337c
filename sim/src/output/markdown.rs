//! report.md of one run.

use crate::Recording;
use crate::record::End;
use formation_core::num::Compact;
use formation_core::scenario::Scenario;
use std::fmt::Write;

fn opt(x: Option<f64>, digits: usize) -> String {
    x.map_or_else(|| "—".into(), |v| format!("{v:.digits$}"))
}

/// Markdown table of settling times, robots as columns (Tables 2 and 3 layout).
pub fn settling_table(rec: &Recording, in_iterations: bool) -> String {
    let mut s = String::new();
    let Some(st) = &rec.settling_time_s else {
        return "(settling history not kept)\n".into();
    };
    let _ = write!(s, "| state |");
    for i in 1..=rec.n {
        let _ = write!(s, " robot {i} |");
    }
    let _ = write!(s, "\n|---|");
    for _ in 0..rec.n {
        let _ = write!(s, "---:|");
    }
    s.push('\n');
    for k in 0..2 {
        let _ = write!(s, "| q_i{} |", k + 1);
        for r in st {
            let v = if in_iterations { r[k].map(|t| t / crate::record::PAPER_STEP_S) } else { r[k] };
            let _ = write!(s, " {} |", opt(v, if in_iterations { 0 } else { 2 }));
        }
        s.push('\n');
    }
    s
}

/// The tracking table of a run.
pub fn tracking_table(rec: &Recording) -> String {
    let mut s = String::from(
        "| phase (s) | tracking robots | window (s) | formation error of r̄ | velocity error max ‖q̇ − bJ̇‖ | literal max ‖r − bJ‖ |\n|---|---|---|---:|---:|---:|\n",
    );
    for p in &rec.tracking {
        let who = if p.tracking_robots.is_empty() {
            "none".to_string()
        } else {
            p.tracking_robots.iter().map(|r| r.to_string()).collect::<Vec<_>>().join(", ")
        };
        let _ = writeln!(
            s,
            "| {:.1}–{:.1} | {who} | {:.1}–{:.1} | {:.3e} | {:.3e} | {:.3e} |",
            p.from_s, p.until_s, p.window_from_s, p.until_s, p.formation_error_r_bar, p.velocity_error, p.literal_error
        );
    }
    s
}

/// report.md for one run.
pub fn run_report(s: &Scenario, rec: &Recording, metrics: &serde_json::Value, figures: bool) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# {}\n", s.name);
    // How the run ended comes first: a diverged or stopped run must not read like a result.
    match &rec.end {
        None => {}
        Some(End::Diverged(d)) => {
            let _ = writeln!(
                out,
                "> **Outcome: DIVERGED** at t = {} s: robot {}, {}. The run stopped there; every figure, \
                 table and metric below covers [0, {} s] only and is not a result of the scenario.\n",
                Compact(d.t_s),
                d.robot,
                d.what,
                Compact(d.t_s)
            );
        }
        Some(End::Reflex(why)) => {
            let t = rec.times.last().copied().unwrap_or(0.0);
            let _ = writeln!(
                out,
                "> **Outcome: REFLEX** at t = {} s of {} s: {why}. The robots were stopped safely (braked, \
                 their state finite); what follows covers [0, {} s] only and is not a result of the scenario.\n",
                Compact(t),
                Compact(s.sim.horizon),
                Compact(t)
            );
        }
        Some(End::Aborted(why)) => {
            let t = rec.times.last().copied().unwrap_or(0.0);
            let _ = writeln!(
                out,
                "> **Outcome: ABORTED** at t = {} s of {} s: {why}. What follows covers [0, {} s] only.\n",
                Compact(t),
                Compact(s.sim.horizon),
                Compact(t)
            );
        }
    }
    let _ = writeln!(out, "{}\n", s.description);
    let _ = writeln!(
        out,
        "{} robots, protocol `{}`, horizon {} s, control period {} s, plant step {} s ({}), neighbour data `{}`.\n",
        s.len(),
        s.protocol.as_str(),
        s.sim.horizon,
        s.sim.control_period,
        s.sim.dt,
        s.sim.integrator.as_str(),
        // What the run used: a fleet says its own pattern (lockstep: previous-tick, whatever
        // the file says), an in-process run the scenario's.
        metrics["neighbour_data"].as_str().unwrap_or(s.sim.neighbour_pattern.as_str())
    );
    let _ = writeln!(out, "| metric | value |\n|---|---:|");
    let _ = writeln!(
        out,
        "| formation error at T (max over edges ‖φ_i r̄_i − φ_j r̄_j‖) | {:.3e} rad |",
        rec.formation_error_final
    );
    if let Some(c) = metrics.get("schedule_change_at_t").filter(|c| c.is_object()) {
        let _ = writeln!(
            out,
            "| formation error at t = {} s, the last recorded time of the tender phase that ends at T | {:.3e} rad |",
            Compact(c["before_t_s"].as_f64().unwrap_or(f64::NAN)),
            c["formation_error_before_t"].as_f64().unwrap_or(f64::NAN)
        );
    }
    let _ = writeln!(
        out,
        "| max speed at T (max_i ‖q̇_i‖) | {:.3e} rad/s |",
        metrics["max_speed_final"].as_f64().unwrap_or(f64::NAN)
    );
    let peak = rec.max_abs_torque.iter().flat_map(|t| t.iter().copied()).fold(0.0, f64::max);
    let _ = writeln!(out, "| peak torque max_ik abs(τ_ik) | {peak:.1} N·m |");
    let _ = writeln!(out, "| wall time | {:.3} s |", rec.wall_time_s);
    if let Some(acc) = metrics.get("accurate_mode") {
        let _ = writeln!(
            out,
            "| max abs(Δq) vs accurate mode (dopri5, rtol 1e-10) | {:.3e} rad |",
            acc["max_abs_q_difference"].as_f64().unwrap_or(f64::NAN)
        );
        let _ = writeln!(
            out,
            "| max abs(Δq̇) vs accurate mode | {:.3e} rad/s |",
            acc["max_abs_dq_difference"].as_f64().unwrap_or(f64::NAN)
        );
    }
    let _ = writeln!(
        out,
        "\n## Settling times (s): |q_ik(τ) − q_ik(T)| < 2e-5 for all τ ≥ t\n\n{}",
        settling_table(rec, false)
    );
    let _ = writeln!(
        out,
        "In 0.15 s iterations (comparable with the paper's Tables 2 and 3):\n\n{}",
        settling_table(rec, true)
    );
    if !rec.tracking.is_empty() {
        let _ = writeln!(out, "## Tracking, per tender phase (last 20 % of each phase)\n\n{}", tracking_table(rec));
        let _ = writeln!(
            out,
            "The literal ‖r_i − b_i J‖ does not go to zero even when tracking is perfect: with ε_i = q̄_i + (L s̄)_i \
             the formation settles with a common offset φ_i c (ERRATA 13). The formation error of r̄ and the velocity \
             error measure what the law can deliver.\n"
        );
    }
    if let Some(c) = metrics.get("schedule_change_at_t").filter(|c| c.is_object()) {
        let _ = writeln!(
            out,
            "Note: a tender phase of robots {} ends at T = {} s (a `--horizon` that cuts it, or the file's own \
             schedule). At T their b is already that of the next schedule, so the error at T is measured against a \
             reference that jumped; the error at t = {} s, under the phase's own schedule, is the figure of the phase.\n",
            c["robots"],
            Compact(s.sim.horizon),
            Compact(c["before_t_s"].as_f64().unwrap_or(f64::NAN))
        );
    }
    if s.file.formation.preset.as_deref().is_some_and(|p| p == "H3" || p == "H4") {
        let _ = writeln!(
            out,
            "Note: the formulas of eqs (42)-(43) are used as printed; their two polygons are not concentric (ERRATA 9).\n"
        );
    }
    if let Some(fleet) = metrics.get("fleet").filter(|f| f.is_object()) {
        out.push_str(&fleet_section(fleet, metrics));
    }
    if figures {
        let _ = writeln!(out, "## Figures\n");
        for (f, cap) in [
            (
                "plane",
                "Trajectories in the (q1, q2) plane: hollow = start, filled = end; black: the formation's polygons through the final positions (for other formations, the graph's edges at T, red = competitive).",
            ),
            ("displacements", "Displacements q_i1, q_i2 against time."),
            ("velocities", "Velocities q̇_i1, q̇_i2 against time."),
            ("formation_error", "Formation error on a log scale."),
        ] {
            let _ = writeln!(out, "![{f}]({f}.png)\n\n{cap} ([SVG]({f}.svg))\n");
        }
    } else {
        let _ = writeln!(out, "(figures not drawn)\n");
    }
    out
}

/// The "Fleet" section of a networked run's report.md: how it ran (mode, rate, processes, run
/// id), what it missed and how fast it answered, what failed and came back. From metrics.json's
/// `fleet` object, so the report says what the file says.
fn fleet_section(fl: &serde_json::Value, metrics: &serde_json::Value) -> String {
    let mut out = String::from("## Fleet\n\n| | |\n|---|---|\n");
    let mut row = |k: &str, v: String| {
        let _ = writeln!(out, "| {k} | {v} |");
    };
    let text = |v: &serde_json::Value| match v {
        serde_json::Value::Null => "—".to_string(),
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Number(n) => n.as_f64().map_or_else(|| n.to_string(), |x| Compact(x).to_string()),
        o => o.to_string(),
    };
    let mode = text(&fl["mode"]);
    row(
        "mode",
        match fl["rate"].as_f64() {
            Some(r) => format!("{mode} at {} × the wall clock", Compact(r)),
            None => mode.clone(),
        },
    );
    row("run id", format!("`{}`", text(&fl["run_id"])));
    row("neighbour data", text(&metrics["neighbour_data"]));
    let b = &fl["batches"];
    if b["hosts"].as_u64().is_some_and(|h| h > 0) {
        row("agent processes", format!("{} agent hosts (batched samples, torques and bundles)", text(&b["hosts"])));
    } else {
        row("agent processes", "one per robot".into());
    }
    row("ticks", text(&metrics["ticks"]));
    row("deadline misses (ticks with a torque missing)", text(&fl["deadline_misses"]));
    row("robot-ticks without their torque", text(&fl["missing_torques"]));
    let lat = &fl["sensor_to_torque_latency_us"];
    row(
        "sensor-to-torque latency",
        format!(
            "p50 {} µs, p99 {} µs, max {} µs ({} samples)",
            text(&lat["p50"]),
            text(&lat["p99"]),
            text(&lat["max"]),
            text(&lat["samples"])
        ),
    );
    let loss = &fl["controller_loss"];
    let sum = |v: &serde_json::Value| v.as_array().map_or(0, |a| a.iter().filter_map(|x| x.as_u64()).sum::<u64>());
    row(
        "controllers lost / back",
        format!(
            "{} / {} (policy {}, {} robot-ticks without a controller)",
            sum(&loss["losses"]),
            sum(&loss["returns"]),
            text(&loss["policy"]),
            sum(&loss["lost_ticks"])
        ),
    );
    if let Some(r) = fl.get("restarts").filter(|r| r.is_object()) {
        row("restarts", text(&r["total"]));
    }
    row("stalls of the plant loop", format!("{} ({} s)", text(&fl["stalls"]["count"]), text(&fl["stalls"]["wall_s"])));
    row("dropped torques (malformed or refused)", text(&fl["dropped_torques"]));
    row("stray messages (another run's, or none)", text(&fl["stray_total"]));
    out.push('\n');
    out
}
