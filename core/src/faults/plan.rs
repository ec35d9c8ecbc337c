//! Fault plans: the `[chaos]` section of a scenario file, or a plan file given to
//! `fleet chaos apply` (the same format without the `chaos.` prefix), and their validation.
//!
//! ```toml
//! [chaos]
//! seed = 7
//! [[chaos.fault]]
//! kind = "delay"        # delay | loss | gilbert-elliott | duplicate | reorder | partition
//! from_s = 5.0          # sim time the fault starts (default 0)
//! until_s = 15.0        # sim time it ends, exclusive (default: never)
//! agents = [4]          # every link into or out of these robots, or
//! links = [[1, 2]]      # directed links [from j, to i]; neither = every link of the fleet
//! fixed_ms = 20.0
//! jitter_ms = 5.0
//! jitter = "uniform"    # or "normal" (jitter_ms is then the standard deviation)
//! ```
//!
//! Fields per kind: `delay` fixed_ms, jitter_ms, jitter; `loss` rate; `gilbert-elliott` p
//! (good -> bad per message), r (bad -> good), loss_good (default 0), loss_bad (default 1);
//! `duplicate` rate; `reorder` rate, gap_ms (extra delay of a reordered message, default
//! 5 ms, so the next messages overtake it); `partition` none (every message of its links is
//! dropped). A field that does not belong to the kind is refused, so a typo never silently
//! turns a fault off.

use crate::error::ConfigError;
use serde::{Deserialize, Serialize};

/// `[chaos]` as written.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChaosFile {
    /// Seed of every random draw of the plan.
    #[serde(default)]
    pub seed: u64,
    /// The faults (`[[chaos.fault]]`).
    #[serde(default)]
    pub fault: Vec<FaultFile>,
    /// Topology switches of the plan (`[[chaos.switch]]`, the format of
    /// `[[topology.switch]]`): merged into the scenario's timeline, validated the same way
    /// (structural balance unless `allow_unbalanced`, a spanning tree unless
    /// `allow_no_spanning_tree`). Only in a scenario file: the simulator measures the
    /// formation error under the graph in force, so it must know them from the start.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub switch: Vec<crate::graph::TopologySwitchFile>,
    /// Planned process faults (`[[chaos.process]]`, [`super::process`]): crash, restart or
    /// pause of one of the fleet's processes at a sim time. Only in a scenario file: the
    /// simulator holds the tick boundary while `fleet up` acts.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub process: Vec<super::process::ProcessFaultFile>,
}

/// One `[[chaos.fault]]` as written (see the module doc for the fields of each kind).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultFile {
    /// `delay`, `loss`, `gilbert-elliott`, `duplicate`, `reorder` or `partition`.
    pub kind: String,
    /// Start (sim s, inclusive).
    #[serde(default)]
    pub from_s: f64,
    /// End (sim s, exclusive); absent = until the end of the run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub until_s: Option<f64>,
    /// Directed links `[from, to]` (robot numbers).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub links: Vec<[usize; 2]>,
    /// Robots whose every link (in and out) the fault hits.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub agents: Vec<usize>,
    /// Delay: fixed part (ms).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fixed_ms: Option<f64>,
    /// Delay: jitter (ms): half-width (uniform) or standard deviation (normal).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter_ms: Option<f64>,
    /// Delay: `uniform` (default) or `normal`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub jitter: Option<String>,
    /// Loss, duplicate, reorder: probability per message.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate: Option<f64>,
    /// Gilbert-Elliott: P(good -> bad) per message.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p: Option<f64>,
    /// Gilbert-Elliott: P(bad -> good) per message.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<f64>,
    /// Gilbert-Elliott: loss probability in the good state (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss_good: Option<f64>,
    /// Gilbert-Elliott: loss probability in the bad state (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub loss_bad: Option<f64>,
    /// Reorder: extra delay of a reordered message (ms, default 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gap_ms: Option<f64>,
    /// Which links: `agents` (agent -> agent through the proxy, default), `sensor` (plant ->
    /// agent: the agent holds its last measurement) or `actuator` (agent -> plant: the plant
    /// holds the last torque). Sensor and actuator faults take delay, loss, gilbert-elliott or
    /// partition, scoped to the whole fleet or to `agents`; they run tick by tick in the
    /// simulator (lockstep) and the in-process twin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel: Option<String>,
    /// `proxy` (default: the chaos proxy's faults on whole messages) or `kernel` (a lab host's
    /// network stack on every packet of its link, [`super::kernel`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub layer: Option<String>,
    /// Kernel faults: the lab hosts whose links they hit (none: every agent host).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<usize>,
    /// Kernel bandwidth cap (kbit/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kbit: Option<f64>,
}

/// The links a fault acts on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Channel {
    /// Agent-to-agent data through the chaos proxy.
    #[default]
    Agents,
    /// Plant -> agent measurements.
    Sensor,
    /// Agent -> plant torques.
    Actuator,
}

/// Jitter distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Jitter {
    /// Uniform in [-jitter, +jitter].
    Uniform,
    /// Normal with standard deviation jitter.
    Normal,
}

/// What a fault does to each message of its links.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Effect {
    /// Delay by fixed + jitter (clamped at 0), in seconds.
    Delay {
        /// Fixed part (s).
        fixed_s: f64,
        /// Jitter (s).
        jitter_s: f64,
        /// Distribution.
        jitter: Jitter,
    },
    /// Independent loss.
    Loss {
        /// P(loss).
        rate: f64,
    },
    /// Bursty loss, a two-state Markov chain per link.
    GilbertElliott {
        /// P(good -> bad).
        p: f64,
        /// P(bad -> good).
        r: f64,
        /// P(loss | good).
        loss_good: f64,
        /// P(loss | bad).
        loss_bad: f64,
    },
    /// The message is delivered twice.
    Duplicate {
        /// P(duplicate).
        rate: f64,
    },
    /// The message is held back by `gap_s`, so later messages overtake it.
    Reorder {
        /// P(reorder).
        rate: f64,
        /// Extra delay (s).
        gap_s: f64,
    },
    /// Every message is dropped.
    Partition,
}

impl Effect {
    /// Long-run loss probability of a Gilbert-Elliott chain (stationary mix of both states).
    pub fn mean_loss(&self) -> Option<f64> {
        match *self {
            Self::Loss { rate } => Some(rate),
            Self::GilbertElliott { p, r, loss_good, loss_bad } => {
                let bad = if p + r > 0.0 { p / (p + r) } else { 0.0 };
                Some((1.0 - bad) * loss_good + bad * loss_bad)
            }
            Self::Partition => Some(1.0),
            _ => None,
        }
    }
}

/// Which links a fault hits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scope {
    /// Every link.
    Fleet,
    /// Every link into or out of these robots (1-based).
    Agents(Vec<usize>),
    /// These directed links (from, to), 1-based.
    Links(Vec<(usize, usize)>),
}

impl Scope {
    /// True when the link j -> i (1-based) is hit.
    pub fn hits(&self, from: usize, to: usize) -> bool {
        match self {
            Self::Fleet => true,
            Self::Agents(a) => a.contains(&from) || a.contains(&to),
            Self::Links(l) => l.contains(&(from, to)),
        }
    }
}

/// One validated fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// Links of which kind.
    #[serde(default)]
    pub channel: Channel,
    /// Start (sim s).
    pub from_s: f64,
    /// End (sim s, exclusive; infinity = never).
    pub until_s: f64,
    /// Links.
    pub scope: Scope,
    /// Effect.
    pub effect: Effect,
}

impl Fault {
    /// True at sim time t.
    pub fn active(&self, t: f64) -> bool {
        t >= self.from_s - 1e-12 && t < self.until_s - 1e-12
    }
}

/// A validated plan.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ChaosPlan {
    /// Seed.
    pub seed: u64,
    /// Faults in file order (the order their draws are made in).
    pub faults: Vec<Fault>,
    /// Faults at the lab hosts' network stacks (`layer = "kernel"`), carried out by `fleet up
    /// --lab-hosts`; the proxy and the in-process run have none of them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub kernel: Vec<super::kernel::KernelFault>,
}

impl ChaosPlan {
    /// No faults.
    pub fn is_transparent(&self) -> bool {
        self.faults.is_empty()
    }

    /// True when the plan has faults at the lab hosts' network stacks (`layer = "kernel"`).
    pub fn has_kernel_faults(&self) -> bool {
        !self.kernel.is_empty()
    }

    /// True when some fault acts on the sensor or actuator links.
    pub fn has_plant_faults(&self) -> bool {
        self.faults.iter().any(|f| f.channel != Channel::Agents)
    }

    /// Sim time at which the last fault ends (0 without faults; infinity if one never ends).
    pub fn last_clear_s(&self) -> f64 {
        self.faults.iter().map(|f| f.until_s).fold(0.0, f64::max)
    }

    /// Parses a plan file (`seed` and `[[fault]]` at the top level) for a fleet of `n` robots.
    pub fn from_toml(text: &str, n: usize) -> Result<Self, ConfigError> {
        let file: ChaosFile = toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string()))?;
        if !file.switch.is_empty() {
            return Err(invalid(
                "switch",
                "topology switches belong in the scenario's [chaos] or [[topology.switch]] \
                 (the simulator measures the formation error under them); a runtime plan carries \
                 network faults only",
            ));
        }
        if !file.process.is_empty() {
            return Err(invalid(
                "process",
                "planned process faults belong in the scenario's [chaos] (the simulator holds the tick \
                 boundary for them); at runtime use `fleet chaos kill|pause|resume`",
            ));
        }
        let plan = Self::from_file(&file, n, "")?;
        if plan.has_kernel_faults() {
            return Err(invalid(
                "fault",
                "kernel faults (layer = \"kernel\") belong in the scenario's [chaos] (or fleet up --chaos): the \
                 launcher carries them out on the lab's links from the start; the proxy cannot",
            ));
        }
        if let Some(k) = plan.faults.iter().position(|f| f.channel != Channel::Agents) {
            return Err(invalid(
                format!("fault[{k}].channel"),
                "sensor and actuator faults belong in the scenario's [chaos] (the simulator applies them \
                 from the start); a runtime plan acts on the agent links",
            ));
        }
        Ok(plan)
    }

    /// Validates a `[chaos]` section; `prefix` is prepended to field names in errors
    /// (`"chaos."` inside a scenario file).
    pub fn from_file(file: &ChaosFile, n: usize, prefix: &str) -> Result<Self, ConfigError> {
        let (mut faults, mut kernel) = (Vec::new(), Vec::new());
        for (k, f) in file.fault.iter().enumerate() {
            let at = format!("{prefix}fault[{k}]");
            match f.layer.as_deref() {
                None | Some("proxy") => faults.push(validate_fault(f, n, &at)),
                Some("kernel") => kernel.push(super::kernel::validate(f, &at)?),
                Some(o) => {
                    return Err(invalid(format!("{at}.layer"), format!("\"{o}\": expected \"proxy\" or \"kernel\"")));
                }
            }
        }
        Ok(Self { seed: file.seed, faults: faults_ok(faults)?, kernel })
    }
}

fn faults_ok(v: Vec<Result<Fault, ConfigError>>) -> Result<Vec<Fault>, ConfigError> {
    v.into_iter().collect()
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { field: field.into(), reason: reason.into() }
}

/// The end of a fault's window (infinity when it has none), checked against its start.
pub(crate) fn window(f: &FaultFile, at: &str) -> Result<f64, ConfigError> {
    if !f.from_s.is_finite() || f.from_s < 0.0 {
        return Err(invalid(format!("{at}.from_s"), format!("{} must be a finite time >= 0", f.from_s)));
    }
    match f.until_s {
        None => Ok(f64::INFINITY),
        Some(u) if u.is_finite() && u > f.from_s => Ok(u),
        Some(u) => Err(invalid(format!("{at}.until_s"), format!("{u} must be finite and after from_s {}", f.from_s))),
    }
}

fn validate_fault(f: &FaultFile, n: usize, at: &str) -> Result<Fault, ConfigError> {
    let field = |name: &str| format!("{at}.{name}");
    let until_s = window(f, at)?;
    let robot = |name: &str, id: usize| {
        if (1..=n).contains(&id) { Ok(id) } else { Err(invalid(field(name), format!("robot {id} is not in 1..={n}"))) }
    };
    let scope = match (f.links.is_empty(), f.agents.is_empty()) {
        (true, true) => Scope::Fleet,
        (true, false) => Scope::Agents(f.agents.iter().map(|&a| robot("agents", a)).collect::<Result<_, _>>()?),
        (false, true) => Scope::Links(
            f.links
                .iter()
                .map(|&[j, i]| {
                    if j == i {
                        return Err(invalid(field("links"), format!("[{j}, {i}] is not a link between two robots")));
                    }
                    Ok((robot("links", j)?, robot("links", i)?))
                })
                .collect::<Result<_, _>>()?,
        ),
        (false, false) => return Err(invalid(field("agents"), "give either `links` or `agents`, not both")),
    };
    let prob = |name: &str, v: Option<f64>, default: Option<f64>| -> Result<f64, ConfigError> {
        match v.or(default) {
            None => Err(invalid(field(name), format!("required for kind \"{}\"", f.kind))),
            Some(x) if (0.0..=1.0).contains(&x) => Ok(x),
            Some(x) => Err(invalid(field(name), format!("{x} is not a probability in [0, 1]"))),
        }
    };
    let ms = |name: &str, v: Option<f64>, default: Option<f64>| -> Result<f64, ConfigError> {
        match v.or(default) {
            None => Err(invalid(field(name), format!("required for kind \"{}\"", f.kind))),
            Some(x) if x.is_finite() && (0.0..=60_000.0).contains(&x) => Ok(x * 1e-3),
            Some(x) => Err(invalid(field(name), format!("{x} ms must be in [0, 60000]"))),
        }
    };
    let (effect, used): (Effect, &[&str]) = match f.kind.as_str() {
        "delay" => {
            let jitter = match f.jitter.as_deref() {
                None | Some("uniform") => Jitter::Uniform,
                Some("normal") => Jitter::Normal,
                Some(o) => {
                    return Err(invalid(field("jitter"), format!("\"{o}\": expected \"uniform\" or \"normal\"")));
                }
            };
            let e = Effect::Delay {
                fixed_s: ms("fixed_ms", f.fixed_ms, None)?,
                jitter_s: ms("jitter_ms", f.jitter_ms, Some(0.0))?,
                jitter,
            };
            (e, &["fixed_ms", "jitter_ms", "jitter"])
        }
        "loss" => (Effect::Loss { rate: prob("rate", f.rate, None)? }, &["rate"]),
        "gilbert-elliott" => {
            let e = Effect::GilbertElliott {
                p: prob("p", f.p, None)?,
                r: prob("r", f.r, None)?,
                loss_good: prob("loss_good", f.loss_good, Some(0.0))?,
                loss_bad: prob("loss_bad", f.loss_bad, Some(1.0))?,
            };
            if let Effect::GilbertElliott { p, r, .. } = e
                && p > 0.0
                && r == 0.0
            {
                return Err(invalid(field("r"), "0 makes the bad state absorbing (use kind \"partition\")"));
            }
            (e, &["p", "r", "loss_good", "loss_bad"])
        }
        "duplicate" => (Effect::Duplicate { rate: prob("rate", f.rate, None)? }, &["rate"]),
        "reorder" => (
            Effect::Reorder { rate: prob("rate", f.rate, None)?, gap_s: ms("gap_ms", f.gap_ms, Some(5.0))? },
            &["rate", "gap_ms"],
        ),
        "partition" => (Effect::Partition, &[]),
        other => {
            return Err(invalid(
                field("kind"),
                format!("\"{other}\": expected delay, loss, gilbert-elliott, duplicate, reorder or partition"),
            ));
        }
    };
    if !f.hosts.is_empty() || f.kbit.is_some() {
        return Err(invalid(
            field(if f.kbit.is_some() { "kbit" } else { "hosts" }),
            "belongs to a kernel fault (layer = \"kernel\"); the proxy's faults are scoped with `agents` or `links`",
        ));
    }
    let set: [(&str, bool); 9] = [
        ("fixed_ms", f.fixed_ms.is_some()),
        ("jitter_ms", f.jitter_ms.is_some()),
        ("jitter", f.jitter.is_some()),
        ("rate", f.rate.is_some()),
        ("p", f.p.is_some()),
        ("r", f.r.is_some()),
        ("loss_good", f.loss_good.is_some()),
        ("loss_bad", f.loss_bad.is_some()),
        ("gap_ms", f.gap_ms.is_some()),
    ];
    if let Some((name, _)) = set.iter().find(|(name, is)| *is && !used.contains(name)) {
        return Err(invalid(field(name), format!("does not apply to kind \"{}\"", f.kind)));
    }
    let channel = match f.channel.as_deref() {
        None | Some("agents") => Channel::Agents,
        Some("sensor") => Channel::Sensor,
        Some("actuator") => Channel::Actuator,
        Some(o) => {
            return Err(invalid(field("channel"), format!("\"{o}\": expected \"agents\", \"sensor\" or \"actuator\"")));
        }
    };
    if channel != Channel::Agents {
        if matches!(effect, Effect::Duplicate { .. } | Effect::Reorder { .. }) {
            return Err(invalid(
                field("kind"),
                format!(
                    "\"{}\" does not apply to the {} channel (delay, loss, gilbert-elliott or partition)",
                    f.kind,
                    f.channel.as_deref().unwrap_or("")
                ),
            ));
        }
        if matches!(scope, Scope::Links(_)) {
            return Err(invalid(
                field("links"),
                "sensor and actuator faults are scoped with `agents` (or the whole fleet)",
            ));
        }
    }
    Ok(Fault { channel, from_s: f.from_s, until_s, scope, effect })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(text: &str) -> Result<ChaosPlan, ConfigError> {
        ChaosPlan::from_toml(text, 8)
    }

    #[test]
    fn every_kind_parses_with_its_fields() {
        let p = plan(
            r#"
            seed = 3
            [[fault]]
            kind = "delay"
            fixed_ms = 20
            jitter_ms = 5
            jitter = "normal"
            [[fault]]
            kind = "loss"
            rate = 0.1
            agents = [4]
            from_s = 1
            until_s = 2
            [[fault]]
            kind = "gilbert-elliott"
            p = 0.1
            r = 0.3
            links = [[1, 2]]
            [[fault]]
            kind = "duplicate"
            rate = 0.5
            [[fault]]
            kind = "reorder"
            rate = 0.2
            [[fault]]
            kind = "partition"
            agents = [4]
            "#,
        )
        .unwrap();
        assert_eq!(p.seed, 3);
        assert_eq!(p.faults.len(), 6);
        assert_eq!(p.faults[0].effect, Effect::Delay { fixed_s: 0.02, jitter_s: 0.005, jitter: Jitter::Normal });
        assert_eq!(p.faults[1].scope, Scope::Agents(vec![4]));
        assert!(p.faults[1].active(1.0) && !p.faults[1].active(2.0));
        assert_eq!(p.faults[2].scope, Scope::Links(vec![(1, 2)]));
        assert_eq!(p.faults[4].effect, Effect::Reorder { rate: 0.2, gap_s: 0.005 });
        assert_eq!(p.last_clear_s(), f64::INFINITY);
        assert!(p.faults[3].scope.hits(7, 8));
        assert!(Scope::Agents(vec![4]).hits(4, 1) && Scope::Agents(vec![4]).hits(1, 4));
        assert!(!Scope::Agents(vec![4]).hits(1, 2));
    }

    #[test]
    fn bad_plans_name_the_field() {
        let field = |text: &str| plan(text).unwrap_err().field().map(str::to_owned);
        assert_eq!(field("[[fault]]\nkind = \"loss\"\nrate = 1.5"), Some("fault[0].rate".into()));
        assert_eq!(field("[[fault]]\nkind = \"loss\""), Some("fault[0].rate".into()));
        assert_eq!(field("[[fault]]\nkind = \"loss\"\nrate = 0.1\nfixed_ms = 3"), Some("fault[0].fixed_ms".into()));
        assert_eq!(field("[[fault]]\nkind = \"lost\""), Some("fault[0].kind".into()));
        assert_eq!(field("[[fault]]\nkind = \"partition\"\nagents = [9]"), Some("fault[0].agents".into()));
        assert_eq!(field("[[fault]]\nkind = \"partition\"\nlinks = [[2, 2]]"), Some("fault[0].links".into()));
        assert_eq!(field("[[fault]]\nkind = \"partition\"\nfrom_s = 3\nuntil_s = 2"), Some("fault[0].until_s".into()));
        assert_eq!(field("[[fault]]\nkind = \"delay\"\nfixed_ms = -1"), Some("fault[0].fixed_ms".into()));
        assert_eq!(field("[[fault]]\nkind = \"delay\"\nfixed_ms = nan"), Some("fault[0].fixed_ms".into()));
        assert_eq!(field("[[fault]]\nkind = \"gilbert-elliott\"\np = 0.1\nr = 0"), Some("fault[0].r".into()));
        assert_eq!(
            field("[[fault]]\nkind = \"loss\"\nrate = 0.1\nchannel = \"radio\""),
            Some("fault[0].channel".into())
        );
        assert_eq!(
            field("[[fault]]\nkind = \"duplicate\"\nrate = 0.1\nchannel = \"sensor\""),
            Some("fault[0].kind".into())
        );
        assert_eq!(
            field("[[fault]]\nkind = \"loss\"\nrate = 0.1\nchannel = \"actuator\"\nlinks = [[1, 2]]"),
            Some("fault[0].links".into())
        );
        assert!(matches!(plan("[[fault]]\nkind = \"loss\"\nrat = 0.1"), Err(ConfigError::Parse(_))));
    }

    #[test]
    fn runtime_plans_refuse_plant_faults_and_switches() {
        let e = plan("[[fault]]\nkind = \"loss\"\nrate = 0.1\nchannel = \"sensor\"").unwrap_err();
        assert_eq!(e.field(), Some("fault[0].channel"));
        let e = plan("[[switch]]\nat_s = 1.0\nedges = []").unwrap_err();
        assert_eq!(e.field(), Some("switch"));
        let file: ChaosFile = toml::from_str("[[fault]]\nkind = \"loss\"\nrate = 0.1\nchannel = \"sensor\"").unwrap();
        assert!(ChaosPlan::from_file(&file, 8, "chaos.").unwrap().has_plant_faults(), "fine in a scenario");
    }

    #[test]
    fn gilbert_elliott_mean_loss_is_the_stationary_mix() {
        let e = Effect::GilbertElliott { p: 0.1, r: 0.3, loss_good: 0.0, loss_bad: 1.0 };
        assert!((e.mean_loss().unwrap() - 0.25).abs() < 1e-12);
    }
}
