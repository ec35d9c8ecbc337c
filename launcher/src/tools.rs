//! `fleet router`, `fleet get`, `fleet sub`, `fleet tender ...`: looking inside a running fleet.

use crate::cli::{AwardArgs, GetArgs, RouterArgs, SubArgs, TenderAction, TenderArgs};
use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, SessionMode};
use formation_core::messages::agent_to_agent::{Bundle, MAX_BUNDLE_ENTRIES, SharedData};
use formation_core::messages::agent_to_sim::TorqueCommand;
use formation_core::messages::sim_to_agent::SensorSample;
use formation_core::messages::tender::{AwardReply, AwardRequest};
use formation_core::messages::{WireMessage, keys};
use std::time::Duration;

/// `fleet router`: a Zenoh router on explicit endpoints, multicast scouting off.
pub async fn router(a: RouterArgs) -> Result<()> {
    let args = BusArgs {
        listen: a.listen.clone(),
        zenoh_config: a.zenoh_config.clone(),
        session_mode: Some(SessionMode::Router),
        ..Default::default()
    };
    let bus = Bus::open(&args, SessionMode::Router).await?;
    tracing::info!(listen = ?a.listen, "router up");
    let shutdown = formation_bus::cancel_on_signals();
    shutdown.cancelled().await;
    bus.close().await;
    Ok(())
}

/// Renders a payload for humans: JSON as is, the fleet's binary messages decoded, else hex.
pub fn render(encoding: &str, payload: &[u8]) -> String {
    fn v(x: &nalgebra::Vector2<f64>) -> String {
        format!("[{}, {}]", x[0], x[1])
    }
    let binary = if encoding.contains(SensorSample::SCHEMA) {
        SensorSample::decode(payload).ok().map(|m| {
            format!("sensor robot={} tick={} seq={} t={} q={} dq={}", m.robot, m.tick, m.seq, m.t, v(&m.q), v(&m.dq))
        })
    } else if encoding.contains(TorqueCommand::SCHEMA) {
        TorqueCommand::decode(payload).ok().map(|m| {
            format!(
                "torque robot={} tick={} seq={} tau={} |theta_hat|={} b={}",
                m.robot,
                m.tick,
                m.seq,
                v(&m.tau),
                m.theta_hat_norm,
                m.b
            )
        })
    } else if encoding.contains(SharedData::SCHEMA) {
        SharedData::decode(payload).ok().map(|m| {
            format!(
                "shared robot={} tick={} seq={} r_bar={} dr_bar={} s_bar={}",
                m.robot,
                m.tick,
                m.seq,
                v(&m.data.r_bar),
                v(&m.data.dr_bar),
                v(&m.data.s_bar)
            )
        })
    } else if encoding.contains(Bundle::SCHEMA) {
        Bundle::decode(payload, MAX_BUNDLE_ENTRIES).ok().map(|m| {
            let items: Vec<String> = m.items.iter().map(|it| format!("{}@{}", it.from, it.tick)).collect();
            let edges: Vec<String> = m.edges.iter().map(|e| format!("{}:{}", e.from, e.weight)).collect();
            format!(
                "bundle to={} tick={} seq={} topology_version={} in=[{}] items=[{}]",
                m.to,
                m.tick,
                m.seq,
                m.topology_version,
                edges.join(" "),
                items.join(" ")
            )
        })
    } else {
        None
    };
    if let Some(text) = binary {
        return text;
    }
    if let Ok(j) = serde_json::from_slice::<serde_json::Value>(payload) {
        return j.to_string();
    }
    match std::str::from_utf8(payload) {
        Ok(s) if !s.chars().any(char::is_control) => s.to_string(),
        _ => {
            let hex: Vec<String> = payload.iter().take(64).map(|b| format!("{b:02x}")).collect();
            format!("<{} bytes> {}{}", payload.len(), hex.join(""), if payload.len() > 64 { "…" } else { "" })
        }
    }
}

/// `fleet get`.
pub async fn get(a: GetArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client).await?;
    let payload = match &a.payload {
        Some(p) => {
            serde_json::from_str::<serde_json::Value>(p).context("--payload must be JSON")?;
            Some(p.as_bytes().to_vec())
        }
        None => None,
    };
    let replies = bus.get(&a.key_expr, payload, Duration::from_secs_f64(a.timeout)).await?;
    bus.close().await;
    if replies.is_empty() {
        bail!(
            "no reply on {} within {} s (is the fleet running on {} with prefix `{}`?)",
            a.key_expr,
            a.timeout,
            a.bus.connect,
            a.bus.prefix
        );
    }
    let mut errors = 0;
    for r in &replies {
        let body = match serde_json::from_slice::<serde_json::Value>(&r.payload) {
            Ok(j) => serde_json::to_string_pretty(&j)?,
            Err(_) => render(&r.encoding, &r.payload),
        };
        if r.ok {
            println!("{}:\n{body}", r.key.as_deref().unwrap_or("?"));
        } else {
            errors += 1;
            eprintln!("error reply:\n{body}");
        }
    }
    if errors == replies.len() {
        bail!("every reply was an error");
    }
    Ok(())
}

/// `fleet sub`.
pub async fn sub(a: SubArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client).await?;
    let (_sub, mut rx) = bus.subscribe_channel(&a.key_expr).await?;
    let shutdown = formation_bus::cancel_on_signals();
    let until = a.duration.map(|d| tokio::time::Instant::now() + Duration::from_secs_f64(d));
    let mut seen = 0u64;
    loop {
        let sample = tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = async { match until { Some(u) => tokio::time::sleep_until(u).await, None => std::future::pending().await } } => break,
            s = rx.recv() => match s { Some(s) => s, None => break },
        };
        println!("{} {}", sample.key, render(&sample.encoding, &sample.payload));
        seen += 1;
        if a.count.is_some_and(|c| seen >= c) {
            break;
        }
    }
    bus.close().await;
    Ok(())
}

/// `fleet tender ...`.
pub async fn tender(a: TenderArgs) -> Result<()> {
    match a.action {
        TenderAction::Award(w) => award(w).await,
        TenderAction::State(b) => {
            let bus = Bus::open(&b.bus_args(), SessionMode::Client).await?;
            let key = keys::tender_state(bus.prefix());
            let replies = bus.get(&key, None, Duration::from_secs(5)).await?;
            bus.close().await;
            let r = replies.into_iter().find(|r| r.ok).with_context(|| format!("no reply on {key}"))?;
            println!("{}", serde_json::to_string_pretty(&serde_json::from_slice::<serde_json::Value>(&r.payload)?)?);
            Ok(())
        }
    }
}

async fn award(a: AwardArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client).await?;
    let key = keys::tender_award(bus.prefix());
    let req = AwardRequest { robots: a.robots.clone(), from_s: a.from_s, until_s: a.until_s, b: a.b };
    let replies = bus.get(&key, Some(serde_json::to_vec(&req)?), Duration::from_secs(5)).await?;
    bus.close().await;
    let Some(r) = replies.into_iter().next() else {
        bail!("no reply on {key}: is the tender-service running?");
    };
    if !r.ok {
        let reason = serde_json::from_slice::<serde_json::Value>(&r.payload)
            .ok()
            .and_then(|v| v.get("error").and_then(|e| e.as_str()).map(String::from))
            .unwrap_or_else(|| String::from_utf8_lossy(&r.payload).into_owned());
        bail!("award refused: {reason}");
    }
    let reply: AwardReply = serde_json::from_slice(&r.payload).context("malformed award reply")?;
    println!("award accepted (schedule version {}):", reply.version);
    for t in &reply.tenders {
        println!("  robots {:?} track from {} s until {} s (b = {})", t.robots, t.from_s, t.until_s, t.b);
    }
    Ok(())
}
