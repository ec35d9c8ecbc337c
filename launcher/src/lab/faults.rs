//! Kernel faults (`layer = "kernel"`, `formation_core::faults::kernel`) carried out on a lab's
//! links at their sim times: nftables drop rules in the host's namespace (loss, partition),
//! a token bucket each way (`tc ... tbf` on the host's `eth0` and on its switch port), the
//! switch port down (link-down), netem each way (delay, where the kernel has it). Cleared when
//! their window ends, on every exit path (`Drop`), and with the lab in any case.

use super::Lab;
use anyhow::{Context, Result, bail};
use formation_core::faults::{KernelEffect, KernelFault};
use std::io::Write;
use std::process::{Command, Stdio};

/// One fault of the plan on one host, as carried out.
#[derive(Debug, Clone, serde::Serialize)]
struct Applied {
    /// Index of the fault in the plan's kernel faults.
    fault: usize,
    /// The lab host.
    host: usize,
    kind: &'static str,
    /// Sim time it was applied at (s), if it was.
    applied_at_s: Option<f64>,
    /// Sim time it was cleared at (s), if it was (at the end of the run otherwise).
    cleared_at_s: Option<f64>,
    /// Packets the kernel dropped for it (nftables counters, or the token bucket's drops).
    dropped_packets: u64,
    /// Why it was not applied, if it was not.
    skipped: Option<String>,
    /// TCP segments every host of the lab re-sent while the fault was on (the sum of their
    /// `RetransSegs`: a segment dropped on the way into a host is re-sent by its peer, one
    /// dropped on the way out is sent again by its own stack without counting as a re-send).
    /// Faults on at the same time count the same re-sends.
    tcp_retransmits: u64,
    /// Cleared (at its end, or at the end of the run).
    #[serde(skip)]
    cleared: bool,
    /// The host's `RetransSegs` when the fault was applied.
    #[serde(skip)]
    retrans_at_apply: Option<u64>,
}

/// The kernel faults of a run on its lab.
pub struct KernelChaos {
    lab: Lab,
    faults: Vec<KernelFault>,
    applied: Vec<Applied>,
    netem: bool,
}

fn kind(e: &KernelEffect) -> &'static str {
    match e {
        KernelEffect::Loss { .. } => "loss",
        KernelEffect::Partition => "partition",
        KernelEffect::LinkDown => "link-down",
        KernelEffect::Bandwidth { .. } => "bandwidth",
        KernelEffect::Delay { .. } => "delay",
    }
}

/// Runs `program args` (with `stdin` fed), the error naming the command and what it printed.
fn run(program: &str, args: &[&str], stdin: Option<&str>) -> Result<String> {
    let mut cmd = Command::new(program);
    cmd.args(args).stdout(Stdio::piped()).stderr(Stdio::piped()).stdin(Stdio::piped());
    let mut child = cmd.spawn().with_context(|| format!("running {program} {}", args.join(" ")))?;
    if let Some(text) = stdin
        && let Some(mut i) = child.stdin.take()
    {
        i.write_all(text.as_bytes())?;
    }
    drop(child.stdin.take());
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!("{program} {} failed: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `ip netns exec NS program args`.
fn in_ns(ns: &str, program: &str, args: &[&str], stdin: Option<&str>) -> Result<String> {
    let mut a = vec!["netns", "exec", ns, program];
    a.extend_from_slice(args);
    run("ip", &a, stdin)
}

impl KernelChaos {
    /// Checks the faults against the lab (hosts that exist, one queue discipline at a time per
    /// host) and the tools they need (nftables, tc); probes for netem.
    pub fn new(lab: &Lab, faults: &[KernelFault]) -> Result<Self> {
        let hosts = |f: &KernelFault| -> Vec<usize> {
            if f.hosts.is_empty() { (1..=lab.hosts).collect() } else { f.hosts.clone() }
        };
        for (k, f) in faults.iter().enumerate() {
            if let Some(h) = f.hosts.iter().find(|&&h| h > lab.hosts) {
                bail!("chaos.fault (kernel #{k}): host {h} is not in the lab (hosts h0..h{})", lab.hosts);
            }
        }
        let qdisc = |f: &KernelFault| matches!(f.effect, KernelEffect::Bandwidth { .. } | KernelEffect::Delay { .. });
        for (a, fa) in faults.iter().enumerate().filter(|(_, f)| qdisc(f)) {
            for (b, fb) in faults.iter().enumerate().skip(a + 1).filter(|(_, f)| qdisc(f)) {
                let overlap = fa.from_s < fb.until_s && fb.from_s < fa.until_s;
                if overlap && hosts(fa).iter().any(|h| hosts(fb).contains(h)) {
                    bail!(
                        "chaos.fault (kernel #{a} and #{b}): a bandwidth cap and a delay (or two of them) on one host at \
                         once: a link has one queue discipline; make their windows apart"
                    );
                }
            }
        }
        let nft = faults.iter().any(|f| matches!(f.effect, KernelEffect::Loss { .. } | KernelEffect::Partition));
        if nft && run("nft", &["--version"], None).is_err() {
            bail!("kernel loss and partition faults need nftables (Debian: apt-get install nftables)");
        }
        let tc = faults.iter().any(qdisc);
        if tc && run("tc", &["-V"], None).is_err() {
            bail!("kernel bandwidth and delay faults need iproute2's tc");
        }
        // netem is a module many kernels lack (these machines' among them): try it on h0's
        // loopback, where nothing of the fleet's traffic flows.
        let netem = faults.iter().any(|f| matches!(f.effect, KernelEffect::Delay { .. }))
            && in_ns(&lab.ns(0), "tc", &["qdisc", "add", "dev", "lo", "root", "netem", "delay", "1ms"], None)
                .map(|_| in_ns(&lab.ns(0), "tc", &["qdisc", "del", "dev", "lo", "root"], None))
                .is_ok();
        let mut applied = Vec::new();
        for (k, f) in faults.iter().enumerate() {
            for h in hosts(f) {
                let skipped = match f.effect {
                    KernelEffect::Delay { .. } if !netem => Some(
                        "the kernel has no netem (sch_netem; `tc qdisc add ... netem` failed), so a kernel delay \
                         cannot be made here: skipped"
                            .to_string(),
                    ),
                    _ => None,
                };
                if let Some(why) = &skipped {
                    tracing::warn!(fault = k, host = h, "kernel fault: {why}");
                }
                applied.push(Applied {
                    fault: k,
                    host: h,
                    kind: kind(&f.effect),
                    applied_at_s: None,
                    cleared_at_s: None,
                    dropped_packets: 0,
                    skipped,
                    tcp_retransmits: 0,
                    cleared: false,
                    retrans_at_apply: None,
                });
            }
        }
        Ok(Self { lab: lab.clone(), faults: faults.to_vec(), applied, netem })
    }

    /// Applies the faults whose window has begun at sim time `t` and clears those whose
    /// window has ended (each at most once).
    pub fn at(&mut self, t: f64) {
        for i in 0..self.applied.len() {
            let a = &self.applied[i];
            if a.skipped.is_some() {
                continue;
            }
            let f = &self.faults[a.fault];
            if a.applied_at_s.is_none() && f.active(t) {
                match self.apply(i) {
                    Ok(()) => {
                        tracing::warn!(
                            fault = a.fault,
                            host = a.host,
                            kind = a.kind,
                            sim_time_s = t,
                            "kernel fault applied"
                        );
                        self.applied[i].applied_at_s = Some(t);
                        self.applied[i].retrans_at_apply = self.lab_retransmits();
                    }
                    Err(e) => {
                        tracing::error!(fault = a.fault, host = a.host, "kernel fault not applied: {e:#}");
                        self.applied[i].skipped = Some(format!("{e:#}"));
                    }
                }
            } else if a.applied_at_s.is_some() && !a.cleared && t >= f.until_s - 1e-12 {
                self.clear(i, Some(t));
            }
        }
    }

    /// The TCP segments every host of the lab has re-sent.
    fn lab_retransmits(&self) -> Option<u64> {
        (0..=self.lab.hosts).map(|k| tcp_retransmits(&self.lab.ns(k))).sum()
    }

    fn table(i: usize) -> String {
        format!("fleetchaos{i}")
    }

    fn apply(&self, i: usize) -> Result<()> {
        let a = &self.applied[i];
        let (ns, port, sw) = (self.lab.ns(a.host), format!("h{}", a.host), self.lab.switch_ns());
        match self.faults[a.fault].effect {
            KernelEffect::Loss { rate } => self.drop_rules(&ns, i, Some(rate)),
            KernelEffect::Partition => self.drop_rules(&ns, i, None),
            KernelEffect::LinkDown => run("ip", &["-n", &sw, "link", "set", &port, "down"], None).map(|_| ()),
            KernelEffect::Bandwidth { kbit } => {
                let rate = format!("{kbit}kbit");
                // A bucket of at least one full frame and 10 ms at the rate.
                let burst = format!("{}", ((kbit * 1000.0 / 8.0 / 100.0) as u64).max(2 * u64::from(self.lab.mtu)));
                let tbf = ["root", "tbf", "rate", &rate, "burst", &burst, "latency", "100ms"];
                in_ns(&ns, "tc", &[&["qdisc", "replace", "dev", "eth0"][..], &tbf].concat(), None)?;
                in_ns(&sw, "tc", &[&["qdisc", "replace", "dev", &port][..], &tbf].concat(), None).map(|_| ())
            }
            KernelEffect::Delay { fixed_ms } => {
                debug_assert!(self.netem);
                let d = format!("{fixed_ms}ms");
                in_ns(&ns, "tc", &["qdisc", "replace", "dev", "eth0", "root", "netem", "delay", &d], None)?;
                in_ns(&sw, "tc", &["qdisc", "replace", "dev", &port, "root", "netem", "delay", &d], None).map(|_| ())
            }
        }
    }

    fn drop_rules(&self, ns: &str, i: usize, rate: Option<f64>) -> Result<()> {
        let when = match rate {
            Some(r) => format!("numgen random mod 10000 < {}", (r * 10000.0).round() as u64),
            None => String::new(),
        };
        let t = Self::table(i);
        let rules = format!(
            "table inet {t} {{\n  chain input {{ type filter hook input priority -10; policy accept; iifname \"eth0\" {when} counter drop; }}\n  chain output {{ type filter hook output priority -10; policy accept; oifname \"eth0\" {when} counter drop; }}\n}}\n"
        );
        in_ns(ns, "nft", &["-f", "-"], Some(&rules)).map(|_| ())
    }

    /// Clears applied fault `i` (reading its drop count first).
    fn clear(&mut self, i: usize, t: Option<f64>) {
        let a = self.applied[i].clone();
        let (ns, port, sw) = (self.lab.ns(a.host), format!("h{}", a.host), self.lab.switch_ns());
        let (dropped, result) = match self.faults[a.fault].effect {
            KernelEffect::Loss { .. } | KernelEffect::Partition => {
                let t = Self::table(i);
                let counted = in_ns(&ns, "nft", &["-j", "list", "table", "inet", &t], None).map(|j| nft_packets(&j));
                (counted.unwrap_or(0), in_ns(&ns, "nft", &["delete", "table", "inet", &t], None).map(|_| ()))
            }
            KernelEffect::LinkDown => (0, run("ip", &["-n", &sw, "link", "set", &port, "up"], None).map(|_| ())),
            KernelEffect::Bandwidth { .. } | KernelEffect::Delay { .. } => {
                let drops = tc_drops(&ns, "eth0") + tc_drops(&sw, &port);
                let r = in_ns(&ns, "tc", &["qdisc", "del", "dev", "eth0", "root"], None)
                    .and_then(|_| in_ns(&sw, "tc", &["qdisc", "del", "dev", &port, "root"], None))
                    .map(|_| ());
                (drops, r)
            }
        };
        if let Err(e) = result {
            tracing::error!(fault = a.fault, host = a.host, "clearing a kernel fault: {e:#}");
        }
        tracing::warn!(fault = a.fault, host = a.host, kind = a.kind, dropped_packets = dropped, sim_time_s = ?t, "kernel fault cleared");
        self.applied[i].cleared_at_s = t;
        self.applied[i].dropped_packets = dropped;
        if let (Some(before), Some(now)) = (a.retrans_at_apply, self.lab_retransmits()) {
            self.applied[i].tcp_retransmits = now.saturating_sub(before);
        }
        self.applied[i].cleared = true;
    }

    /// Clears every fault still applied and says what each did (metrics.json
    /// `fleet.kernel_faults`).
    pub fn finish(&mut self) -> serde_json::Value {
        for i in 0..self.applied.len() {
            if self.applied[i].applied_at_s.is_some() && !self.applied[i].cleared {
                self.clear(i, None);
            }
        }
        serde_json::json!({
            "lab": self.lab.name,
            "netem": self.netem,
            "faults": self.faults,
            "applied": self.applied,
        })
    }
}

impl Drop for KernelChaos {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

/// The packets counted by every `counter` of an `nft -j list table` output.
fn nft_packets(json: &str) -> u64 {
    fn walk(v: &serde_json::Value, sum: &mut u64) {
        match v {
            serde_json::Value::Object(m) => {
                if let Some(c) = m.get("counter").and_then(|c| c.get("packets")).and_then(|p| p.as_u64()) {
                    *sum += c;
                }
                m.values().for_each(|x| walk(x, sum));
            }
            serde_json::Value::Array(a) => a.iter().for_each(|x| walk(x, sum)),
            _ => {}
        }
    }
    let mut sum = 0;
    if let Ok(v) = serde_json::from_str::<serde_json::Value>(json) {
        walk(&v, &mut sum);
    }
    sum
}

/// The TCP segments namespace `ns` has re-sent (`RetransSegs` of its /proc/net/snmp).
fn tcp_retransmits(ns: &str) -> Option<u64> {
    snmp_retrans(&in_ns(ns, "cat", &["/proc/net/snmp"], None).ok()?)
}

fn snmp_retrans(snmp: &str) -> Option<u64> {
    let mut tcp = snmp.lines().filter(|l| l.starts_with("Tcp:"));
    let (names, values) = (tcp.next()?, tcp.next()?);
    let at = names.split_whitespace().position(|n| n == "RetransSegs")?;
    values.split_whitespace().nth(at)?.parse().ok()
}

/// Packets the root queue discipline of `dev` in `ns` dropped.
fn tc_drops(ns: &str, dev: &str) -> u64 {
    let Ok(j) = in_ns(ns, "tc", &["-s", "-j", "qdisc", "show", "dev", dev], None) else { return 0 };
    serde_json::from_str::<serde_json::Value>(&j)
        .ok()
        .and_then(|v| v.as_array().cloned())
        .map_or(0, |a| a.iter().filter(|q| q["root"] == true).filter_map(|q| q["drops"].as_u64()).sum())
}

#[cfg(test)]
mod tests {
    #[test]
    fn drop_counts_are_read_from_every_counter() {
        let j = r#"{"nftables":[{"metainfo":{}},{"rule":{"expr":[{"match":{}},{"counter":{"packets":7,"bytes":700}},{"drop":null}]}},{"rule":{"expr":[{"counter":{"packets":5,"bytes":1}}]}}]}"#;
        assert_eq!(super::nft_packets(j), 12);
        assert_eq!(super::nft_packets("not json"), 0);
    }

    #[test]
    fn re_sent_segments_are_read_from_the_tcp_lines() {
        let snmp =
            "Ip: Forwarding DefaultTTL\nIp: 2 64\nTcp: RtoAlgorithm RtoMin RetransSegs InErrs\nTcp: 1 200 42 0\n";
        assert_eq!(super::snmp_retrans(snmp), Some(42));
        assert_eq!(super::snmp_retrans("Ip: a\nIp: 1\n"), None);
    }
}
