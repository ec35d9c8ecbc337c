//! Zenoh access control for a fleet, generated from its prefix and robot count: the router
//! enforces it on every face, the subject of a face is the common name of the certificate the
//! remote process proved over mutual TLS (docs/security.md, line by line).
//!
//! Default deny. Each identity may put, subscribe, declare queryables and tokens only where its
//! role needs to; an observer reads everything and commands nothing; an operator may also send
//! the command queries (award, chaos plan and clear). Two properties of Zenoh's ACL shape the
//! rules: a rule applies to a message only when the rule's key expression *includes* the
//! message's (a wildcard query is not matched by a rule on one key), and an explicit deny wins
//! over any allow.

use formation_core::messages::keys;
use serde_json::{Value, json};

/// The identities that are not agents.
const ROLES: [&str; 6] = ["router", "simulator", "chaos", "tender", "operator", "observer"];

/// The identities of a fleet (certificate common names): the router, the simulator, the chaos
/// proxy, the tender-service, one per agent process (`agent-<i>`, or `agent-host-<first>-<last>`
/// for agent hosts of `per` robots), the operator (the launcher, `fleet tender award`, `fleet
/// chaos apply`) and the read-only observer.
pub fn identities(robots: usize, per: usize) -> Vec<String> {
    let mut v: Vec<String> = ROLES.map(String::from).into();
    v.extend(agent_processes(robots, per).iter().map(|ids| process_identity(ids)));
    v
}

/// The robots of each agent process of a fleet of `robots` with `per` robots a process: `1-per`,
/// `per+1-2per`, ... (as `fleet up --agents-per-process` starts them).
pub fn agent_processes(robots: usize, per: usize) -> Vec<Vec<usize>> {
    let per = per.max(1);
    (1..=robots).step_by(per).map(|first| (first..=(first + per - 1).min(robots)).collect()).collect()
}

/// The identity of agent `i`.
pub fn agent_identity(i: usize) -> String {
    format!("agent-{i}")
}

/// The identity of the agent process of `robots`: `agent-<i>` for one robot, else the agent
/// host's `agent-host-<set>` (`agent-host-1-8`), with the set as its keys name it.
pub fn process_identity(robots: &[usize]) -> String {
    match robots {
        [i] => agent_identity(*i),
        _ => format!("agent-host-{}", formation_core::Ids(robots.to_vec()).key_chunk()),
    }
}

/// True for a well-formed identity name (what `--identity` accepts).
pub fn is_identity(name: &str) -> bool {
    if let Some(set) = name.strip_prefix("agent-host-") {
        return formation_core::ids::parse_ids(set).is_ok_and(|ids| ids.key_chunk() == set);
    }
    ROLES.contains(&name) || name.strip_prefix("agent-").and_then(|n| n.parse::<usize>().ok()).is_some_and(|n| n >= 1)
}

/// The ids of the rules every identity holds.
const COMMON: [&str; 4] = [
    "in: learn declarations",
    "in: queries to own queryables, replies to own queries",
    "out: watch and query liveliness",
    "in: liveliness replies",
];

struct Rules {
    out: Vec<Value>,
}

impl Rules {
    fn add(&mut self, id: String, permission: &str, flow: &str, messages: &[&str], key_exprs: Vec<String>) -> String {
        self.out.push(json!({
            "id": id, "permission": permission, "flows": [flow], "messages": messages, "key_exprs": key_exprs,
        }));
        id
    }
}

/// The `access_control` section of the router's Zenoh configuration, for a fleet of `robots`
/// with `per` robots in each agent process (1: a process per robot).
pub fn access_control(p: &str, robots: usize, per: usize) -> Value {
    let mut r = Rules { out: Vec::new() };
    let all = format!("{p}/**");
    let alive = keys::all_alive(p);
    // What every identity needs: declarations of matching entities (so publishers know their
    // subscribers), queries routed to its own queryables and replies to its own queries (Zenoh
    // routes either only where a declaration matches), and the liveliness of the fleet.
    let common = vec![
        r.add(
            COMMON[0].into(),
            "allow",
            "egress",
            &["declare_subscriber", "declare_queryable", "liveliness_token"],
            vec![all.clone()],
        ),
        r.add(COMMON[1].into(), "allow", "egress", &["query", "reply"], vec![all.clone()]),
        r.add(
            COMMON[2].into(),
            "allow",
            "ingress",
            &["declare_liveliness_subscriber", "liveliness_query"],
            vec![alive.clone()],
        ),
        r.add(COMMON[3].into(), "allow", "egress", &["reply"], vec![alive.clone()]),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut grant = |name: &str, own: Vec<String>, subjects: &mut Vec<Value>| {
        subjects.push(json!({ "id": name, "cert_common_names": [name] }));
        let mut rules = common.clone();
        rules.extend(own);
        policies.push(json!({ "id": name, "subjects": [name], "rules": rules }));
    };

    // Each agent process: its robots' own keys and nobody else's (an agent host's batches on
    // its own host keys; the simulator and the proxy also refuse a batch entry for a robot
    // that is not the key's).
    for set in agent_processes(robots, per) {
        let name = process_identity(&set);
        let each = |f: fn(&str, usize) -> String| set.iter().map(|&i| f(p, i)).collect::<Vec<String>>();
        let host = (set.len() > 1).then(|| formation_core::Ids(set.clone()));
        let mut puts: Vec<String> =
            set.iter().flat_map(|&i| [keys::torque(p, i), keys::shared(p, i), keys::checkpoint(p, i)]).collect();
        let mut subs: Vec<String> = set.iter().flat_map(|&i| [keys::sensor(p, i), keys::inbox(p, i)]).collect();
        subs.push(keys::tender_schedule(p));
        if let Some(h) = &host {
            puts.extend([keys::host_torque(p, h), keys::host_shared(p, h)]);
            subs.extend([keys::host_sensor(p, h), keys::host_inbox(p, h)]);
        }
        let mut reads = vec![keys::tender_state(p), keys::sim_state(p)];
        reads.extend(each(keys::checkpoint));
        let own = vec![
            r.add(format!("{name} puts"), "allow", "ingress", &["put"], puts),
            r.add(format!("{name} subscribes"), "allow", "ingress", &["declare_subscriber"], subs.clone()),
            r.add(format!("{name} receives"), "allow", "egress", &["put"], subs),
            r.add(
                format!("{name} serves its state"),
                "allow",
                "ingress",
                &["declare_queryable", "reply"],
                each(keys::agent_state),
            ),
            r.add(
                format!("{name} reads the schedule, the run's progress and its checkpoint"),
                "allow",
                "ingress",
                &["query"],
                reads,
            ),
            r.add(
                format!("{name} is alive"),
                "allow",
                "ingress",
                &["liveliness_token"],
                set.iter().map(|&i| keys::alive(p, keys::role::AGENT, i)).collect(),
            ),
        ];
        grant(&name, own, &mut subjects);
    }

    let sim_takes = vec![
        keys::all_torques(p),
        keys::all_host_torques(p),
        keys::all_checkpoints(p),
        keys::all_shared(p),
        keys::all_host_shared(p),
    ];
    let own = vec![
        r.add(
            "simulator puts".into(),
            "allow",
            "ingress",
            &["put"],
            vec![format!("{p}/agent/*/sensor"), format!("{p}/host/*/sensor"), keys::sim_progress(p)],
        ),
        r.add("simulator subscribes".into(), "allow", "ingress", &["declare_subscriber"], sim_takes.clone()),
        // The shared data: the agents' messages of the tick before a planned crash must be out.
        r.add("simulator receives".into(), "allow", "egress", &["put"], sim_takes),
        r.add(
            "simulator serves".into(),
            "allow",
            "ingress",
            &["declare_queryable", "reply"],
            vec![keys::sim_state(p), keys::all_checkpoints(p)],
        ),
        r.add(
            "simulator reads".into(),
            "allow",
            "ingress",
            &["query"],
            // The nemesis: the scenario's planned process faults ([[chaos.process]]).
            vec![keys::chaos_state(p), keys::all_agent_states(p), keys::nemesis(p)],
        ),
        r.add(
            "simulator is alive".into(),
            "allow",
            "ingress",
            &["liveliness_token"],
            vec![keys::alive(p, keys::role::SIMULATOR, 0)],
        ),
    ];
    grant("simulator", own, &mut subjects);

    let shared = vec![keys::all_shared(p), keys::all_host_shared(p)];
    let own = vec![
        r.add("chaos subscribes".into(), "allow", "ingress", &["declare_subscriber"], shared.clone()),
        r.add("chaos receives".into(), "allow", "egress", &["put"], shared),
        r.add(
            "chaos puts".into(),
            "allow",
            "ingress",
            &["put"],
            vec![format!("{p}/agent/*/inbox"), format!("{p}/host/*/inbox")],
        ),
        r.add(
            "chaos serves".into(),
            "allow",
            "ingress",
            &["declare_queryable", "reply"],
            vec![keys::chaos_state(p), keys::chaos_plan(p), keys::chaos_clear(p), format!("{p}/chaos/topology/*")],
        ),
        r.add(
            "chaos is alive".into(),
            "allow",
            "ingress",
            &["liveliness_token"],
            vec![keys::alive(p, keys::role::CHAOS, 0)],
        ),
    ];
    grant("chaos", own, &mut subjects);

    let progress = keys::sim_progress(p);
    let own = vec![
        r.add("tender subscribes".into(), "allow", "ingress", &["declare_subscriber"], vec![progress.clone()]),
        r.add("tender receives".into(), "allow", "egress", &["put"], vec![progress]),
        r.add("tender puts".into(), "allow", "ingress", &["put"], vec![keys::tender_schedule(p)]),
        r.add(
            "tender serves".into(),
            "allow",
            "ingress",
            &["declare_queryable", "reply"],
            vec![keys::tender_state(p), keys::tender_award(p)],
        ),
        r.add(
            "tender is alive".into(),
            "allow",
            "ingress",
            &["liveliness_token"],
            vec![keys::alive(p, keys::role::TENDER, 0)],
        ),
    ];
    grant("tender", own, &mut subjects);

    // Reading: subscribe to and query anything under the prefix, and the routers' admin space.
    let read = vec![
        r.add("read: subscribe".into(), "allow", "ingress", &["declare_subscriber"], vec![all.clone()]),
        r.add("read: receive".into(), "allow", "egress", &["put"], vec![all.clone()]),
        r.add("read: query".into(), "allow", "ingress", &["query"], vec![all.clone(), "@/**".into()]),
        r.add("read: admin space replies".into(), "allow", "egress", &["reply"], vec!["@/**".into()]),
    ];
    let mut operator = read.clone();
    operator.push(r.add(
        "operator serves the launcher's nemesis".into(),
        "allow",
        "ingress",
        &["declare_queryable", "reply"],
        vec![keys::nemesis(p)],
    ));
    operator.push(r.add(
        "operator claims the prefix (fleet up --connect)".into(),
        "allow",
        "ingress",
        &["liveliness_token"],
        vec![keys::launcher_claims(p)],
    ));
    grant("operator", operator, &mut subjects);
    let mut observer = read;
    observer.push(r.add(
        "observer: no commands".into(),
        "deny",
        "ingress",
        &["query"],
        vec![keys::tender_award(p), keys::chaos_plan(p), keys::chaos_clear(p), keys::nemesis(p)],
    ));
    grant("observer", observer, &mut subjects);

    // The other router of `fleet up --routers 2`: it forwards only what its own access control
    // (this one) let its clients do, so the link carries everything, both ways.
    let every = [
        "put",
        "delete",
        "declare_subscriber",
        "query",
        "declare_queryable",
        "reply",
        "liveliness_token",
        "declare_liveliness_subscriber",
        "liveliness_query",
    ];
    let link = vec![
        r.add("router link: in".into(), "allow", "ingress", &every, vec![all.clone(), "@/**".into()]),
        r.add("router link: out".into(), "allow", "egress", &every, vec![all.clone(), "@/**".into()]),
    ];
    grant("router", link, &mut subjects);

    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": r.out,
        "subjects": subjects,
        "policies": policies,
    })
}

/// The access control as the Markdown table of docs/security.md (`fleet acl --table`): one row
/// per identity with what it may send (ingress), what the router sends it (egress) and what is
/// explicitly denied, written with the prefix `P` and agent `i`, from the same rules the router
/// enforces, so the documentation cannot disagree with them (a test compares the two).
pub fn table() -> String {
    let acl = access_control("P", 1, 1);
    let rules = acl["rules"].as_array().map(Vec::as_slice).unwrap_or_default();
    let by_id = |id: &str| rules.iter().find(|r| r["id"] == id);
    let everyone: Vec<&str> = COMMON.to_vec();
    // Each (permission, flow) as "message, message: key, key; ...", the keys in rule order.
    let cell = |ids: &[&str], permission: &str, flow: &str| -> String {
        let parts: Vec<String> = ids
            .iter()
            .filter_map(|id| by_id(id))
            .filter(|r| r["permission"] == permission && r["flows"][0] == flow)
            .map(|r| {
                let list = |v: &Value| -> Vec<String> {
                    v.as_array()
                        .map_or_else(Vec::new, |a| a.iter().filter_map(Value::as_str).map(String::from).collect())
                };
                let keys: Vec<String> = list(&r["key_exprs"]).iter().map(|k| format!("`{k}`")).collect();
                format!("{} {}", list(&r["messages"]).join(", "), keys.join(", "))
            })
            .collect();
        if parts.is_empty() { "—".into() } else { parts.join("; ") }
    };
    let mut out = String::from(
        "| identity | ingress (what it may send) | egress (what the router sends it) | denied |\n|---|---|---|---|\n",
    );
    let mut row = |name: &str, ids: &[&str]| {
        let shown = if name == "agent-1" { "agent-i" } else { name };
        let line = format!(
            "| `{shown}` | {} | {} | {} |\n",
            cell(ids, "allow", "ingress"),
            cell(ids, "allow", "egress"),
            cell(ids, "deny", "ingress")
        );
        out.push_str(&line.replace("P/agent/1/", "P/agent/i/").replace("P/alive/agent/1`", "P/alive/agent/i`"));
    };
    row("everyone", &everyone);
    for p in acl["policies"].as_array().map(Vec::as_slice).unwrap_or_default() {
        let name = p["id"].as_str().unwrap_or_default();
        let own: Vec<&str> = p["rules"]
            .as_array()
            .map(Vec::as_slice)
            .unwrap_or_default()
            .iter()
            .filter_map(Value::as_str)
            .filter(|id| !everyone.contains(id))
            .collect();
        row(name, &own);
    }
    out
}

#[cfg(test)]
mod tests;
