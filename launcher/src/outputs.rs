//! What the launcher adds to a run's outputs after the simulator wrote them: `fleet.*`
//! entries of metrics.json, why a run stopped early, and `fleet up --json`'s summary line.

use std::path::Path;

/// The one-line JSON summary of `fleet up --json`, from what the run left in `out` (so it is
/// the same whether the run finished, diverged or was stopped).
pub fn summary(out: &Path, err: Option<&anyhow::Error>) -> serde_json::Value {
    let read = |name: &str| std::fs::read_to_string(out.join(name)).ok().map(|s| s.trim().to_string());
    let metrics: serde_json::Value =
        read("metrics.json").and_then(|t| serde_json::from_str(&t).ok()).unwrap_or_default();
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

/// Adds `fleet.<key>` to the run's metrics.json (when the simulator wrote one).
pub(crate) fn amend_metrics(out: &Path, key: &str, value: serde_json::Value) {
    amend_fleet_metrics(out, |fleet| fleet[key] = value);
}

/// Changes the `fleet` object of the run's metrics.json with `f` and writes it back; returns
/// the whole document written (None when the simulator wrote no metrics.json).
pub(crate) fn amend_fleet_metrics(out: &Path, f: impl FnOnce(&mut serde_json::Value)) -> Option<serde_json::Value> {
    let path = out.join("metrics.json");
    let mut m = std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())?;
    if !m["fleet"].is_object() {
        m["fleet"] = serde_json::json!({});
    }
    f(&mut m["fleet"]);
    if let Ok(text) = serde_json::to_string_pretty(&m) {
        let _ = std::fs::write(&path, text);
    }
    Some(m)
}

/// After a run stopped early: the simulator wrote `"outcome": "aborted"` with only its own view
/// ("stopped by a shutdown signal"); add the launcher's (which child died, or which signal).
pub(crate) fn amend_aborted(out: &Path, reason: &str) {
    let path = out.join("metrics.json");
    let Some(mut m) =
        std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
    else {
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
        let _ = std::fs::write(&path, text);
    }
    let report = out.join("report.md");
    if let Ok(text) = std::fs::read_to_string(&report) {
        let _ = std::fs::write(&report, format!("> **Why the run stopped**: {first_line}.\n\n{text}"));
    }
    tracing::info!(out = %out.display(), "partial outputs kept (outcome aborted)");
}
