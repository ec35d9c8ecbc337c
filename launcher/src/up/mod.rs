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
use crate::hosts::{agent_process, batched_hosts, host_robots, local_robots};
use crate::net::{endpoint_host, sibling_binary, wait_router};
pub use crate::outputs::summary;
use crate::outputs::{amend_aborted, amend_metrics};
use crate::sim::scenario_file;
pub use crate::sim::{DEFAULT_SCENARIO, scenario_robots};
use anyhow::{Context, Result, anyhow, bail};
use formation_bus::{Bus, BusArgs, SessionMode, ToArgs};
use formation_core::messages::keys;
use formation_core::scenario::validate;
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

mod join;
mod lab;
pub(crate) use lab::endpoint as lab_endpoint;
mod routers;
mod supervise;
use supervise::supervise;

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
    let s = validate(file.clone()).with_context(|| format!("invalid scenario {}", a.overrides.source(&path)))?;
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
    let (mut routers, endpoints) = routers::Routers::choose(&a)?;
    let per_host = lab.as_ref().filter(|_| a.lab_routers == crate::cli::LabRouters::PerHost);
    if let Some(l) = per_host {
        // Every process is a client of its own host's router; the launcher's of h0's.
        routers = routers::Routers::per_host(&l.lab, a.secure, udp);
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
        println!("{}", crate::outputs::finished_line(&a.out, wall_s));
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
