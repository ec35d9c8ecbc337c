//! The tender-service process: owns B(t) and J(t) of the scenario, publishes the schedule
//! (with the signal's definition, so agents evaluate J, J̇, J̈ at their own tick), answers state
//! queries and accepts or refuses awards at runtime. It follows sim time through the
//! simulator's progress messages, to refuse awards that would start in the past.

use crate::book::TenderBook;
use anyhow::{Result, bail};
use formation_bus::{
    Bus, BusArgs, CancellationToken, QueryRequest, SessionMode, Tasks, Throttle, serve, serve_command,
};
use formation_core::messages::codec::decode_json;
use formation_core::messages::keys;
use formation_core::messages::state::SimProgress;
use formation_core::messages::tender::{AwardReply, AwardRequest, TenderState};
use std::path::PathBuf;

/// Flags of the `tender-service` process.
#[derive(Debug, Clone, PartialEq, clap::Parser)]
#[command(
    name = "tender-service",
    version,
    about = "Owns the tender matrix B(t) and the tracking signal J(t): publishes the schedule and \
             accepts (or refuses, with the reason) new awards at runtime."
)]
pub struct Args {
    /// Zenoh connection.
    #[command(flatten)]
    pub bus: BusArgs,
    /// Scenario file (the service uses `[tracking]`, the robot count and the horizon).
    #[arg(long)]
    pub scenario: PathBuf,
    /// An award must start at least this long after the current sim time (s).
    #[arg(long, default_value_t = 0.05, value_parser = formation_bus::non_negative)]
    pub min_lead_s: f64,
}

enum Input {
    Time(f64),
    Award(formation_bus::QueryRequest),
    State(formation_bus::QueryRequest),
}

impl Args {
    /// The service for `scenario` on `bus`, every other flag at its default.
    pub fn new(bus: BusArgs, scenario: PathBuf) -> Self {
        Self { bus, scenario, min_lead_s: 0.05 }
    }
}

impl formation_bus::ToArgs for Args {
    fn to_args(&self) -> Vec<String> {
        let mut a = self.bus.to_args();
        formation_bus::push_flag(&mut a, "scenario", self.scenario.display());
        formation_bus::push_flag(&mut a, "min-lead-s", self.min_lead_s);
        a
    }
}

/// Runs the service until shutdown.
pub async fn run(args: Args, shutdown: CancellationToken) -> Result<()> {
    let s = formation_bus::load_scenario(&args.scenario)?;
    if !(args.min_lead_s.is_finite() && args.min_lead_s >= 0.0) {
        bail!("--min-lead-s {}: must be a non-negative number", args.min_lead_s);
    }
    let mut book = TenderBook::new(s.len(), s.sim.horizon, s.file.tracking.clone(), args.min_lead_s);
    let bus = Bus::open(&args.bus, SessionMode::Client).await?;
    let p = bus.prefix().to_string();
    let schedule = bus.publisher(&keys::tender_schedule(&p), None).await?;
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Input>();
    let t2 = tx.clone();
    let dropped = Throttle::new();
    let _progress = bus
        .subscribe(&keys::sim_progress(&p), move |sample| match decode_json::<SimProgress>(&sample.payload) {
            Ok(m) => {
                let _ = t2.send(Input::Time(m.t_s));
            }
            Err(e) => {
                if let Some(c) = dropped.hit() {
                    tracing::warn!(key = %sample.key, err = %e, dropped = c, "dropped malformed progress message");
                }
            }
        })
        .await?;
    // Both queryables hand their queries to the one loop below that owns the book.
    let tasks = Tasks::new(shutdown.child_token());
    let forward = |tx: tokio::sync::mpsc::UnboundedSender<Input>, wrap: fn(QueryRequest) -> Input| {
        move |q| {
            let _ = tx.send(wrap(q));
            std::future::ready(Ok(()))
        }
    };
    // An award acts only on a query for exactly its key: `get('fleet/**')` changes nothing.
    let ignored = std::sync::Arc::new(Throttle::new());
    let _aq = serve_command(&bus, &keys::tender_award(&p), &tasks, ignored, forward(tx.clone(), Input::Award)).await?;
    let _sq = serve(&bus, &keys::tender_state(&p), &tasks, forward(tx, Input::State)).await?;
    let stray = bus.stray();
    let _token = bus.token(&keys::alive(&p, keys::role::TENDER, 0)).await?;
    tracing::info!(tracking = s.tracking.is_some(), "tender-service ready");
    loop {
        let input = tokio::select! {
            _ = shutdown.cancelled() => break,
            i = rx.recv() => match i { Some(i) => i, None => break },
        };
        match input {
            Input::Time(t) => book.observe_time(t),
            Input::State(q) => {
                let st = TenderState { stray: stray.total(), ..book.state() };
                if let Err(e) = q.reply_json(&st).await {
                    tracing::warn!(err = %e, "replying to a tender/state query");
                }
            }
            Input::Award(q) => {
                let parsed = q
                    .payload()
                    .ok_or_else(|| {
                        "the award query carries no payload: send JSON {\"robots\": [..], \"from_s\": ..}".to_string()
                    })
                    .and_then(|b| decode_json::<AwardRequest>(&b).map_err(|e| format!("malformed award: {e}")));
                let outcome = parsed.and_then(|req| book.award(&req, |t| survives(&s, t)).map(|()| req));
                match outcome {
                    Ok(req) => {
                        tracing::info!(robots = ?req.robots, from_s = req.from_s, until_s = ?req.until_s, version = book.version(), "award accepted");
                        let st = book.state();
                        if let Err(e) = schedule.put_json(&st).await {
                            tracing::warn!(err = %e, "publishing the new schedule");
                        }
                        let reply = AwardReply {
                            accepted: true,
                            reason: None,
                            version: book.version(),
                            tenders: book.tenders(),
                        };
                        let _ = q.reply_json(&reply).await;
                    }
                    Err(reason) => {
                        tracing::warn!(%reason, "award refused");
                        let _ = q.reply_error(&reason).await;
                    }
                }
            }
        }
    }
    tasks.shutdown(std::time::Duration::from_secs(2)).await;
    bus.close().await;
    Ok(())
}

/// The award's schedule on the scenario's plant, run in process first (the lockstep fleet's
/// pattern, from the initial state; `formation_sim::dry_run`): a schedule whose plant leaves
/// the finite numbers is refused with when, which robot and what.
fn survives(
    s: &formation_core::scenario::Scenario,
    tracking: &formation_core::scenario::TrackingFile,
) -> Result<(), String> {
    use formation_sim::dry_run::{DryRun, dry_run};
    let mut file = s.file.clone();
    file.tracking = Some(tracking.clone());
    let candidate = formation_core::scenario::validate(file).map_err(|e| e.to_string())?;
    let started = std::time::Instant::now();
    let verdict = dry_run(&candidate);
    tracing::debug!(elapsed_ms = started.elapsed().as_secs_f64() * 1e3, ?verdict, "dry run of the award");
    match verdict {
        DryRun::Survives => Ok(()),
        DryRun::Diverges(d) => Err(format!(
            "with this award the plant diverges: in the scenario's in-process run (lockstep pattern, from its \
             initial state) robot {} leaves its bounds at t = {} s ({}); the law cannot follow that reference on \
             these arms (lower b, or another window)",
            d.robot.get(),
            formation_core::num::Compact(d.t_s),
            formation_core::num::compact_numbers(&d.what)
        )),
        DryRun::TooLarge(work) => {
            tracing::warn!(
                robot_ticks = work,
                "award accepted without a dry run: the scenario is too large to run first"
            );
            Ok(())
        }
    }
}

#[cfg(test)]
mod args_tests {
    use super::*;
    use clap::Parser;
    use formation_bus::ToArgs;

    #[test]
    fn flags_round_trip_through_to_args() {
        let mut a = Args::new(BusArgs::client("tcp/127.0.0.1:7447", "p1"), "s.toml".into());
        a.min_lead_s = 0.5;
        let argv = std::iter::once("tender-service".to_string()).chain(a.to_args());
        assert_eq!(Args::try_parse_from(argv).unwrap(), a);
        let d = Args::try_parse_from(["tender-service", "--scenario", "s.toml"]).unwrap();
        assert_eq!(Args::new(BusArgs::default(), "s.toml".into()), d, "defaults agree");
    }
}
