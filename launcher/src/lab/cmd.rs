//! `fleet lab up | down | list`.

use super::{Lab, LabSpec};
use crate::cli::{LabAction, LabArgs};
use anyhow::Result;

/// Runs `fleet lab ...`.
pub fn run(a: LabArgs) -> Result<()> {
    match a.action {
        LabAction::Up(u) => {
            let lab = super::up(&LabSpec { name: u.name, hosts: u.hosts, mtu: u.mtu, owned: false })?;
            if u.json {
                println!("{}", serde_json::to_string(&describe(&lab))?);
            } else {
                print_lab(&lab);
                println!(
                    "run a command on a host: ip netns exec {} COMMAND; a fleet on it: fleet up --lab {}; \
                     remove it: fleet lab down {}",
                    lab.ns(1.min(lab.hosts)),
                    lab.name,
                    lab.name
                );
            }
            Ok(())
        }
        LabAction::Down(d) => {
            super::check_host()?;
            let names = match (d.all, d.stale) {
                (true, _) => super::all()?,
                (_, true) => super::stale()?,
                _ => d.names,
            };
            if names.is_empty() {
                println!("no lab to remove");
            }
            for name in names {
                let r = super::down(&name)?;
                if r.namespaces.is_empty() && r.links.is_empty() && !r.record {
                    println!("lab {name}: nothing left to remove");
                } else {
                    println!(
                        "lab {name}: removed {} namespace(s){}{}",
                        r.namespaces.len(),
                        if r.links.is_empty() { String::new() } else { format!(", link(s) {}", r.links.join(", ")) },
                        if r.record { ", its record" } else { "" }
                    );
                }
            }
            Ok(())
        }
        LabAction::List(l) => {
            let labs = super::recorded();
            let known: std::collections::HashSet<&str> = labs.iter().map(|l| l.name.as_str()).collect();
            let leftovers: Vec<String> = match super::check_host() {
                Ok(()) => super::all()?.into_iter().filter(|n| !known.contains(n.as_str())).collect(),
                Err(_) => Vec::new(),
            };
            for lab in &labs {
                if l.json {
                    println!("{}", serde_json::to_string(&describe(lab))?);
                } else {
                    print_lab(lab);
                }
            }
            for name in &leftovers {
                if l.json {
                    println!("{}", serde_json::json!({ "name": name, "leftover": true }));
                } else {
                    println!("lab {name}: leftover without a record (`fleet lab down {name}` removes it)");
                }
            }
            if labs.is_empty() && leftovers.is_empty() && !l.json {
                println!("no labs");
            }
            Ok(())
        }
    }
}

fn describe(lab: &Lab) -> serde_json::Value {
    let hosts: Vec<serde_json::Value> = (0..=lab.hosts)
        .map(|k| serde_json::json!({ "host": format!("h{k}"), "namespace": lab.ns(k), "address": lab.addr(k).to_string() }))
        .collect();
    serde_json::json!({
        "name": lab.name,
        "subnet": lab.cidr(),
        "mtu": lab.mtu,
        "owner_pid": lab.owner,
        "operator": { "link": lab.operator_link(), "address": lab.operator_addr().to_string() },
        "hosts": hosts,
    })
}

fn print_lab(lab: &Lab) {
    let owner = match lab.owner {
        Some(pid) => format!(", made by process {pid} (removed when it ends)"),
        None => String::new(),
    };
    println!("lab {}: {} on {} hosts, MTU {}{owner}", lab.name, lab.cidr(), lab.hosts + 1, lab.mtu);
    for k in 0..=lab.hosts {
        println!("  h{k:<3} {:<15} {}", lab.addr(k).to_string(), lab.ns(k));
    }
    println!("  this machine {:<15} {} (the operator's port)", lab.operator_addr().to_string(), lab.operator_link());
}
