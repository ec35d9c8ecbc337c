//! What the launcher adds to a run's outputs after the simulator wrote them: `fleet.*`
//! entries of metrics.json, why a run stopped early, and `fleet up --json`'s summary line.

use std::path::Path;

/// The run's metrics.json as the simulator (and the launcher's amendments) left it in `out`;
/// None when there is none or it does not parse (a run stopped before the simulator wrote it).
pub(crate) fn read_metrics(out: &Path) -> Option<serde_json::Value> {
    std::fs::read_to_string(out.join("metrics.json")).ok().and_then(|t| serde_json::from_str(&t).ok())
}

/// The one-line JSON summary of `fleet up --json`, from what the run left in `out` (so it is
/// the same whether the run finished, diverged or was stopped).
pub fn summary(out: &Path, err: Option<&anyhow::Error>) -> serde_json::Value {
    let read = |name: &str| std::fs::read_to_string(out.join(name)).ok().map(|s| s.trim().to_string());
    let metrics = read_metrics(out).unwrap_or_default();
    let outcome = match (metrics.get("outcome").and_then(|o| o.as_str()), err) {
        (Some(o), _) => o.to_string(),
        (None, None) => "completed".into(),
        (None, Some(_)) => "failed".into(),
    };
    serde_json::json!({
        "outcome": outcome,
        "exit_code": err.map_or(0, crate::exit_code),
        "error": err.map(|e| format!("{e:#}")),
        "out": out.display().to_string(),
        "endpoint": read("endpoint"),
        "run_id": read("run_id"),
        "scenario": metrics.get("scenario"),
        "formation_error_final": metrics.get("formation_error_final"),
        "deadline_misses": metrics.pointer("/fleet/deadline_misses"),
        "restarts": metrics.pointer("/fleet/restarts/total"),
        "ticks_per_wall_second": metrics.pointer("/fleet/ticks_per_wall_second"),
        "stalls": metrics.pointer("/fleet/stalls/count"),
        "watchdog_engaged": metrics.pointer("/fleet/watchdog/engaged"),
        "wall_time_s": metrics.get("wall_time_s"),
    })
}

/// The line `fleet up` ends a finished run with: the wall time, the outcome and the formation
/// error at the end (and in real time how many ticks held a torque past its deadline), then where
/// the outputs are, so the last line a user reads says how the run went.
pub fn finished_line(out: &Path, wall_s: f64) -> String {
    let metrics = read_metrics(out).unwrap_or_default();
    let mut how = String::new();
    if let Some(o) = metrics.get("outcome").and_then(|o| o.as_str()) {
        how.push_str(o);
        if let Some(e) = metrics.get("formation_error_final").and_then(|e| e.as_f64()) {
            let at = metrics.get("ended_at_s").and_then(|t| t.as_f64()).map_or("?".into(), |t| t.to_string());
            how.push_str(&format!(", formation error {e:.3e} at t = {at} s"));
        }
        if metrics.pointer("/fleet/mode").and_then(|m| m.as_str()) == Some("realtime")
            && let (Some(m), Some(k)) = (
                metrics.pointer("/fleet/deadline_misses").and_then(|m| m.as_u64()),
                metrics.get("ticks").and_then(|k| k.as_u64()),
            )
        {
            how.push_str(&format!(", {m} of {k} ticks missed their torques' deadline"));
        }
        how.push_str(": ");
    }
    format!("fleet finished in {wall_s:.1} s: {how}outputs in {}", out.display())
}

/// Adds `fleet.<key>` to the run's metrics.json (when the simulator wrote one).
pub(crate) fn amend_metrics(out: &Path, key: &str, value: serde_json::Value) {
    amend_fleet_metrics(out, |fleet| fleet[key] = value);
}

/// Changes the `fleet` object of the run's metrics.json with `f` and writes it back; returns
/// the whole document written (None when the simulator wrote no metrics.json).
pub(crate) fn amend_fleet_metrics(out: &Path, f: impl FnOnce(&mut serde_json::Value)) -> Option<serde_json::Value> {
    let mut m = read_metrics(out)?;
    if !m["fleet"].is_object() {
        m["fleet"] = serde_json::json!({});
    }
    f(&mut m["fleet"]);
    if let Ok(text) = serde_json::to_string_pretty(&m) {
        let _ = std::fs::write(out.join("metrics.json"), text);
    }
    Some(m)
}

/// After a run stopped early: the simulator wrote `"outcome": "aborted"` with only its own view
/// ("stopped by a shutdown signal"); add the launcher's (which child died, or which signal).
pub(crate) fn amend_aborted(out: &Path, reason: &str) {
    let Some(mut m) = read_metrics(out) else {
        tracing::warn!("the run stopped early and the simulator wrote no metrics.json");
        return;
    };
    if m["outcome"] != "aborted" {
        return;
    }
    let first_line = reason.lines().next().unwrap_or(reason).to_string();
    m["stopped_by"] = m["aborted"].clone();
    m["aborted"] = serde_json::Value::String(first_line.clone());
    if let Ok(text) = serde_json::to_string_pretty(&m) {
        let _ = std::fs::write(out.join("metrics.json"), text);
    }
    let report = out.join("report.md");
    if let Ok(text) = std::fs::read_to_string(&report) {
        let _ = std::fs::write(&report, format!("> **Why the run stopped**: {first_line}.\n\n{text}"));
    }
    tracing::info!(out = %out.display(), "partial outputs kept (outcome aborted)");
}

#[cfg(test)]
mod tests {
    use super::finished_line;

    #[test]
    fn the_finished_line_says_how_the_run_went() {
        let dir = std::env::temp_dir().join(format!("fleet-finished-line-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bare = finished_line(&dir, 1.26);
        assert_eq!(bare, format!("fleet finished in 1.3 s: outputs in {}", dir.display()));
        let m = serde_json::json!({"outcome": "ok", "formation_error_final": 3.2863e-1, "ended_at_s": 5.0,
            "ticks": 5000, "fleet": {"mode": "realtime", "deadline_misses": 16}});
        std::fs::write(dir.join("metrics.json"), m.to_string()).unwrap();
        let rt = finished_line(&dir, 7.84);
        assert_eq!(
            rt,
            format!(
                "fleet finished in 7.8 s: ok, formation error 3.286e-1 at t = 5 s, 16 of 5000 ticks missed \
                 their torques' deadline: outputs in {}",
                dir.display()
            )
        );
        let m = serde_json::json!({"outcome": "reflex", "formation_error_final": 2.0, "ended_at_s": 11.5,
            "ticks": 11500, "fleet": {"mode": "lockstep", "deadline_misses": 0}});
        std::fs::write(dir.join("metrics.json"), m.to_string()).unwrap();
        let ls = finished_line(&dir, 3.0);
        assert!(ls.contains(": reflex, formation error 2.000e0 at t = 11.5 s: outputs in"), "{ls}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
