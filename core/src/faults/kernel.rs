//! Faults at the kernel layer (`layer = "kernel"` in a `[[chaos.fault]]`): what a lab host's
//! own network stack does to every packet of its link, beside the chaos proxy's faults on
//! whole messages. `fleet up --lab-hosts N` carries them out on the lab's links at their sim
//! times (nftables, `tc`, `ip link`); this module holds their validated form only.
//!
//! ```toml
//! [[chaos.fault]]
//! layer = "kernel"
//! kind = "loss"        # loss | partition | link-down | bandwidth | delay
//! hosts = [2]          # lab hosts (h0..hN); none = every agent host h1..hN
//! from_s = 2.0
//! until_s = 12.0
//! rate = 0.2           # loss: P(a packet is dropped), each way
//! # kbit = 200.0       # bandwidth: the cap (kbit/s), each way
//! # fixed_ms = 20.0    # delay: needs the kernel's netem (skipped, with the reason, without it)
//! ```
//!
//! Each kind and what the host's link does: `loss` drops each packet in and out of the host
//! with probability `rate` (`nft ... numgen random mod 10000 < rate·10⁴ drop`); `partition`
//! drops every packet in and out (the host is cut off, its processes keep running);
//! `link-down` takes the host's switch port down (no carrier); `bandwidth` caps each direction
//! to `kbit` with a token bucket (`tc ... tbf`); `delay` adds `fixed_ms` each way (netem).
//! Over Zenoh's TCP links a dropped packet is re-sent by TCP (the message arrives late, later
//! messages wait behind it); over its UDP links the message is lost.

use super::plan::FaultFile;
use crate::error::ConfigError;
use serde::{Deserialize, Serialize};

/// What a kernel fault does to the packets of a host's link.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum KernelEffect {
    /// Each packet dropped with probability `rate`, each way.
    Loss {
        /// P(drop).
        rate: f64,
    },
    /// Every packet in and out dropped.
    Partition,
    /// The host's switch port down.
    LinkDown,
    /// Each direction capped (token bucket).
    Bandwidth {
        /// The cap (kbit/s).
        kbit: f64,
    },
    /// A fixed delay each way (netem).
    Delay {
        /// The delay (ms).
        fixed_ms: f64,
    },
}

/// One validated kernel fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KernelFault {
    /// Start (sim s).
    pub from_s: f64,
    /// End (sim s, exclusive; infinity = never).
    pub until_s: f64,
    /// Lab hosts (empty: every agent host h1..hN).
    pub hosts: Vec<usize>,
    /// Effect.
    pub effect: KernelEffect,
}

impl KernelFault {
    /// True at sim time t.
    pub fn active(&self, t: f64) -> bool {
        t >= self.from_s - 1e-12 && t < self.until_s - 1e-12
    }
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { field: field.into(), reason: reason.into() }
}

/// Validates a `[[chaos.fault]]` with `layer = "kernel"` (`at` names it in errors).
pub fn validate(f: &FaultFile, at: &str) -> Result<KernelFault, ConfigError> {
    let field = |name: &str| format!("{at}.{name}");
    let until_s = super::plan::window(f, at)?;
    if !f.links.is_empty() || !f.agents.is_empty() || f.channel.is_some() {
        return Err(invalid(
            field(if !f.links.is_empty() {
                "links"
            } else if !f.agents.is_empty() {
                "agents"
            } else {
                "channel"
            }),
            "a kernel fault acts on a lab host's link (every packet of every process there): scope it with `hosts`",
        ));
    }
    if f.hosts.len() > 250 || f.hosts.iter().any(|&h| h > 250) {
        return Err(invalid(field("hosts"), "lab hosts are h0..h250"));
    }
    let (effect, used): (KernelEffect, &[&str]) = match f.kind.as_str() {
        "loss" => match f.rate {
            Some(r) if (0.0..=1.0).contains(&r) => (KernelEffect::Loss { rate: r }, &["rate"]),
            Some(r) => return Err(invalid(field("rate"), format!("{r} is not a probability in [0, 1]"))),
            None => return Err(invalid(field("rate"), "required for kind \"loss\"")),
        },
        "partition" => (KernelEffect::Partition, &[]),
        "link-down" => (KernelEffect::LinkDown, &[]),
        "bandwidth" => match f.kbit {
            Some(k) if k.is_finite() && (8.0..=10_000_000.0).contains(&k) => {
                (KernelEffect::Bandwidth { kbit: k }, &["kbit"])
            }
            Some(k) => return Err(invalid(field("kbit"), format!("{k} kbit/s: the cap must be in [8, 1e7]"))),
            None => return Err(invalid(field("kbit"), "required for kind \"bandwidth\"")),
        },
        "delay" => match f.fixed_ms {
            Some(d) if d.is_finite() && (0.0..=60_000.0).contains(&d) => {
                (KernelEffect::Delay { fixed_ms: d }, &["fixed_ms"])
            }
            Some(d) => return Err(invalid(field("fixed_ms"), format!("{d} ms must be in [0, 60000]"))),
            None => return Err(invalid(field("fixed_ms"), "required for kind \"delay\"")),
        },
        other => {
            return Err(invalid(
                field("kind"),
                format!("\"{other}\": a kernel fault is loss, partition, link-down, bandwidth or delay"),
            ));
        }
    };
    let set: [(&str, bool); 10] = [
        ("fixed_ms", f.fixed_ms.is_some()),
        ("jitter_ms", f.jitter_ms.is_some()),
        ("jitter", f.jitter.is_some()),
        ("rate", f.rate.is_some()),
        ("p", f.p.is_some()),
        ("r", f.r.is_some()),
        ("loss_good", f.loss_good.is_some()),
        ("loss_bad", f.loss_bad.is_some()),
        ("gap_ms", f.gap_ms.is_some()),
        ("kbit", f.kbit.is_some()),
    ];
    if let Some((name, _)) = set.iter().find(|(name, is)| *is && !used.contains(name)) {
        return Err(invalid(field(name), format!("does not apply to a kernel fault of kind \"{}\"", f.kind)));
    }
    let mut hosts = f.hosts.clone();
    hosts.sort_unstable();
    hosts.dedup();
    Ok(KernelFault { from_s: f.from_s, until_s, hosts, effect })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fault(text: &str) -> Result<KernelFault, ConfigError> {
        let f: FaultFile = toml::from_str(text).unwrap();
        validate(&f, "fault[0]")
    }

    #[test]
    fn each_kind_takes_its_own_fields_and_refuses_the_others() {
        let f =
            fault("layer = \"kernel\"\nkind = \"loss\"\nrate = 0.2\nhosts = [2, 1, 2]\nfrom_s = 1.0\nuntil_s = 3.0")
                .unwrap();
        assert_eq!(f.effect, KernelEffect::Loss { rate: 0.2 });
        assert_eq!(f.hosts, [1, 2]);
        assert!(f.active(1.0) && f.active(2.99) && !f.active(3.0) && !f.active(0.5));
        assert_eq!(
            fault("kind = \"bandwidth\"\nkbit = 200.0").unwrap().effect,
            KernelEffect::Bandwidth { kbit: 200.0 }
        );
        assert_eq!(fault("kind = \"link-down\"").unwrap().effect, KernelEffect::LinkDown);
        assert_eq!(fault("kind = \"partition\"").unwrap().until_s, f64::INFINITY);
        for (text, field) in [
            ("kind = \"loss\"", "rate"),
            ("kind = \"loss\"\nrate = 1.5", "rate"),
            ("kind = \"partition\"\nrate = 0.1", "rate"),
            ("kind = \"bandwidth\"\nkbit = 1.0", "kbit"),
            ("kind = \"loss\"\nrate = 0.1\nagents = [3]", "agents"),
            ("kind = \"loss\"\nrate = 0.1\nchannel = \"sensor\"", "channel"),
            ("kind = \"gilbert-elliott\"\np = 0.1\nr = 0.5", "kind"),
            ("kind = \"partition\"\nfrom_s = 3.0\nuntil_s = 2.0", "until_s"),
        ] {
            match fault(text) {
                Err(ConfigError::Invalid { field: f, .. }) => assert_eq!(f, format!("fault[0].{field}"), "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }

    #[test]
    fn a_plan_keeps_kernel_faults_apart_and_a_runtime_plan_refuses_them() {
        use crate::faults::plan::{ChaosFile, ChaosPlan};
        let text = "[[fault]]\nkind = \"loss\"\nrate = 0.1\n[[fault]]\nlayer = \"kernel\"\nkind = \"partition\"\nhosts = [1]\n";
        let file: ChaosFile = toml::from_str(text).unwrap();
        let plan = ChaosPlan::from_file(&file, 8, "chaos.").unwrap();
        assert_eq!((plan.faults.len(), plan.kernel.len()), (1, 1));
        assert!(plan.has_kernel_faults() && !plan.is_transparent());
        assert!(ChaosPlan::from_toml(text, 8).is_err(), "fleet chaos apply cannot carry them out");
        for (text, field) in [
            ("[[fault]]\nkind = \"loss\"\nrate = 0.1\nhosts = [1]\n", "chaos.fault[0].hosts"),
            ("[[fault]]\nlayer = \"tcp\"\nkind = \"loss\"\nrate = 0.1\n", "chaos.fault[0].layer"),
        ] {
            let file: ChaosFile = toml::from_str(text).unwrap();
            match ChaosPlan::from_file(&file, 8, "chaos.") {
                Err(ConfigError::Invalid { field: f, .. }) => assert_eq!(f, field, "{text}"),
                other => panic!("{text}: {other:?}"),
            }
        }
    }
}
