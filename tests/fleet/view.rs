//! The live view in a real browser: `fleet up --view` serves the page, headless Chromium
//! (driven through ChromeDriver by tests/python/view_browser.py) loads it and sees 8 arms
//! drawn, the formation error move as the run goes on, and a runtime tender award change the
//! robots shown tracking J(t). The screenshot goes to OUT/view.png.

use fleet_tests::{Fleet, bin_dir, free_port, http_get, root, wait_until};
use std::time::Duration;

#[test]
fn the_live_view_draws_the_fleet_in_a_browser_and_follows_an_award() {
    let addr = format!("127.0.0.1:{}", free_port());
    // Tender B1: robots 2, 3 track in 0-15 s, robots 3, 4 in 15-30 s.
    let f = Fleet::start("view", "scenarios/paper/h4-g2-b1.toml", &["--no-figures", "--view", &addr]);
    wait_until(Duration::from_secs(60), "the fleet to run", || f.sim_time().filter(|&t| t > 0.2));
    let frame: serde_json::Value = wait_until(Duration::from_secs(30), "the view's first frame", || {
        http_get(&addr, "/frame").and_then(|b| serde_json::from_str::<serde_json::Value>(&b).ok())
    });
    assert_eq!(frame["robots"], 8, "{frame}");
    assert!(http_get(&addr, "/").is_some_and(|p| p.contains("/view.js")), "the page");
    assert!(http_get(&addr, "/nothing-here").is_none(), "an unknown path is not a page");

    let shot = f.out.join("view.png");
    let fleet = bin_dir().join("fleet");
    let o = fleet_tests::python()
        .arg(root().join("tests/python/view_browser.py"))
        .arg(format!("http://{addr}/"))
        .arg("--screenshot")
        .arg(&shot)
        .arg("--award")
        .arg(&fleet)
        .args(["tender", "award", "--robots", "6,7", "--from", "{from}", "--until", "40"])
        .args(["--connect", &f.endpoint, "--prefix", &f.prefix])
        .output()
        .expect("python3");
    assert!(
        o.status.success(),
        "view_browser.py (needs chromium and chromium-driver, see .ci/run): {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    println!("view: {r}");
    assert_eq!(r["arms_drawn"], 8);
    assert_eq!(r["first"]["armsWithData"], 8);
    assert_ne!(r["first"]["error"], r["moved"]["error"], "the formation error shown changes");
    assert_eq!(r["first"]["edges"], 18, "G2's 18 edges drawn");
    assert_eq!(r["first"]["competitive"], 6, "its 6 competitive ones in red");
    let has = |v: &serde_json::Value, i: u64| v.as_array().unwrap().iter().any(|x| x == i);
    assert!(!has(&r["tracking_before"], 6) && !has(&r["tracking_before"], 7), "{r}");
    assert!(has(&r["tracking_after"], 6) && has(&r["tracking_after"], 7), "the award is shown: {r}");
    assert!(r["after"]["problems"].as_object().unwrap().is_empty(), "{r}");
    assert!(r["screenshot_bytes"].as_u64().unwrap() > 10_000);
    assert!(std::fs::metadata(&shot).unwrap().len() > 10_000);
}
