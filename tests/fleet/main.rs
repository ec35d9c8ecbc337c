//! Multi-process tests of the fleet (one test binary, a module per scenario). Every test runs
//! `fleet up` on loopback with a free port and a unique prefix; the harness bounds every wait
//! and kills every process at the end, also on failure.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod chaos;
mod faults;
mod lab;
mod limited;
mod lockstep;
mod machine;
mod malformed;
mod outcome;
mod python;
mod realtime;
mod record;
mod security;
mod supervision;
mod tender;
mod tools;
mod view;
