//! `fleet report run.mcap`: the outputs of a run (trajectory.csv, metrics.json, figures,
//! report.md) rebuilt from its recording alone.
//!
//! The recording holds the resolved scenario and every torque command (on each robot's key, or
//! in an agent host's batches); the plant is
//! deterministic, so the report re-runs it (the twin's plant half,
//! [`formation_sim::inprocess::RecordedPlant`]) from those torques and checks every recorded
//! sensor sample against the state it finds: equal bit for bit, the rebuilt outputs are the
//! run's own (in lockstep). A run the recording cannot replay (real time, whose plant applies
//! each torque at its arrival; a controller lost mid-run; a torque that missed its deadline)
//! shows as a state that differs, and the report says where and exits 1.

use crate::cli::ReportArgs;
use crate::recording::Recording;
use anyhow::{Context, Result, bail};
use formation_core::messages::WireMessage;
use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::messages::batch::{self, SENSOR_BATCH, TORQUE_BATCH};
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::scenario::{ScenarioFile, validate};
use formation_sim::inprocess::RecordedPlant;
use std::collections::HashMap;

/// `fleet report`.
pub fn run(a: ReportArgs) -> Result<()> {
    let rec = Recording::read(&a.file)?;
    let file_name = a.file.display().to_string();
    if rec.fleet("mode") == Some("realtime") {
        bail!(
            "{file_name} is a real-time run: its plant applied each torque at its arrival within the period, which a \
             recording does not pin down; `fleet report` rebuilds lockstep runs"
        );
    }
    let Some(text) = rec.attachments.get("scenario.toml") else {
        bail!(
            "{file_name} has no scenario.toml attachment: record with `fleet up --record`, or `fleet record --scenario FILE`"
        );
    };
    let text = std::str::from_utf8(text).context("the scenario.toml attachment is not UTF-8")?;
    let sfile: ScenarioFile = toml::from_str(text).context("the scenario.toml attachment")?;
    let s = validate(sfile).context("the scenario.toml attachment")?;
    s.require_sampled("fleet report")?;
    let prefix = rec.fleet("prefix").context("no `fleet` metadata with the recorded prefix")?.to_string();
    let n = s.len();
    let ticks = s.sim.ticks as u64;

    // The torques by tick (in the order received), the sensor samples by (tick, robot).
    let mut torques: Vec<Vec<TorqueCommand>> = vec![Vec::new(); s.sim.ticks + 1];
    let mut sensed: HashMap<(u64, usize), Vec<Vec<u8>>> = HashMap::new();
    let (mut bad, mut counted) = (0u64, 0u64);
    let mut torque = |bytes: &[u8], bad: &mut u64| match TorqueCommand::decode(bytes) {
        Ok(c) if c.robot.get() <= n && c.tick <= ticks => {
            torques[c.tick as usize].push(c);
            counted += 1;
        }
        _ => *bad += 1,
    };
    let mut sensor = |bytes: &[u8], bad: &mut u64| match SensorSample::decode(bytes) {
        Ok(x) if x.robot.get() <= n && x.tick <= ticks => {
            sensed.entry((x.tick, x.robot.index())).or_default().push(bytes.to_vec());
        }
        _ => *bad += 1,
    };
    for m in &rec.messages {
        let Some(rest) = m.topic.strip_prefix(prefix.as_str()) else { continue };
        let (own, host) = (rest.strip_prefix("/agent/").is_some(), rest.strip_prefix("/host/").is_some());
        if !(own || host) {
            continue;
        }
        let Some(bytes) = m.payload() else { continue };
        let schema = m.schema.as_str();
        if own && rest.ends_with("/torque") && schema == TorqueCommand::SCHEMA {
            torque(&bytes, &mut bad);
        } else if own && rest.ends_with("/sensor") && schema == SensorSample::SCHEMA {
            sensor(&bytes, &mut bad);
        } else if host && schema == TORQUE_BATCH.schema {
            // An agent host's commands: its torques (a brake is no torque, as on a robot's key).
            match batch::entries(&bytes, TORQUE_BATCH) {
                Ok(entries) => {
                    entries.filter(|e| e.get(2) == Some(&TorqueCommand::KIND)).for_each(|e| torque(e, &mut bad))
                }
                Err(_) => bad += 1,
            }
        } else if host && schema == SENSOR_BATCH.schema {
            match batch::entries(&bytes, SENSOR_BATCH) {
                Ok(entries) => entries.for_each(|e| sensor(e, &mut bad)),
                Err(_) => bad += 1,
            }
        }
    }
    if torques[0].is_empty() {
        bail!("{file_name} holds no torque of tick 0: the recording must start before the run does");
    }

    let start = std::time::Instant::now();
    let mut pr = RecordedPlant::new(&s, true);
    let (mut checked, mut missing, mut differ) = (0u64, 0u64, 0u64);
    let mut first: Option<(u64, usize)> = None;
    let (mut last_tick, mut gap) = (0, None::<(u64, usize)>);
    for k in 0..=ticks {
        last_tick = k;
        for (i, m) in pr.plant.sense(k).iter().enumerate() {
            match sensed.get(&(k, i)) {
                None => missing += 1,
                Some(seen) => {
                    let want = m.encode();
                    checked += seen.len() as u64;
                    let wrong = seen.iter().filter(|b| **b != want).count() as u64;
                    differ += wrong;
                    if wrong > 0 && first.is_none() {
                        first = Some((k, i + 1));
                    }
                }
            }
        }
        // Past the horizon's last actuation, every robot's torque of tick k must be there
        // (a recording cut short, or a controller lost: the run cannot go on from it).
        let mut has = vec![false; n];
        for c in &torques[k as usize] {
            has[c.robot.index()] = true;
            pr.plant.offer(c, k + 1);
        }
        if k < ticks
            && let Some(i) = has.iter().position(|&h| !h)
        {
            gap = Some((k, i + 1));
            pr.abort(format!("the recording holds no torque of robot {} for tick {k}: re-run up to there", i + 1));
            break;
        }
        if !pr.end_tick(k) {
            break;
        }
    }
    let recording = pr.finish(start.elapsed().as_secs_f64());
    let mut metrics = serde_json::to_value(recording.metrics(&s))?;
    // A lockstep fleet's information pattern, as the simulator writes it.
    metrics["neighbour_data"] = "previous-tick".into();
    metrics["rebuilt_from"] = serde_json::json!({
        "recording": file_name,
        "prefix": prefix,
        "run_id": rec.fleet("run_id"),
        "messages": rec.messages.len(),
        "truncated": rec.truncated,
        "torques": counted,
        "undecodable": bad,
        "ticks_rerun": last_tick,
        "states_checked": checked,
        "states_differing": differ,
        "first_differing": first.map(|(k, i)| serde_json::json!({"tick": k, "robot": i})),
        "samples_missing": missing,
        "torque_missing": gap.map(|(k, i)| serde_json::json!({"tick": k, "robot": i})),
    });
    formation_sim::output::write_run(&a.out, &s, &recording, &metrics, !a.no_figures)?;
    println!(
        "rebuilt {} from {file_name}: {} ticks re-run from {counted} torques, {checked} recorded states checked, {differ} \
         differ, {missing} missing; formation error at the end {:.3e} ({})",
        a.out.display(),
        last_tick,
        recording.formation_error_final,
        recording.outcome()
    );
    if let Some((k, i)) = first {
        bail!(
            "the recording's state of robot {i} at tick {k} differs from the plant re-run from its torques ({differ} of \
             {checked} states differ): the run did something a recording cannot replay (a lost controller, a torque \
             past its deadline, a real-time plant); the outputs in {} are the re-run's, not the run's",
            a.out.display()
        );
    }
    if let Some((k, i)) = gap {
        // Exit 0 means the horizon was reached (docs/outputs.md "Outcomes, exit codes and refusals"): a recording that stops
        // short is an error, with what was rebuilt kept.
        bail!(
            "{file_name} does not cover the whole run: it holds no torque of robot {i} for tick {k} of {ticks}{}; the \
             outputs in {} end there (outcome `aborted`)",
            rec.truncated.as_ref().map_or(String::new(), |t| format!(" (the file is cut short: {t})")),
            a.out.display()
        );
    }
    Ok(())
}
