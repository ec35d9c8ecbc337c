//! `fleet up`: the docker-compose-free multi-process fleet on explicit endpoints.
//!
//! Order: validate the scenario (nothing starts on a bad one), write the resolved scenario to
//! `<out>/scenario.toml` (every child reads that file), start our router (or use `--connect`),
//! wait until it accepts connections, start the relay, the tender-service, one agent per robot
//! and the simulator, wait on their liveliness tokens (never on a sleep), follow the
//! simulator's progress, and stop everybody when the simulator has written the outputs. Any
//! child that dies, or Ctrl-C, stops the fleet and makes `fleet up` exit non-zero naming it.

use crate::children::{Supervisor, describe};
use crate::cli::UpArgs;
use anyhow::{Context, Result, anyhow, bail};
use formation_bus::{Bus, BusArgs, SessionMode, ToArgs};
use formation_core::messages::keys;
use formation_core::scenario::validate;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

mod join;
mod lab;
pub(crate) use lab::endpoint as lab_endpoint;
mod supervise;
use supervise::supervise;

/// The paper's tender-tracking experiment, the default of `fleet up`: compiled into the
/// binary, so `fleet up` works from any directory.
pub const DEFAULT_SCENARIO: &str = "scenarios/paper/h4-g2-b2.toml";
const DEFAULT_SCENARIO_TEXT: &str = include_str!("../../../scenarios/paper/h4-g2-b2.toml");

/// Most robots `fleet up` starts: one agent process each, ~12 MB resident per agent
/// (measured with `ps` on the paper fleet), so 256 agents are ~3 GB; past that, use fewer
/// robots or run in process (`fleet sim`, up to `scenario::bounds::MAX_ROBOTS`).
pub const MAX_FLEET_ROBOTS: usize = 256;

/// Summary of a finished fleet run.
#[derive(Debug)]
pub struct UpOutcome {
    /// Output directory.
    pub out: PathBuf,
    /// Process ids of every child started (all reaped when this is returned).
    pub pids: Vec<u32>,
    /// Wall time from the first child to the end (s).
    pub wall_s: f64,
}

/// Why a secure fleet runs over QUIC (TLS 1.3 inside, mutual authentication, certificate
/// common names for the access control, like `tls/`) and refuses `tls/` endpoints.
pub const TLS_OVER_TCP_UNSOUND: &str = " (Zenoh 1.10's tls/ link reads and writes one rustls stream from two \
     tasks through an UnsafeCell, which rustls does not support: eclipse-zenoh/zenoh#2557; here the chaos proxy \
     aborted within a second of a real-time run with a corrupted allocation of 140 TB. QUIC links keep their \
     send and receive streams apart)";

/// A free UDP port on 127.0.0.1 (for a QUIC listener).
pub fn free_udp_port() -> Result<u16> {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").context("finding a free UDP port on 127.0.0.1")?;
    Ok(s.local_addr()?.port())
}

/// A free TCP port on 127.0.0.1.
pub fn free_port() -> Result<u16> {
    let l = TcpListener::bind("127.0.0.1:0").context("finding a free port on 127.0.0.1")?;
    Ok(l.local_addr()?.port())
}

pub(crate) fn tcp_addr(endpoint: &str) -> Option<SocketAddr> {
    let addr = endpoint.strip_prefix("tcp/").or_else(|| endpoint.strip_prefix("tls/"))?;
    addr.split('#').next()?.parse().ok()
}

/// The host of an endpoint (`quic/198.18.0.1:7447` gives `198.18.0.1`), unless it is on loopback.
fn endpoint_host(endpoint: &str) -> Option<String> {
    let addr = endpoint.split_once('/')?.1.split('#').next()?;
    let host = addr.rsplit_once(':')?.0.trim_start_matches('[').trim_end_matches(']');
    (!formation_bus::is_loopback_endpoint(endpoint)).then(|| host.to_string())
}

pub(crate) fn sibling_binary(dir: &Path, name: &str) -> Result<PathBuf> {
    let p = dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        bail!(
            "binary `{name}` not found in {} (build the workspace: cargo build --release --workspace, or pass --bin-dir)",
            dir.display()
        )
    }
}

/// The scenario file `fleet up` (and `fleet acl`) runs: the given one, or the built-in default.
fn scenario_file(path: Option<&Path>) -> Result<formation_core::scenario::ScenarioFile> {
    match path {
        Some(p) => crate::sim::read_file(p),
        None => toml::from_str(DEFAULT_SCENARIO_TEXT).context("the built-in default scenario"),
    }
}

/// The claim of a `fleet up` on a shared router's prefix (its liveliness token, dropped with
/// the session at the end of the run).
struct PrefixClaim {
    _token: formation_bus::Token,
    _bus: Bus,
}

/// How long a claim waits for every other claim made at the same time to reach it through the
/// router (a token crosses loopback in about a millisecond; two launchers started 40 ms apart
/// both ran before, issue 31).
const CLAIM_SETTLE: Duration = Duration::from_millis(500);

/// Claims `prefix` on a shared router for run `run_id`: declares the claim token
/// ([`keys::launcher_claim`]), waits [`CLAIM_SETTLE`], then refuses when a process of another
/// run is alive under the prefix or another launcher claimed it earlier. Of two launchers that
/// start together each sees the other's claim, and only the earlier claim goes on.
async fn claim_prefix(bus_args: &BusArgs, prefix: &str, run_id: &str, endpoint: &str) -> Result<PrefixClaim> {
    let bus = Bus::open(bus_args, SessionMode::Client).await?;
    let ms = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_millis());
    let mine = keys::launcher_claim(prefix, &format!("{ms:013}-{run_id}"));
    let token = bus.token(&mine).await?;
    tokio::time::sleep(CLAIM_SETTLE).await;
    let tokens = bus.alive_tokens(&keys::all_alive(prefix), Duration::from_secs(2)).await?;
    let claims = keys::launcher_claims(prefix);
    let claims = claims.trim_end_matches('*');
    let (launchers, processes): (Vec<&String>, Vec<&String>) =
        tokens.iter().filter(|t| **t != mine).partition(|t| t.starts_with(claims));
    if !processes.is_empty() {
        bail!(
            "the prefix `{prefix}` is in use on {endpoint}: {} process(es) of another run are alive ({}); \
             pick another prefix with --prefix NAME (every key of a run is under it)",
            processes.len(),
            processes.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", ")
        );
    }
    if let Some(first) = launchers.iter().filter(|t| t.as_str() < mine.as_str()).min() {
        bail!(
            "the prefix `{prefix}` is in use on {endpoint}: another `fleet up` claimed it first ({first}, run {}); \
             pick another prefix with --prefix NAME (every key of a run is under it)",
            first.rsplit('-').next().unwrap_or("?")
        );
    }
    tracing::info!(prefix, claim = %mine, "claimed the prefix on the shared router");
    Ok(PrefixClaim { _token: token, _bus: bus })
}

/// The robot count of a scenario (validated), for `fleet acl`.
pub fn scenario_robots(path: Option<&Path>) -> Result<usize> {
    let shown = path.map_or_else(|| DEFAULT_SCENARIO.to_string(), |p| p.display().to_string());
    Ok(validate(scenario_file(path)?).with_context(|| format!("invalid scenario {shown}"))?.len())
}

/// `fleet up` (also used by tests and `fleet net-bench`).
pub async fn run(mut a: UpArgs) -> Result<UpOutcome> {
    let defaulted = a.mode == formation_bus::Mode::Realtime && !a.topology_given();
    if defaulted {
        // The fastest real-time topology measured (BENCHMARKS.md "Real time by default"): the
        // samples and torques cross no other process, and a host's tick is one message.
        a.agents_per_process = Some(crate::cli::REALTIME_AGENTS_PER_PROCESS);
        a.sim_hosts_router = true;
        tracing::info!(
            agents_per_process = crate::cli::REALTIME_AGENTS_PER_PROCESS,
            "real time with no topology flag: agent hosts of 8 robots, the simulator as the router \
             (--agents-per-process 1 for a process per robot through `fleet router`)"
        );
    }
    let path = a.scenario.clone().unwrap_or_else(|| PathBuf::from(DEFAULT_SCENARIO));
    let file = scenario_file(a.scenario.as_deref())?;
    let file = a.overrides.apply(file)?;
    let s = validate(file.clone()).with_context(|| format!("invalid scenario {}", path.display()))?;
    s.require_sampled("fleet up").with_context(|| format!("invalid scenario {}", path.display()))?;
    let per = a.per();
    // The agents this machine runs (all, unless --agents), and whether it joins a run.
    let local = local_robots(a.agents.as_ref(), s.len(), per)?;
    let joining = a.join.is_some();
    if let Some(j) = &a.join {
        a.connect = Some(j.clone());
    }
    let hosts = s.len().div_ceil(per);
    if hosts > MAX_FLEET_ROBOTS {
        bail!(
            "invalid scenario {}: robots: {} robots would start {} processes; fleet up starts at most {MAX_FLEET_ROBOTS} \
             agent processes (~12 MB each); put several robots in one with --agents-per-process K, or run it in \
             process with `fleet sim`",
            path.display(),
            s.len(),
            hosts + 4
        );
    }
    if !(a.rate.is_finite() && a.rate > 0.0) {
        bail!("--rate {}: must be a positive number", a.rate);
    }
    keys::check_prefix(&a.prefix).map_err(|e| anyhow!("--prefix: {e}"))?;
    check_security_flags(&a)?;
    // The lab (made now: the scenario and the flags are valid), its router on h0's address;
    // named after the run.
    a.run_id.get_or_insert_with(formation_bus::new_run_id);
    let lab = lab::prepare(&a)?;
    let udp = a.lab_transport == crate::cli::LabTransport::Udp;
    if let Some(l) = &lab {
        a.listen = Some(lab::endpoint(&l.lab, 0, a.secure, udp));
    }
    if s.chaos.has_kernel_faults() && lab.is_none() {
        bail!(
            "invalid scenario {}: its plan has kernel faults (layer = \"kernel\"), which act on lab hosts' links: \
             run it with --lab-hosts N (or --lab NAME)",
            path.display()
        );
    }
    // Checked before anything starts; carried out by the progress of the run.
    let mut kernel = match &lab {
        Some(l) if s.chaos.has_kernel_faults() => Some(
            crate::lab::faults::KernelChaos::new(&l.lab, &s.chaos.kernel)
                .with_context(|| format!("invalid scenario {}", path.display()))?,
        ),
        _ => None,
    };
    let (mut routers, endpoints) = crate::routers::Routers::choose(&a)?;
    let per_host = lab.as_ref().filter(|_| a.lab_routers == crate::cli::LabRouters::PerHost);
    if let Some(l) = per_host {
        // Every process is a client of its own host's router; the launcher's of h0's.
        routers = crate::routers::Routers::per_host(&l.lab, a.secure, udp);
    }
    // Router processes of the fleet's own (none when the proxy or the simulator is the router).
    let own_routers = if a.proxy_hosts_router || a.sim_hosts_router { 0 } else { routers.endpoints.len() };
    // What ran, for metrics.json (`fleet.topology`): a reader of a run's outputs sees which
    // processes carried its ticks, and whether a flag or the real-time default chose them.
    let topology = serde_json::json!({
        "agents_per_process": per,
        "agent_processes": hosts,
        "router": match (a.sim_hosts_router, a.proxy_hosts_router, a.connect.is_some()) {
            (true, _, _) => "simulator".to_string(),
            (_, true, _) => "chaos".to_string(),
            (_, _, true) => "external (--connect)".to_string(),
            _ => format!("fleet router x{}", routers.endpoints.len()),
        },
        "wire": if per > 1 && !a.per_robot_wire { "batched" } else { "per-robot" },
        "chosen_by": if defaulted { "real-time default" } else { "command line" },
    });
    crate::nemesis::check_plan(&s.process_faults, per, own_routers)
        .with_context(|| format!("invalid scenario {}", path.display()))?;
    let mut restarts =
        crate::restart::Restarts::new(a.restart, &a.restart_role, a.restart_limit, a.restart_window_s, own_routers)?
            .after_the_grace(formation_bus::token_loss_grace(a.mode));
    // A port in use is refused before anything starts.
    let view_listener = match a.view {
        Some(addr) => Some(crate::live::bind(addr).await?),
        None => None,
    };
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let resolved = a.out.join("scenario.toml");
    std::fs::write(&resolved, toml::to_string(&file)?).with_context(|| format!("writing {}", resolved.display()))?;
    let bin_dir = match &a.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?.parent().map(Path::to_path_buf).context("locating the fleet binary")?,
    };
    let fleet = std::env::current_exe()?;
    let programs = ["chaos", "tender-service", "agent", "simulator"]
        .iter()
        .map(|n| sibling_binary(&bin_dir, n).map(|p| (*n, p)))
        .collect::<Result<std::collections::HashMap<_, _>>>()?;

    let bar = if a.quiet || a.json {
        ProgressBar::with_draw_target(Some(s.sim.ticks as u64), ProgressDrawTarget::hidden())
    } else {
        let b = ProgressBar::new(s.sim.ticks as u64);
        b.set_style(
            ProgressStyle::with_template("{prefix:>12} [{bar:30}] {msg} ({elapsed})")
                .expect("static template")
                .progress_chars("=> "),
        );
        b
    };
    bar.set_prefix("fleet");
    bar.set_message("starting");
    let started = Instant::now();
    let mut sup = Supervisor::new(&a.out.join("logs"), bar.clone(), a.quiet || a.json)?;
    if let Some(l) = &lab {
        for name in ["simulator", "tender", "chaos"] {
            sup.place(name, &l.lab, 0);
        }
        for i in 0..routers.endpoints.len() {
            sup.place(&routers.name(i), &l.lab, if routers.star { i } else { 0 });
        }
        let processes = s.len().div_ceil(per);
        for (j, first) in (1..=s.len()).step_by(per).enumerate() {
            sup.place(&agent_process(first, per, s.len()), &l.lab, lab::agent_host(j, processes, l.lab.hosts));
        }
        tracing::info!(
            lab = %l.lab.name, subnet = %l.lab.cidr(), hosts = l.lab.hosts + 1,
            "lab hosts: router, simulator, tender-service, chaos proxy on h0; agents on h1..h{}", l.lab.hosts
        );
    }
    // Every child is started from its own typed flags (`ToArgs`), never from strings.
    let run_id = a.run_id.clone().unwrap_or_else(formation_bus::new_run_id);
    let run_file = a.out.join("run_id");
    std::fs::write(&run_file, format!("{run_id}\n")).with_context(|| format!("writing {}", run_file.display()))?;
    // The addresses the router is reached at: every lab host's (a router per host names them
    // all), or a --listen that is not on loopback.
    let cert_hosts: Vec<String> = match &lab {
        Some(l) => (0..=l.lab.hosts).map(|k| l.lab.addr(k).to_string()).collect(),
        None => a.listen.iter().filter_map(|l| endpoint_host(l)).collect(),
    };
    // A joining machine holds only its own agents' certificates and the observer's (its
    // launcher reads the run, never commands it).
    let identities: Vec<String> = match joining {
        true => std::iter::once("observer".to_string())
            .chain(
                formation_bus::acl::agent_processes(s.len(), per)
                    .iter()
                    .filter(|set| local.contains(&set[0]))
                    .map(|set| formation_bus::acl::process_identity(set)),
            )
            .collect(),
        false => formation_bus::acl::identities(s.len(), per),
    };
    let secure = if a.secure { Some(secure_setup(&a, s.len(), per, cert_hosts, &identities)?) } else { None };
    let bus = BusArgs {
        run_id: Some(run_id.clone()),
        certs: secure.as_ref().map(|(dir, _)| dir.clone()),
        connect: endpoints.clone(),
        ..BusArgs::client(&endpoints[0], &a.prefix)
    };
    // Each child proves its own identity (the launcher's own sessions are the operator's).
    let as_id = |id: String| BusArgs { identity: bus.certs.as_ref().map(|_| id), ..bus.clone() };
    // Comma-separated, as --connect and FLEET_CONNECT take them.
    let endpoint = endpoints.join(",");
    let endpoint_file = a.out.join("endpoint");
    std::fs::write(&endpoint_file, format!("{endpoint}\n"))
        .with_context(|| format!("writing {}", endpoint_file.display()))?;
    // The agent hosts' batches (none with one robot per process or --per-robot-wire).
    let hosts = batched_hosts(&a, s.len());
    let zrt = formation_bus::runtime::child_env(a.zenoh_runtime == "compact");
    let mut plant = simulator::Args::new(as_id("simulator".into()), resolved.clone(), a.mode);
    plant.rate = a.rate;
    plant.out = Some(a.out.clone());
    plant.lockstep_deadline_ms = a.lockstep_deadline_ms;
    plant.settle_s = a.settle_s;
    plant.wait_fleet_s = a.startup_timeout_s;
    plant.no_figures = a.no_figures;
    plant.hosts = hosts.clone();
    if a.proxy_hosts_router {
        // The chaos proxy is the router: it listens, everybody else connects to it.
        let listen = BusArgs {
            listen: vec![endpoint.clone()],
            session_mode: Some(formation_bus::SessionMode::Router),
            prefix: a.prefix.clone(),
            run_id: Some(run_id.clone()),
            ..Default::default()
        };
        // Secure: the proxy proves the chaos identity and enforces the access control.
        let listen = BusArgs {
            certs: secure.as_ref().map(|(d, _)| d.clone()),
            identity: secure.as_ref().map(|_| "chaos".into()),
            access_control: secure.as_ref().filter(|_| !a.without_access_control).map(|(_, acl)| acl.clone()),
            ..listen
        };
        let proxy = chaos::relay::Args::new(listen, resolved.clone(), a.mode);
        sup.spawn("chaos", &programs["chaos"], &chaos::relay::Args { hosts: hosts.clone(), ..proxy }.to_args())?;
        wait_router(&mut sup, "chaos", &endpoint)?;
    } else if a.sim_hosts_router {
        // The simulator is the router: it starts first and waits for the fleet's tokens as
        // always. It keeps Zenoh's pools, as every process that routes (see --zenoh-runtime).
        plant.bus = BusArgs {
            listen: vec![endpoint.clone()],
            session_mode: Some(formation_bus::SessionMode::Router),
            connect: Vec::new(),
            // Secure: the router's access control, enforced by the simulator that hosts it.
            access_control: secure.as_ref().filter(|_| !a.without_access_control).map(|(_, acl)| acl.clone()),
            ..plant.bus
        };
        sup.spawn_env("simulator", &programs["simulator"], &plant.to_args(), None)?;
        wait_router(&mut sup, "simulator", &endpoint)?;
    } else if !joining {
        // A lab's router listens on h0's address, which only the lab and this machine reach.
        routers.start(
            &mut sup,
            &fleet,
            secure.as_ref(),
            a.insecure || (lab.is_some() && !a.secure),
            a.without_access_control,
        )?;
    }
    // One run per prefix: on a shared router, a second fleet on the same prefix would start on
    // the first one's liveliness tokens and mix with its traffic. Held to the end of the run.
    let _claim = match a.connect.is_some() && !joining {
        true => Some(claim_prefix(&as_id("operator".into()), &a.prefix, &run_id, &endpoint).await?),
        false => None,
    };
    // The recorder subscribes before any other process starts: it sees every token and tick 0.
    let recording = match &a.record {
        Some(path) => Some(start_recording(&a, &as_id("operator".into()), path, &file, &s).await?),
        None => None,
    };
    // The live view reads with the observer's identity (it never commands).
    let view = match view_listener {
        Some(l) => {
            let v = crate::live::start_for_fleet(&as_id("observer".into()), l, &s).await?;
            let line = format!("live view on http://{}/", v.addr());
            if a.json {
                eprintln!("{line}");
            } else {
                bar.suspend(|| println!("{line}"));
            }
            Some(v)
        }
        None => None,
    };
    let what = if joining { "joining the run" } else { "starting the fleet" };
    tracing::info!(%endpoint, %run_id, scenario = %s.name, robots = s.len(), mode = a.mode.as_str(), "{what}");
    // Ready to paste into another shell: every tool (fleet get/sub/keys, agent, ...) reads it.
    let mut export = format!(
        "export {}={endpoint} {}={} {}={run_id}",
        formation_bus::ENV_CONNECT,
        formation_bus::ENV_PREFIX,
        a.prefix,
        formation_bus::ENV_RUN_ID
    );
    if let Some((certs, _)) = &secure {
        // The operator may command; use FLEET_IDENTITY=observer to only read.
        export.push_str(&format!(
            " {}={} {}=operator",
            formation_bus::ENV_CERTS,
            certs.display(),
            formation_bus::ENV_IDENTITY
        ));
    }
    if a.json {
        eprintln!("{export}");
    } else {
        bar.suspend(|| println!("{export}"));
    }
    if !a.proxy_hosts_router && !joining {
        let proxy = chaos::relay::Args::new(as_id("chaos".into()), resolved.clone(), a.mode);
        let proxy = chaos::relay::Args { hosts: hosts.clone(), ..proxy };
        sup.spawn("chaos", &programs["chaos"], &proxy.to_args())?;
    }
    if !joining {
        let tender = tender_service::node::Args::new(as_id("tender".into()), resolved.clone());
        sup.spawn_env("tender", &programs["tender-service"], &tender.to_args(), zrt)?;
    }
    // Big agent hosts keep Zenoh's pools (formation_bus::runtime::COMPACT_MAX_ROBOTS_PER_PROCESS).
    let agent_zrt = match per > formation_bus::runtime::COMPACT_MAX_ROBOTS_PER_PROCESS {
        true => {
            if zrt.is_some() {
                tracing::info!(
                    agents_per_process = per,
                    max = formation_bus::runtime::COMPACT_MAX_ROBOTS_PER_PROCESS,
                    "agent hosts this large keep Zenoh's thread pools (the compact runtime wedges them)"
                );
            }
            None
        }
        false => zrt,
    };
    for first in (1..=s.len()).step_by(per).filter(|f| local.contains(f)) {
        let ids: Vec<usize> = host_robots(first, per, s.len());
        let mut agent_bus = as_id(formation_bus::acl::process_identity(&ids));
        if let Some(l) = per_host {
            // The router of the agent's own lab host.
            let k = lab::agent_host((first - 1) / per, s.len().div_ceil(per), l.lab.hosts);
            agent_bus.connect = vec![routers.endpoints[k].clone()];
        }
        let agent = agent::node::Args::host(agent_bus, resolved.clone(), ids.clone(), a.mode);
        let agent = agent::node::Args { recover: a.recover, rate: a.rate, batch: !hosts.is_empty(), ..agent };
        sup.spawn_env(&agent_process(first, per, s.len()), &programs["agent"], &agent.to_args(), agent_zrt)?;
    }
    if !a.sim_hosts_router && !joining {
        sup.spawn_env("simulator", &programs["simulator"], &plant.to_args(), zrt)?;
    }

    if joining {
        return join::finish(&a, &s, &local, &as_id("observer".into()), sup, &mut restarts, &bar, started).await;
    }
    let result = supervise(&a, &s, &as_id("operator".into()), &mut sup, &mut restarts, &bar, kernel.as_mut()).await;
    if let Err(e) = &result
        && !crate::ExitWith::is_outcome(e)
    {
        // Stopping early (a child died, a signal): give the simulator the grace period to
        // write what it has first, then say in its outputs why the run stopped.
        let _ = sup.stop_one("simulator", Duration::from_secs_f64(a.grace_s.max(1.0) * 2.0));
        amend_aborted(&a.out, &format!("{e:#}"));
    }
    bar.finish_and_clear();
    let killed = sup.stop_all(Duration::from_secs_f64(a.grace_s));
    if !killed.is_empty() {
        tracing::warn!(?killed, "children did not stop on SIGTERM within the grace period and were killed");
    }
    let pids = sup.pids();
    // The CPU each process used while the fleet ran (user + system, from /proc; each read
    // last when it exited): what a tick costs the machine, process by process.
    let cpu = sup.cpu_since_mark();
    let total: f64 = cpu.iter().map(|(_, c)| c).sum();
    let per_process: serde_json::Map<String, serde_json::Value> =
        cpu.into_iter().map(|(n, c)| (n, serde_json::json!((c * 1e3).round() / 1e3))).collect();
    amend_metrics(
        &a.out,
        "cpu",
        serde_json::json!({"since": "fleet alive", "total_s": (total * 1e3).round() / 1e3, "per_process_s": per_process}),
    );
    drop(sup);
    if let Some(k) = kernel.as_mut() {
        amend_metrics(&a.out, "kernel_faults", k.finish());
    }
    // Every child is gone: the lab made for this run can go (the guard, also on errors).
    drop(lab);
    restarts.amend(&a.out);
    amend_metrics(&a.out, "topology", topology);
    if let Some(v) = view {
        v.stop().await;
    }
    if let Some((rbus, live)) = recording {
        // After every child stopped: their last messages and tokens are in.
        let summary = live.finish();
        rbus.close().await;
        match summary {
            Ok(s) => {
                std::fs::write(a.out.join("recording.json"), serde_json::to_vec_pretty(&s)?)?;
                if !a.json {
                    crate::record::print_summary(&s, false)?;
                }
            }
            Err(e) if result.is_ok() => return Err(e.context("the recording of the run")),
            Err(e) => tracing::error!("the recording of the run: {e:#}"),
        }
    }
    result?;
    let wall_s = started.elapsed().as_secs_f64();
    if !a.json {
        println!("fleet finished in {wall_s:.1} s: outputs in {}", a.out.display());
    }
    Ok(UpOutcome { out: a.out.clone(), pids, wall_s })
}

/// `fleet up --record`: a session of its own, the resolved scenario and the chaos plan attached.
async fn start_recording(
    a: &UpArgs,
    bus: &BusArgs,
    path: &Path,
    file: &formation_core::scenario::ScenarioFile,
    s: &formation_core::scenario::Scenario,
) -> Result<(Bus, crate::record::Live)> {
    let rbus = Bus::open(bus, SessionMode::Client).await.context("the recorder's session")?;
    let key = format!("{}/**", a.prefix);
    let mut fleet = crate::record::fleet_metadata(&rbus, &key, "fleet up --record");
    fleet.insert("mode".into(), a.mode.as_str().into());
    fleet.insert("scenario".into(), s.name.clone());
    fleet.insert("robots".into(), s.len().to_string());
    let header = crate::recording::Header {
        fleet,
        attachments: vec![
            ("scenario.toml".into(), "application/toml".into(), toml::to_string(file)?.into_bytes()),
            ("chaos_plan.json".into(), "application/json".into(), serde_json::to_vec_pretty(&s.chaos)?),
        ],
    };
    let live = crate::record::Live::start(&rbus, &key, path, header, formation_bus::token_loss_grace(a.mode))
        .await
        .with_context(|| format!("--record {}", path.display()))?;
    Ok((rbus, live))
}

/// Refuses flag combinations that would start an open or a broken fleet, before anything runs.
fn check_security_flags(a: &UpArgs) -> Result<()> {
    if a.secure {
        if a.connect.is_some() && a.certs.is_none() {
            bail!(
                "--secure --connect needs --certs DIR: the existing router must trust the CA that signed the fleet's certificates"
            );
        }
        if let Some(ep) = a.listen.as_ref().or(a.connect.as_ref()).filter(|e| !e.starts_with("quic/")) {
            bail!("--secure needs a quic/HOST:PORT endpoint, not {ep}{}", TLS_OVER_TCP_UNSOUND);
        }
    } else if !a.insecure
        && let Some(l) = &a.listen
    {
        crate::tools::refuse_open_listen(std::slice::from_ref(l), "fleet up", "--secure")?;
    }
    Ok(())
}

/// The certificates (given, or made into OUT/certs) and the access control file of a secure run.
fn secure_setup(
    a: &UpArgs,
    robots: usize,
    per: usize,
    hosts: Vec<String>,
    ids: &[String],
) -> Result<(PathBuf, PathBuf)> {
    let certs = match &a.certs {
        Some(d) => {
            for id in ids {
                let f = d.join(format!("{id}.pem"));
                if !f.is_file() {
                    bail!(
                        "--certs {}: no {} (make them with `fleet certs --out {} --robots {robots}{}`)",
                        d.display(),
                        f.display(),
                        d.display(),
                        if per > 1 { format!(" --agents-per-process {per}") } else { String::new() }
                    );
                }
            }
            d.clone()
        }
        None => {
            let d = a.out.join("certs");
            let spec = crate::certs::CertSpec { out: d.clone(), robots, per, hosts, force: true, days: 30 };
            crate::certs::make(&spec).context("making certificates for --secure")?;
            d
        }
    };
    let acl = a.out.join("access_control.json5");
    let text = serde_json::to_string_pretty(&formation_bus::acl::access_control(&a.prefix, robots, per))?;
    std::fs::write(&acl, text).with_context(|| format!("writing {}", acl.display()))?;
    if a.without_access_control {
        tracing::warn!(certs = %certs.display(), "fleet net-bench --security tls: mutual TLS WITHOUT the access control (a measurement)");
    } else {
        tracing::info!(certs = %certs.display(), access_control = %acl.display(), "secure fleet: mutual TLS and access control");
    }
    Ok((certs, acl))
}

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

/// Waits until child `name` has printed a line containing `needle` (bounded; fails if it exits).
pub(crate) fn wait_line(sup: &mut Supervisor, name: &str, needle: &str, timeout: Duration) -> Result<()> {
    let deadline = Instant::now() + timeout;
    while !sup.tail(name).iter().any(|l| l.contains(needle)) {
        if let Some((who, st)) = sup.poll() {
            bail!("{who} exited ({}) before the router listened:\n{}", describe(&st), sup.tail(&who).join("\n"));
        }
        if Instant::now() >= deadline {
            bail!("{name} did not say `{needle}` within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    Ok(())
}

/// Waits until child `name`, which hosts the router on `endpoint`, accepts connections: a TCP
/// port to connect to, or (QUIC, UDP) its log line saying it listens.
fn wait_router(sup: &mut Supervisor, name: &str, endpoint: &str) -> Result<()> {
    match tcp_addr(endpoint) {
        Some(addr) => wait_port(addr, Duration::from_secs(15), sup),
        None => wait_line(sup, name, formation_bus::ROUTER_LISTENING, Duration::from_secs(15)),
    }
}

pub(crate) fn wait_port(addr: SocketAddr, timeout: Duration, sup: &mut Supervisor) -> Result<()> {
    let deadline = Instant::now() + timeout;
    loop {
        if TcpStream::connect_timeout(&addr, Duration::from_millis(200)).is_ok() {
            return Ok(());
        }
        if let Some((name, st)) = sup.poll() {
            bail!(
                "{name} exited ({}) before the router accepted connections:\n{}",
                describe(&st),
                sup.tail(&name).join("\n")
            );
        }
        if Instant::now() >= deadline {
            bail!("the router did not accept connections on {addr} within {timeout:?}");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The robots whose agents this machine starts: `--agents` (checked against the fleet and
/// its hosts of `per`), else all of them.
fn local_robots(agents: Option<&formation_core::Ids>, robots: usize, per: usize) -> Result<Vec<usize>> {
    let Some(set) = agents else { return Ok((1..=robots).collect()) };
    if let Some(i) = set.0.iter().find(|&&i| i > robots) {
        bail!("--agents {set}: robot {i} is not in the fleet (robots 1..={robots})");
    }
    for first in (1..=robots).step_by(per) {
        let host = host_robots(first, per, robots);
        let here = host.iter().filter(|i| set.0.contains(i)).count();
        if here != 0 && here != host.len() {
            bail!(
                "--agents {set}: with --agents-per-process {per} robots {} share one process; give all of them or none",
                formation_core::Ids(host)
            );
        }
    }
    let mut v = set.0.clone();
    v.sort_unstable();
    Ok(v)
}

/// The robots of the agent host whose first robot is `first` (hosts of `per`).
fn host_robots(first: usize, per: usize, robots: usize) -> Vec<usize> {
    (first..=(first + per - 1).min(robots)).collect()
}

/// The agent hosts whose messages are batched: every host of more than one robot, unless
/// `--per-robot-wire`.
fn batched_hosts(a: &UpArgs, robots: usize) -> Vec<formation_core::Ids> {
    let per = a.per();
    match per > 1 && !a.per_robot_wire {
        true => (1..=robots).step_by(per).map(|f| formation_core::Ids(host_robots(f, per, robots))).collect(),
        false => Vec::new(),
    }
}

/// The name of the agent process that runs robot `i`: `agent-3`, or for a host of `per`
/// robots `agent-1-4`.
pub fn agent_process(i: usize, per: usize, robots: usize) -> String {
    let first = (i - 1) / per * per + 1;
    let last = (first + per - 1).min(robots);
    if first == last { format!("agent-{first}") } else { format!("agent-{first}-{last}") }
}

/// Adds `fleet.<key>` to the run's metrics.json (when the simulator wrote one).
fn amend_metrics(out: &Path, key: &str, value: serde_json::Value) {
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
fn amend_aborted(out: &Path, reason: &str) {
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

#[cfg(test)]
mod tests {
    use super::{agent_process, local_robots};
    use formation_core::Ids;

    #[test]
    fn the_agents_of_a_machine_are_whole_hosts_of_the_fleet() {
        assert_eq!(local_robots(None, 3, 1).unwrap(), [1, 2, 3]);
        assert_eq!(local_robots(Some(&Ids(vec![7, 5, 6])), 8, 1).unwrap(), [5, 6, 7]);
        assert!(local_robots(Some(&Ids(Vec::new())), 8, 1).unwrap().is_empty(), "--agents none");
        assert!(local_robots(Some(&Ids(vec![9])), 8, 1).unwrap_err().to_string().contains("not in the fleet"));
        assert_eq!(local_robots(Some(&Ids(vec![4, 5, 6])), 8, 3).unwrap(), [4, 5, 6]);
        let e = local_robots(Some(&Ids(vec![3, 4])), 8, 3).unwrap_err().to_string();
        assert!(e.contains("robots 1-3 share one process"), "{e}");
    }

    #[test]
    fn each_robot_is_in_the_process_of_its_host() {
        assert_eq!(agent_process(3, 1, 8), "agent-3");
        assert_eq!(agent_process(3, 3, 8), "agent-1-3");
        assert_eq!(agent_process(4, 3, 8), "agent-4-6");
        assert_eq!(agent_process(8, 3, 8), "agent-7-8");
        assert_eq!(agent_process(7, 3, 7), "agent-7");
        assert_eq!(agent_process(5, 8, 8), "agent-1-8");
    }
}
