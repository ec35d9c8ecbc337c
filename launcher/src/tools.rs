//! `fleet router`, `fleet get`, `fleet sub`, `fleet keys`, `fleet tender ...`, `fleet completions`:
//! looking inside a running fleet.

use crate::cli::{AwardArgs, CompletionsArgs, GetArgs, KeysArgs, RouterArgs, SubArgs, TenderAction, TenderArgs};
use crate::view;
use anyhow::{Context, Result, bail};
use formation_bus::{Bus, BusArgs, SessionMode};
use formation_core::messages::keys;
use formation_core::messages::tender::{AwardReply, AwardRequest};
use std::collections::BTreeMap;
use std::io::Write;
use std::time::Duration;

/// `fleet router`: a Zenoh router on explicit endpoints, multicast scouting off; with
/// `--certs`, mutual TLS, and with `--access-control`, Zenoh's access control.
pub async fn router(a: RouterArgs) -> Result<()> {
    if a.certs.is_none() && a.zenoh_config.is_none() && !a.insecure {
        refuse_open_listen(&a.listen, "fleet router", "--certs DIR --access-control FILE with a quic/ endpoint")?;
    }
    let args = BusArgs {
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        zenoh_config: a.zenoh_config.clone(),
        session_mode: Some(SessionMode::Router),
        identity: a.certs.as_ref().map(|_| "router".to_string()),
        certs: a.certs.clone(),
        ..Default::default()
    };
    let mut extra = Vec::new();
    if let Some(f) = &a.access_control {
        let text = std::fs::read_to_string(f).with_context(|| format!("reading --access-control {}", f.display()))?;
        extra.push(("access_control", text));
    }
    let bus = Bus::open_with(&args, SessionMode::Router, &extra).await?;
    tracing::info!(listen = ?a.listen, connect = ?a.connect, tls = a.certs.is_some(), access_control = ?a.access_control, "router up");
    let shutdown = formation_bus::cancel_on_signals();
    shutdown.cancelled().await;
    bus.close().await;
    Ok(())
}

/// Refuses to listen beyond loopback without TLS and access control; `secure` says how to
/// make it secure.
pub fn refuse_open_listen(endpoints: &[String], who: &str, secure: &str) -> Result<()> {
    if let Some(ep) = endpoints.iter().find(|e| !formation_bus::is_loopback_endpoint(e)) {
        bail!(
            "{who} would listen on {ep} without TLS or access control: anybody who reaches that port could \
             put torques for every robot and command the fleet. Use {secure} (mutual TLS + access control, \
             docs/security.md), listen on 127.0.0.1, or pass --insecure on a network you trust"
        );
    }
    Ok(())
}

/// `fleet certs`.
pub fn certs(a: crate::cli::CertsArgs) -> Result<()> {
    let spec = crate::certs::CertSpec {
        out: a.out.clone(),
        robots: a.robots,
        per: a.agents_per_process as usize,
        hosts: a.hosts,
        force: a.force,
        days: a.days,
    };
    let ids = crate::certs::make(&spec)?;
    println!(
        "wrote a CA and {} identities to {} ({}): give each machine ca.pem and only its own <identity>.pem/.key; \
         keep ca.key off the fleet",
        ids.len(),
        a.out.display(),
        ids.join(", ")
    );
    Ok(())
}

/// `fleet acl`.
pub fn acl(a: crate::cli::AclArgs) -> Result<()> {
    keys::check_prefix(&a.prefix).map_err(|e| anyhow::anyhow!("--prefix: {e}"))?;
    if a.table {
        print!("{}", formation_bus::acl::table());
        return Ok(());
    }
    let robots = crate::sim::scenario_robots(a.scenario.as_deref())?;
    println!(
        "{}",
        serde_json::to_string_pretty(&formation_bus::acl::access_control(
            &a.prefix,
            robots,
            a.agents_per_process as usize
        ))?
    );
    Ok(())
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
        bail!("no reply on {} within {} s (is the fleet running on {}?)", a.key_expr, a.timeout, a.bus.describe());
    }
    let mut errors = 0;
    let mut out = std::io::stdout().lock();
    for r in &replies {
        errors += usize::from(!r.ok);
        if a.json {
            let line = serde_json::json!({
                "key": r.key, "ok": r.ok, "encoding": r.encoding, "value": view::to_json(&r.payload),
            });
            writeln!(out, "{line}")?;
            continue;
        }
        let body = match serde_json::from_slice::<serde_json::Value>(&r.payload) {
            Ok(j) => serde_json::to_string_pretty(&j)?,
            Err(_) => view::render(&r.payload),
        };
        if r.ok {
            writeln!(out, "{}:\n{body}", r.key.as_deref().unwrap_or("?"))?;
        } else {
            eprintln!("error reply:\n{body}");
        }
    }
    if errors == replies.len() {
        bail!("every reply was an error");
    }
    Ok(())
}

/// Messages and bytes seen on one key.
#[derive(Default, Clone, Copy)]
struct Tally {
    messages: u64,
    bytes: u64,
}

fn print_stats(window: &BTreeMap<String, Tally>, secs: f64, json: bool, label: &str) -> std::io::Result<()> {
    let mut out = std::io::stdout().lock();
    let (mut m, mut b) = (0u64, 0u64);
    for (key, t) in window {
        m += t.messages;
        b += t.bytes;
        let (rate, bw) = (t.messages as f64 / secs, t.bytes as f64 / secs);
        if json {
            let line = serde_json::json!({
                "window": label, "key": key, "messages": t.messages, "bytes": t.bytes, "seconds": secs,
                "rate_hz": rate, "bandwidth_bps": bw,
            });
            writeln!(out, "{line}")?;
        } else {
            writeln!(out, "{label:>6} {rate:>10.1} msg/s {:>10.1} kB/s  {key}", bw / 1e3)?;
        }
    }
    if !json {
        writeln!(
            out,
            "{label:>6} {:>10.1} msg/s {:>10.1} kB/s  (all {} keys)\n",
            m as f64 / secs,
            b as f64 / secs / 1e3,
            window.len()
        )?;
    }
    Ok(())
}

/// `fleet sub`.
pub async fn sub(a: SubArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client).await?;
    let (sub, mut rx) = bus.subscribe_channel(&a.key_expr).await?;
    tracing::info!(key_expr = %a.key_expr, "subscribed");
    let shutdown = formation_bus::cancel_on_signals();
    let started = tokio::time::Instant::now();
    let until = a.duration.map(|d| started + Duration::from_secs_f64(d));
    let mut tick = tokio::time::interval_at(started + Duration::from_secs(1), Duration::from_secs(1));
    let (mut window, mut total) = (BTreeMap::<String, Tally>::new(), BTreeMap::<String, Tally>::new());
    let mut window_start = started;
    let mut seen = 0u64;
    loop {
        let sample = tokio::select! {
            _ = shutdown.cancelled() => break,
            _ = async { match until { Some(u) => tokio::time::sleep_until(u).await, None => std::future::pending().await } } => break,
            _ = tick.tick(), if a.stats => {
                print_stats(&window, window_start.elapsed().as_secs_f64(), a.json, "1s")?;
                window.clear();
                window_start = tokio::time::Instant::now();
                continue;
            }
            s = rx.recv() => match s { Some(s) => s, None => break },
        };
        seen += 1;
        if a.stats {
            for book in [&mut window, &mut total] {
                let t = book.entry(sample.key.clone()).or_default();
                t.messages += 1;
                t.bytes += sample.payload.len() as u64;
            }
        } else if a.json {
            let line = serde_json::json!({
                "key": sample.key, "kind": if sample.put { "put" } else { "delete" }, "encoding": sample.encoding,
                "bytes": sample.payload.len(), "value": view::to_json(&sample.payload),
            });
            println!("{line}");
        } else {
            println!("{} {}", sample.key, view::render(&sample.payload));
        }
        if a.count.is_some_and(|c| seen >= c) {
            break;
        }
    }
    if a.stats {
        print_stats(&total, started.elapsed().as_secs_f64(), a.json, "total")?;
    }
    // Undeclare first and let what is in flight arrive: closing a session with samples still
    // coming made Zenoh log `ERROR Received Data for unknown key_expr` once per sample
    // (issue 31: 24 lines at the end of `fleet sub --stats` of a running fleet).
    drop(sub);
    tokio::time::sleep(Duration::from_millis(200)).await;
    drop(rx);
    bus.close().await;
    Ok(())
}

/// Who is declared on one key, from the router's admin space.
#[derive(Default, serde::Serialize)]
struct KeyUse {
    key: String,
    publishers: usize,
    subscribers: usize,
    queryables: usize,
    tokens: usize,
}

/// `fleet keys`: the keys in use under the prefix, from the admin space of the router(s)
/// (`@/<zid>/router/{publisher,subscriber,queryable,token}/<key>`), and the liveliness tokens.
pub async fn keys_in_use(a: KeysArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client).await?;
    let p = bus.prefix().to_string();
    let wait = Duration::from_secs_f64(a.timeout);
    let mut uses = BTreeMap::<String, KeyUse>::new();
    let mut admin_replies = 0;
    for kind in ["publisher", "subscriber", "queryable", "token"] {
        let selector = format!("@/*/router/{kind}/{p}/**");
        for r in bus.get(&selector, None, wait).await? {
            let Some(key) = r.key.as_deref().filter(|_| r.ok) else { continue };
            // @/<zid>/router/<kind>/<the key>
            let Some(k) = key.splitn(5, '/').nth(4) else { continue };
            admin_replies += 1;
            let u = uses.entry(k.to_string()).or_insert_with(|| KeyUse { key: k.to_string(), ..Default::default() });
            match kind {
                "publisher" => u.publishers += 1,
                "subscriber" => u.subscribers += 1,
                "queryable" => u.queryables += 1,
                _ => u.tokens += 1,
            }
        }
    }
    // Without the admin space (e.g. a zenohd started without it), the liveliness tokens still
    // say who is alive.
    if admin_replies == 0 {
        for k in bus.alive_tokens(&keys::all_alive(&p), wait).await? {
            uses.entry(k.clone()).or_insert_with(|| KeyUse { key: k, tokens: 1, ..Default::default() });
        }
    }
    bus.close().await;
    if uses.is_empty() {
        bail!("no keys in use under `{p}` on {} (is the fleet running?)", a.bus.describe());
    }
    let mut out = std::io::stdout().lock();
    if !a.json {
        writeln!(
            out,
            "{:>4} {:>4} {:>4} {:>4}  key   (publishers, subscribers, queryables, liveliness tokens)",
            "pub", "sub", "qry", "tok"
        )?;
    }
    for u in uses.values() {
        if a.json {
            writeln!(out, "{}", serde_json::to_string(u)?)?;
        } else {
            writeln!(out, "{:>4} {:>4} {:>4} {:>4}  {}", u.publishers, u.subscribers, u.queryables, u.tokens, u.key)?;
        }
    }
    if admin_replies == 0 && !a.json {
        writeln!(out, "(the router's admin space did not answer: only liveliness tokens are listed)")?;
    }
    Ok(())
}

/// `fleet completions SHELL`.
pub fn completions(a: CompletionsArgs) -> Result<()> {
    let mut cmd = <crate::Cli as clap::CommandFactory>::command();
    clap_complete::generate(a.shell, &mut cmd, "fleet", &mut std::io::stdout());
    Ok(())
}

/// Prints the one reply of a state query: pretty JSON, or one line with `--json`.
pub fn print_state(body: &serde_json::Value, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string(body)?);
    } else {
        println!("{}", serde_json::to_string_pretty(body)?);
    }
    Ok(())
}

/// `fleet tender ...`.
pub async fn tender(a: TenderArgs) -> Result<()> {
    match a.action {
        TenderAction::Award(w) => award(w).await,
        TenderAction::State(st) => {
            let bus = Bus::open(&st.bus.bus_args(), SessionMode::Client).await?;
            let key = keys::tender_state(bus.prefix());
            let replies = bus.get(&key, None, Duration::from_secs(5)).await?;
            bus.close().await;
            let r = replies
                .into_iter()
                .find(|r| r.ok)
                .with_context(|| format!("no reply on {key} (is the fleet running on {}?)", st.bus.describe()))?;
            print_state(&serde_json::from_slice::<serde_json::Value>(&r.payload)?, st.json)
        }
    }
}

async fn award(a: AwardArgs) -> Result<()> {
    let bus = Bus::open(&a.bus.bus_args(), SessionMode::Client).await?;
    let key = keys::tender_award(bus.prefix());
    let req = AwardRequest { robots: a.robots.clone(), from_s: a.from_s, until_s: a.until_s, b: a.b };
    let replies = bus.get(&key, Some(serde_json::to_vec(&req)?), Duration::from_secs(5)).await?;
    let Some(r) = replies.into_iter().next() else {
        let why =
            silence(&bus, &a.bus, &key, &keys::alive(bus.prefix(), keys::role::TENDER, 0), "the tender-service").await;
        bus.close().await;
        return Err(why);
    };
    bus.close().await;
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

/// Why a command query got no reply, told apart: the process that serves `key` holds the
/// liveliness token `server_token` (a liveliness query every identity may send), so if it is
/// alive the silence is the router's access control refusing this identity's query (Zenoh drops
/// a denied query without an answer), and if it is not the fleet is not there.
pub(crate) async fn silence(
    bus: &Bus,
    tb: &crate::cli::ToolBus,
    key: &str,
    server_token: &str,
    server: &str,
) -> anyhow::Error {
    let alive = bus.alive_tokens(server_token, Duration::from_secs(2)).await.is_ok_and(|t| !t.is_empty());
    match (alive, &tb.identity) {
        (true, Some(id)) => anyhow::anyhow!(
            "no reply on {key}, although {server} is alive: the router's access control refused the query of \
             identity `{id}` (only `operator` may send commands; an `observer` reads)"
        ),
        (true, None) => anyhow::anyhow!(
            "no reply on {key} within 5 s, although {server} is alive on {}: it may be overloaded, or a router's \
             access control refused the query",
            tb.describe()
        ),
        (false, _) => {
            anyhow::anyhow!("no reply on {key}: {server} is not alive on {} (is a fleet running?)", tb.describe())
        }
    }
}
