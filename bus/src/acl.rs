//! Zenoh access control for a fleet, generated from its prefix and robot count: the router
//! enforces it on every face, the subject of a face is the common name of the certificate the
//! remote process proved over mutual TLS (README "Security", line by line).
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
/// proxy, the tender-service, one per agent, the operator (the launcher, `fleet tender award`,
/// `fleet chaos apply`) and the read-only observer.
pub fn identities(robots: usize) -> Vec<String> {
    let mut v: Vec<String> = ROLES.map(String::from).into();
    v.extend((1..=robots).map(agent_identity));
    v
}

/// The identity of agent `i`.
pub fn agent_identity(i: usize) -> String {
    format!("agent-{i}")
}

/// True for a well-formed identity name (what `--identity` accepts).
pub fn is_identity(name: &str) -> bool {
    ROLES.contains(&name) || name.strip_prefix("agent-").and_then(|n| n.parse::<usize>().ok()).is_some_and(|n| n >= 1)
}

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

/// The `access_control` section of the router's Zenoh configuration.
pub fn access_control(p: &str, robots: usize) -> Value {
    let mut r = Rules { out: Vec::new() };
    let all = format!("{p}/**");
    let alive = keys::all_alive(p);
    // What every identity needs: declarations of matching entities (so publishers know their
    // subscribers), queries routed to its own queryables and replies to its own queries (Zenoh
    // routes either only where a declaration matches), and the liveliness of the fleet.
    let common = vec![
        r.add(
            "in: learn declarations".into(),
            "allow",
            "egress",
            &["declare_subscriber", "declare_queryable", "liveliness_token"],
            vec![all.clone()],
        ),
        r.add(
            "in: queries to own queryables, replies to own queries".into(),
            "allow",
            "egress",
            &["query", "reply"],
            vec![all.clone()],
        ),
        r.add(
            "out: watch and query liveliness".into(),
            "allow",
            "ingress",
            &["declare_liveliness_subscriber", "liveliness_query"],
            vec![alive.clone()],
        ),
        r.add("in: liveliness replies".into(), "allow", "egress", &["reply"], vec![alive.clone()]),
    ];
    let mut subjects = Vec::new();
    let mut policies = Vec::new();
    let mut grant = |name: &str, own: Vec<String>, subjects: &mut Vec<Value>| {
        subjects.push(json!({ "id": name, "cert_common_names": [name] }));
        let mut rules = common.clone();
        rules.extend(own);
        policies.push(json!({ "id": name, "subjects": [name], "rules": rules }));
    };

    for i in 1..=robots {
        let name = agent_identity(i);
        let subs = vec![keys::sensor(p, i), keys::inbox(p, i), keys::tender_schedule(p)];
        let own = vec![
            r.add(
                format!("{name} puts"),
                "allow",
                "ingress",
                &["put"],
                vec![keys::torque(p, i), keys::shared(p, i), keys::checkpoint(p, i)],
            ),
            r.add(format!("{name} subscribes"), "allow", "ingress", &["declare_subscriber"], subs.clone()),
            r.add(format!("{name} receives"), "allow", "egress", &["put"], subs),
            r.add(
                format!("{name} serves its state"),
                "allow",
                "ingress",
                &["declare_queryable", "reply"],
                vec![keys::agent_state(p, i)],
            ),
            r.add(
                format!("{name} reads the schedule, the run's progress and its checkpoint"),
                "allow",
                "ingress",
                &["query"],
                vec![keys::tender_state(p), keys::sim_state(p), keys::checkpoint(p, i)],
            ),
            r.add(
                format!("{name} is alive"),
                "allow",
                "ingress",
                &["liveliness_token"],
                vec![keys::alive(p, keys::role::AGENT, i)],
            ),
        ];
        grant(&name, own, &mut subjects);
    }

    let torques = keys::all_torques(p);
    let own = vec![
        r.add(
            "simulator puts".into(),
            "allow",
            "ingress",
            &["put"],
            vec![format!("{p}/agent/*/sensor"), keys::sim_progress(p)],
        ),
        r.add(
            "simulator subscribes".into(),
            "allow",
            "ingress",
            &["declare_subscriber"],
            vec![torques.clone(), keys::all_checkpoints(p), keys::all_shared(p)],
        ),
        // The shared data: the agents' messages of the tick before a planned crash must be out.
        r.add(
            "simulator receives".into(),
            "allow",
            "egress",
            &["put"],
            vec![torques, keys::all_checkpoints(p), keys::all_shared(p)],
        ),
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

    let shared = keys::all_shared(p);
    let own = vec![
        r.add("chaos subscribes".into(), "allow", "ingress", &["declare_subscriber"], vec![shared.clone()]),
        r.add("chaos receives".into(), "allow", "egress", &["put"], vec![shared]),
        r.add("chaos puts".into(), "allow", "ingress", &["put"], vec![format!("{p}/agent/*/inbox")]),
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
        let acl = access_control("p1", 8);
        assert_eq!(acl["default_permission"], "deny");
        assert_eq!(puts(&policy(&acl, "agent-5")), ["p1/agent/5/torque", "p1/agent/5/shared", "p1/agent/5/checkpoint"]);
        assert_eq!(puts(&policy(&acl, "simulator")), ["p1/agent/*/sensor", "p1/sim/progress"]);
        assert!(puts(&policy(&acl, "observer")).is_empty(), "the observer puts nothing");
        assert!(puts(&policy(&acl, "operator")).is_empty());
    }

    #[test]
    fn only_the_operator_may_command_and_ids_are_unique() {
        let acl = access_control("fleet", 3);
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

    #[test]
    fn identity_names() {
        assert!(is_identity("agent-12") && is_identity("observer"));
        assert!(!is_identity("agent-0") && !is_identity("agent-x") && !is_identity("root"));
        assert_eq!(identities(2).len(), 8);
    }
}
