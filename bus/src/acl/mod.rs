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
mod tests {
    use super::*;

    fn policy<'a>(acl: &'a Value, name: &str) -> Vec<&'a Value> {
        let ids: Vec<&str> = acl["policies"].as_array().unwrap().iter().find(|p| p["id"] == name).unwrap()["rules"]
            .as_array()
            .unwrap()
            .iter()
            .map(|r| r.as_str().unwrap())
            .collect();
        acl["rules"].as_array().unwrap().iter().filter(|r| ids.contains(&r["id"].as_str().unwrap())).collect()
    }

    fn puts(rules: &[&Value]) -> Vec<String> {
        rules
            .iter()
            .filter(|r| r["permission"] == "allow" && r["flows"][0] == "ingress" && r["messages"][0] == "put")
            .flat_map(|r| r["key_exprs"].as_array().unwrap().iter().map(|k| k.as_str().unwrap().to_string()))
            .collect()
    }

    #[test]
    fn each_agent_puts_only_its_own_torque_and_shared_data() {
        let acl = access_control("p1", 8, 1);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(puts(&policy(&acl, "agent-5")), ["p1/agent/5/torque", "p1/agent/5/shared", "p1/agent/5/checkpoint"]);
        assert_eq!(puts(&policy(&acl, "simulator")), ["p1/agent/*/sensor", "p1/host/*/sensor", "p1/sim/progress"]);
        assert!(puts(&policy(&acl, "observer")).is_empty(), "the observer puts nothing");
        assert!(puts(&policy(&acl, "operator")).is_empty());
    }

    #[test]
    fn only_the_operator_may_command_and_ids_are_unique() {
        let acl = access_control("fleet", 3, 1);
        let denies: Vec<&Value> = policy(&acl, "observer").into_iter().filter(|r| r["permission"] == "deny").collect();
        assert_eq!(denies.len(), 1);
        assert_eq!(
            denies[0]["key_exprs"],
            json!(["fleet/tender/award", "fleet/chaos/plan", "fleet/chaos/clear", "fleet/launcher/nemesis"])
        );
        assert!(policy(&acl, "operator").iter().all(|r| r["permission"] == "allow"));
        let mut ids: Vec<&str> = acl["rules"].as_array().unwrap().iter().map(|r| r["id"].as_str().unwrap()).collect();
        let n = ids.len();
        ids.sort();
        ids.dedup();
        assert_eq!(ids.len(), n, "rule ids are unique");
        assert_eq!(
            acl["subjects"].as_array().unwrap().len(),
            3 + 6,
            "3 agents, simulator, chaos, tender, operator, observer, the other router"
        );
        // Only a router may do everything (the link between the two of `--routers 2`).
        for name in ["agent-1", "simulator", "chaos", "tender", "operator", "observer"] {
            assert!(
                !policy(&acl, name).iter().any(|r| r["key_exprs"].as_array().unwrap().contains(&json!("fleet/**"))
                    && r["flows"][0] == "ingress"
                    && r["messages"].as_array().unwrap().contains(&json!("put"))),
                "{name} may put anywhere"
            );
        }
        let link = policy(&acl, "router");
        assert!(link.iter().any(|r| r["flows"][0] == "ingress" && r["messages"].as_array().unwrap().len() == 9));
    }

    /// Zenoh's decision for one message, as its ACL interceptor takes it: allowed when an
    /// allow rule of the identity's policy for that flow and message has a key expression that
    /// includes the message's key, and no such deny rule does.
    fn allowed(acl: &Value, identity: &str, flow: &str, message: &str, key: &str) -> bool {
        use zenoh::key_expr::keyexpr;
        let key = keyexpr::new(key).unwrap();
        let hits = |permission: &str| {
            policy(acl, identity).iter().any(|r| {
                r["permission"] == permission
                    && r["flows"][0] == flow
                    && r["messages"].as_array().unwrap().contains(&json!(message))
                    && r["key_exprs"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .any(|k| keyexpr::new(k.as_str().unwrap()).unwrap().includes(key))
            })
        };
        hits("allow") && !hits("deny")
    }

    /// One case per row of the docs table (issue 31, bug 5: agent-5 got a reply from
    /// `P/sim/state`, which the hand-written table did not grant; the table is now generated,
    /// `table()`, and these cases pin each row to what Zenoh will decide).
    #[test]
    fn each_row_of_the_table_allows_what_it_says_and_no_more() {
        let acl = access_control("P", 8, 1);
        let cases: &[(&str, &str, &str, &str, bool)] = &[
            // everyone
            ("agent-5", "ingress", "liveliness_query", "P/alive/**", true),
            ("observer", "egress", "declare_subscriber", "P/agent/3/sensor", true),
            ("agent-5", "ingress", "liveliness_query", "P/agent/**", false),
            // agent-i
            ("agent-5", "ingress", "put", "P/agent/5/torque", true),
            ("agent-5", "ingress", "put", "P/agent/5/checkpoint", true),
            ("agent-5", "ingress", "put", "P/agent/3/torque", false),
            ("agent-5", "ingress", "put", "P/agent/3/sensor", false),
            ("agent-5", "ingress", "put", "P/agent/5/sensor", false),
            ("agent-5", "ingress", "query", "P/sim/state", true),
            ("agent-5", "ingress", "query", "P/tender/state", true),
            ("agent-5", "ingress", "query", "P/tender/award", false),
            ("agent-5", "ingress", "query", "P/agent/3/state", false),
            ("agent-5", "ingress", "query", "P/agent/3/checkpoint", false),
            ("agent-5", "egress", "put", "P/agent/5/sensor", true),
            ("agent-5", "egress", "put", "P/agent/3/sensor", false),
            ("agent-5", "ingress", "liveliness_token", "P/alive/agent/5", true),
            ("agent-5", "ingress", "liveliness_token", "P/alive/agent/3", false),
            // simulator
            ("simulator", "ingress", "put", "P/agent/3/sensor", true),
            ("simulator", "ingress", "put", "P/sim/progress", true),
            ("simulator", "ingress", "put", "P/agent/3/torque", false),
            ("simulator", "egress", "put", "P/agent/3/torque", true),
            ("simulator", "ingress", "query", "P/agent/3/state", true),
            ("simulator", "ingress", "query", "P/tender/award", false),
            // chaos
            ("chaos", "ingress", "put", "P/agent/3/inbox", true),
            ("chaos", "ingress", "put", "P/agent/3/shared", false),
            ("chaos", "egress", "put", "P/agent/3/shared", true),
            ("chaos", "ingress", "declare_queryable", "P/chaos/topology/4", true),
            // tender
            ("tender", "ingress", "put", "P/tender/schedule", true),
            ("tender", "ingress", "put", "P/sim/progress", false),
            ("tender", "egress", "put", "P/sim/progress", true),
            ("tender", "ingress", "declare_queryable", "P/tender/award", true),
            // operator
            ("operator", "ingress", "query", "P/tender/award", true),
            ("operator", "ingress", "query", "@/router/**", true),
            ("operator", "ingress", "put", "P/agent/3/torque", false),
            ("operator", "ingress", "liveliness_token", "P/alive/launcher/1766400000000-ab12", true),
            ("operator", "ingress", "liveliness_token", "P/alive/agent/3", false),
            ("observer", "ingress", "liveliness_token", "P/alive/launcher/1766400000000-ab12", false),
            // observer
            ("observer", "ingress", "query", "P/agent/3/state", true),
            ("observer", "ingress", "query", "P/tender/award", false),
            ("observer", "ingress", "query", "P/chaos/plan", false),
            ("observer", "ingress", "query", "P/launcher/nemesis", false),
            ("observer", "ingress", "put", "P/agent/3/torque", false),
            // router
            ("router", "ingress", "put", "P/agent/3/torque", true),
            ("router", "egress", "query", "@/router/**", true),
        ];
        for &(who, flow, message, key, want) in cases {
            assert_eq!(allowed(&acl, who, flow, message, key), want, "{who} {flow} {message} {key}");
        }
        // Every identity of the table has its cases.
        for name in ["agent-5", "simulator", "chaos", "tender", "operator", "observer", "router"] {
            assert!(cases.iter().any(|c| c.0 == name), "{name}");
        }
    }

    #[test]
    fn the_table_names_every_identity_and_the_agents_own_keys() {
        let t = table();
        for name in ["everyone", "agent-i", "simulator", "chaos", "tender", "operator", "observer", "router"] {
            assert!(t.contains(&format!("| `{name}` |")), "{name}: {t}");
        }
        assert!(t.contains("`P/agent/i/torque`") && t.contains("`P/sim/state`"), "{t}");
        assert!(!t.contains("agent/1/"), "agent 1's keys are shown as agent i's: {t}");
    }

    /// Issue 31, bug 5: the access-control table of the docs was written by hand and did not grant
    /// what the rules grant (agents query `P/sim/state`). It is `fleet acl --table` now.
    #[test]
    fn the_docs_show_the_generated_table() {
        let readme = include_str!("../../docs/security.md");
        assert!(
            readme.contains(&table()),
            "docs/security.md must hold the table `fleet acl --table` prints; regenerate it:\n{}",
            table()
        );
    }

    #[test]
    fn identity_names() {
        assert!(is_identity("agent-12") && is_identity("observer"));
        assert!(!is_identity("agent-0") && !is_identity("agent-x") && !is_identity("root"));
        assert!(is_identity("agent-host-1-8") && is_identity("agent-host-17"));
        assert!(!is_identity("agent-host-8-1") && !is_identity("agent-host-1-2-3") && !is_identity("agent-host-"));
        assert_eq!(identities(2, 1).len(), 8);
        assert_eq!(
            identities(17, 8)[6..],
            ["agent-host-1-8", "agent-host-9-16", "agent-17"].map(String::from),
            "hosts of 8, the last one of a single robot is that agent's"
        );
    }

    /// Issue 32, item 2: an agent host's certificate (`agent-host-1-8`) allows exactly its
    /// robots' keys and its own host batches: a thief of one host's certificate cannot put
    /// another host's robots' torques or shared data, on their keys or in a batch.
    #[test]
    fn an_agent_host_may_act_for_its_own_robots_only() {
        let acl = access_control("P", 16, 8);
        let names: Vec<&str> = acl["subjects"].as_array().unwrap().iter().map(|s| s["id"].as_str().unwrap()).collect();
        assert!(names.contains(&"agent-host-1-8") && names.contains(&"agent-host-9-16"), "{names:?}");
        assert!(!names.contains(&"agent-1"), "no per-robot identities in a fleet of hosts: {names:?}");
        let h = "agent-host-1-8";
        let cases: &[(&str, &str, &str, bool)] = &[
            ("ingress", "put", "P/host/1-8/torque", true),
            ("ingress", "put", "P/host/1-8/shared", true),
            ("ingress", "put", "P/agent/3/torque", true),
            ("ingress", "put", "P/agent/8/checkpoint", true),
            ("ingress", "put", "P/host/9-16/torque", false),
            ("ingress", "put", "P/host/9-16/shared", false),
            ("ingress", "put", "P/agent/9/torque", false),
            ("ingress", "put", "P/agent/12/shared", false),
            ("ingress", "put", "P/host/1-8/sensor", false),
            ("ingress", "put", "P/host/1-8/inbox", false),
            ("egress", "put", "P/host/1-8/sensor", true),
            ("egress", "put", "P/host/1-8/inbox", true),
            ("egress", "put", "P/host/9-16/sensor", false),
            ("egress", "put", "P/agent/9/sensor", false),
            ("ingress", "liveliness_token", "P/alive/agent/5", true),
            ("ingress", "liveliness_token", "P/alive/agent/9", false),
            ("ingress", "declare_queryable", "P/agent/2/state", true),
            ("ingress", "declare_queryable", "P/agent/10/state", false),
            ("ingress", "query", "P/agent/9/checkpoint", false),
        ];
        for &(flow, message, key, want) in cases {
            assert_eq!(allowed(&acl, h, flow, message, key), want, "{h} {flow} {message} {key}");
        }
        // The simulator and the proxy handle every host's batches.
        assert!(allowed(&acl, "simulator", "ingress", "put", "P/host/9-16/sensor"));
        assert!(allowed(&acl, "simulator", "egress", "put", "P/host/9-16/torque"));
        assert!(allowed(&acl, "chaos", "egress", "put", "P/host/9-16/shared"));
        assert!(allowed(&acl, "chaos", "ingress", "put", "P/host/9-16/inbox"));
        assert!(!allowed(&acl, "chaos", "ingress", "put", "P/host/9-16/torque"));
    }
}
