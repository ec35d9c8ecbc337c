//! `fleet sim`, `fleet generate` and `fleet check`.

use crate::cli::{CheckArgs, GenerateArgs, SimArgs};
use anyhow::{Context, Result, bail};
use formation_core::SimClock;
use formation_core::scenario::{Scenario, ScenarioFile, generate as generate_file, validate};
use formation_sim::output as report;
use formation_sim::{Recording, RunOptions};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::Path;

/// Reads a scenario file without validating it (so CLI overrides can be applied first). A file
/// over the size limit is refused from its length on disk, before it is read.
pub fn read_file(path: &Path) -> Result<ScenarioFile> {
    let limit = formation_core::scenario::bounds::MAX_SCENARIO_BYTES;
    let len = std::fs::metadata(path).with_context(|| format!("reading scenario {}", path.display()))?.len();
    if len > limit as u64 {
        bail!(
            "invalid scenario {}: {len} bytes: a scenario file may have at most {limit} (refused before reading)",
            path.display()
        );
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("reading scenario {}", path.display()))?;
    ScenarioFile::parse(&text).with_context(|| format!("invalid scenario {}", path.display()))
}

/// Reads a fault plan file (`seed` and `[[fault]]`; validated with the scenario).
pub fn read_plan(path: &Path) -> Result<formation_core::faults::ChaosFile> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading fault plan {}", path.display()))?;
    toml::from_str(&text)
        .map_err(|e| formation_core::scenario::ConfigError::Parse(e.to_string()))
        .with_context(|| format!("invalid fault plan {}", path.display()))
}

/// Runs a validated scenario in process with a progress bar on stderr, on `threads` threads
/// (0: every core for large fleets, [`formation_sim::parallel::auto_threads`]).
pub fn run_with_progress(s: &Scenario, label: &str, threads: usize) -> Recording {
    let bar = ProgressBar::new(s.sim.ticks as u64);
    bar.set_style(
        ProgressStyle::with_template("{prefix:>14} [{bar:30}] {msg} ({elapsed})")
            .expect("static template")
            .progress_chars("=> "),
    );
    bar.set_prefix(label.to_string());
    let period = s.sim.control_period;
    let horizon = s.sim.horizon;
    let update = |k: usize, _total: usize| {
        bar.set_position(k as u64);
        bar.set_message(format!("t = {:.1} / {horizon} s", SimClock::new(period).time(k as u64)));
    };
    let opts = RunOptions { settling_history: true, progress: Some(&update), progress_every: 500, threads };
    let rec = formation_sim::run(s, &opts);
    bar.finish_and_clear();
    rec
}

/// `fleet sim`.
pub fn run(a: SimArgs) -> Result<()> {
    let path = a.scenario.clone().unwrap_or_else(|| DEFAULT_SCENARIO.into());
    let mut file = scenario_file(a.scenario.as_deref())?;
    if let Some(c) = &a.controller {
        file.simulation.controller = c.clone();
    }
    if let Some(i) = &a.integrator {
        file.simulation.integrator = i.clone();
    }
    if let Some(x) = a.rtol {
        file.simulation.rtol = x;
    }
    if let Some(x) = a.atol {
        file.simulation.atol = x;
    }
    if let Some(p) = &a.neighbour_data {
        file.simulation.neighbour_data = p.clone();
    }
    file = a.overrides.apply(file)?;
    let s = validate(file.clone()).with_context(|| format!("invalid scenario {}", a.overrides.source(&path)))?;
    if s.chaos.has_kernel_faults() {
        bail!(
            "{}: its plan has kernel faults (layer = \"kernel\"), which act on lab hosts' network stacks; \
             `fleet sim` runs in one process with no network: run it with `fleet up --lab-hosts N`",
            path.display()
        );
    }
    tracing::info!(
        scenario = %s.name, robots = s.len(), horizon_s = s.sim.horizon, ticks = s.sim.ticks,
        controller = s.sim.controller.as_str(), "running in process"
    );
    let rec = run_with_progress(&s, &s.name, a.threads);
    let mut metrics = serde_json::to_value(rec.metrics(&s))?;
    if a.compare_accurate {
        let mut acc = file;
        acc.simulation.integrator = "dopri5".into();
        acc.simulation.rtol = 1e-10;
        acc.simulation.atol = 1e-12;
        let sa = validate(acc)?;
        let ra = run_with_progress(&sa, "accurate", a.threads);
        let d = report::max_state_difference(&rec, &ra);
        tracing::info!(
            max_q_difference = d.q,
            max_dq_difference = d.dq,
            "fixed-step vs accurate mode (dopri5, rtol 1e-10)"
        );
        metrics["accurate_mode"] = serde_json::json!({
            "integrator": "dopri5", "rtol": 1e-10, "atol": 1e-12,
            "max_abs_q_difference": d.q, "max_abs_dq_difference": d.dq,
            "formation_error_final": ra.formation_error_final,
        });
    }
    report::write_run(&a.out, &s, &rec, &metrics, !a.no_figures)?;
    if let Some(formation_sim::record::End::Diverged(d)) = &rec.end {
        return Err(crate::ExitWith::diverged(format!(
            "{}: the run DIVERGED at t = {} s (robot {}, {}); outputs up to then in {}",
            s.name,
            d.t_s,
            d.robot,
            d.what,
            a.out.display()
        )));
    }
    println!(
        "{}: formation error at T = {:.3e}, max speed at T = {:.3e} rad/s, wall {:.3} s -> {}",
        s.name,
        rec.formation_error_final,
        metrics["max_speed_final"].as_f64().unwrap_or(f64::NAN),
        rec.wall_time_s,
        a.out.display()
    );
    Ok(())
}

/// `fleet generate`.
pub fn generate(a: GenerateArgs) -> Result<()> {
    if a.robots == 0 {
        bail!("--robots: a fleet needs at least one robot");
    }
    if !(a.horizon.is_finite() && a.horizon > 0.0) {
        bail!("--horizon: {} must be a positive number of seconds", a.horizon);
    }
    let file = generate_file(a.robots, a.horizon);
    validate(file.clone()).context("the generated scenario does not validate (a bug)")?;
    let text = format!("# {}\n{}", file.description, toml::to_string(&file)?);
    match a.out {
        Some(p) => std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?,
        None => print!("{text}"),
    }
    Ok(())
}

/// `fleet check`.
pub fn check(a: CheckArgs) -> Result<()> {
    let mut bad = 0;
    for p in &a.scenarios {
        match crate::load_scenario(p) {
            Ok(s) if s.sim.controller == formation_core::scenario::Controller::Sampled => {
                // The sampled law's plant on its own schedule, first (issue 31: a tender value
                // within the bounds that the plant cannot take passed `fleet check`).
                use formation_sim::dry_run::{DryRun, dry_run};
                match dry_run(&s) {
                    DryRun::Diverges(d) => {
                        bad += 1;
                        println!(
                            "{}: the plant diverges in its in-process dry run: robot {} leaves its bounds at t = {} s ({}); \
                             `fleet sim` runs it and reports the divergence",
                            p.display(),
                            d.robot.get(),
                            formation_core::num::Compact(d.t_s),
                            formation_core::num::compact_numbers(&d.what)
                        );
                        continue;
                    }
                    DryRun::TooLarge(work) => {
                        println!("{}: (not dry-run: {work} robot-ticks; `fleet sim` runs it)", p.display())
                    }
                    DryRun::Survives => {}
                }
                describe(p, &s);
            }
            Ok(s) => describe(p, &s),
            Err(e) => {
                bad += 1;
                println!("{}: {e:#}", p.display());
            }
        }
    }
    if bad > 0 {
        bail!("{bad} of {} scenario files are invalid", a.scenarios.len());
    }
    Ok(())
}

/// `fleet check`'s line for a valid scenario.
fn describe(p: &Path, s: &Scenario) {
    let root = formation_core::graph::spanning_tree_root(&s.graph).map(|r| r + 1).unwrap_or(0);
    let phi: Vec<String> = s.gauge.phi.iter().map(|x| format!("{x:+}")).collect();
    println!(
        "{}: ok — {} robots, {} edges, Φ = diag({}), spanning-tree root robot {root}, {} ticks of {} s, {} controller, {}{}",
        p.display(),
        s.len(),
        s.graph.edges().len(),
        phi.join(","),
        s.sim.ticks,
        s.sim.control_period,
        s.sim.controller.as_str(),
        s.protocol.as_str(),
        s.tracking.as_ref().map_or(String::new(), |t| format!(", {} tender phases", t.tenders.phases.len())),
    );
}

/// The paper's tender-tracking experiment, the default of `fleet up`: compiled into the
/// binary, so `fleet up` works from any directory.
pub const DEFAULT_SCENARIO: &str = "scenarios/paper/h4-g2-b2.toml";
const DEFAULT_SCENARIO_TEXT: &str = include_str!("../../scenarios/paper/h4-g2-b2.toml");

/// The scenario file `fleet up`, `fleet sim` and `fleet acl` run: the given one, or the built-in
/// default.
pub(crate) fn scenario_file(path: Option<&Path>) -> Result<formation_core::scenario::ScenarioFile> {
    match path {
        Some(p) => read_file(p),
        None => toml::from_str(DEFAULT_SCENARIO_TEXT).context("the built-in default scenario"),
    }
}

/// The robot count of a scenario (validated), for `fleet acl`.
pub fn scenario_robots(path: Option<&Path>) -> Result<usize> {
    let shown = path.map_or_else(|| DEFAULT_SCENARIO.to_string(), |p| p.display().to_string());
    Ok(formation_core::scenario::validate(scenario_file(path)?)
        .with_context(|| format!("invalid scenario {shown}"))?
        .len())
}

// The overrides are flags (`crate::cli`); applying them reads a plan file, so it is done here.
impl crate::cli::RunOverrides {
    /// What an error names as the run's input: the scenario, and the fault plan that replaced
    /// its `[chaos]` (a field `chaos.*` in the error is then in the plan file).
    pub fn source(&self, scenario: &Path) -> String {
        match &self.chaos {
            Some(plan) => format!("{} with fault plan {}", scenario.display(), plan.display()),
            None => scenario.display().to_string(),
        }
    }

    /// Applies the overrides to a scenario file (reading the plan file, if any).
    pub fn apply(&self, mut file: ScenarioFile) -> anyhow::Result<ScenarioFile> {
        if let Some(h) = self.horizon {
            file = file.with_horizon(h);
        }
        if let Some(r) = self.record_every {
            file.simulation.record_every_s = r;
        }
        if let Some(plan) = &self.chaos {
            file.chaos = Some(read_plan(plan)?);
        }
        if let Some(seed) = self.seed {
            file.chaos.get_or_insert_with(Default::default).seed = seed;
        }
        if let Some(l) = self.on_controller_loss {
            use formation_core::scenario::ControllerLoss;
            file.faults.get_or_insert_with(Default::default).on_controller_loss = Some(match l {
                crate::cli::ControllerLossArg::Brake => ControllerLoss::Brake,
                crate::cli::ControllerLossArg::Hold => ControllerLoss::Hold,
                crate::cli::ControllerLossArg::Zero => ControllerLoss::Zero,
            });
        }
        if let Some(c) = self.checkpoint_every {
            file.faults.get_or_insert_with(Default::default).checkpoint_every = Some(c);
        }
        Ok(file)
    }
}
