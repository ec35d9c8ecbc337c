//! Unit tests of `acl`.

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
    let readme = include_str!("../../../docs/security.md");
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
