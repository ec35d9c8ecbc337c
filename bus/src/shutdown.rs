//! One cancellation token per process, cancelled by SIGINT, SIGTERM or SIGHUP, or when the
//! launcher that started the process dies; logging setup; the exit codes every fleet process
//! uses (docs/outputs.md "Outcomes, exit codes and refusals").
//!
//! **Parent death.** `fleet up` starts each child with [`WATCH_PARENT_ENV`] set and a pipe on
//! its standard input whose write end only the launcher holds. When the launcher ends in any
//! way — SIGKILL included, which it cannot catch — the kernel closes that end, the child reads
//! end-of-file and shuts down as on SIGTERM. (No `prctl(PR_SET_PDEATHSIG)`: it fires when the
//! *thread* that forked exits, which in a multi-threaded launcher is not the process.)

use std::sync::atomic::{AtomicI32, Ordering};
use tokio_util::sync::CancellationToken;

/// Set (to `1`) by the launcher for its children: watch standard input for the launcher's end.
pub const WATCH_PARENT_ENV: &str = "FLEET_WATCH_PARENT";

/// Exit code of a run whose plant or controller left the finite numbers (or a stated bound).
pub const EXIT_DIVERGED: u8 = 3;

/// Exit code of a real-time run the plant's reflex ended: every robot stood braked for
/// `faults.reflex_stop_s` because its commands came too late (the state is finite, the robots
/// stopped safely; outputs kept).
pub const EXIT_REFLEX: u8 = 4;

static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);

/// The signal that stopped this process (0: none, or the launcher went away).
pub fn stop_signal() -> i32 {
    STOP_SIGNAL.load(Ordering::Relaxed)
}

/// The conventional exit code of a process stopped by a signal: 128 + its number (130 for
/// SIGINT, 143 for SIGTERM, 129 for SIGHUP); 1 if no signal was seen.
pub fn signal_exit_code() -> u8 {
    match stop_signal() {
        0 => 1,
        s => (128 + s).clamp(0, 255) as u8,
    }
}

/// A token cancelled on SIGINT, SIGTERM or SIGHUP, or (with [`WATCH_PARENT_ENV`] set) when the
/// launcher goes away. Must be called inside a Tokio runtime.
pub fn cancel_on_signals() -> CancellationToken {
    let token = CancellationToken::new();
    let t = token.clone();
    tokio::spawn(async move {
        #[cfg(unix)]
        {
            use tokio::signal::unix::{SignalKind, signal};
            let (Ok(mut int), Ok(mut term), Ok(mut hup)) =
                (signal(SignalKind::interrupt()), signal(SignalKind::terminate()), signal(SignalKind::hangup()))
            else {
                tracing::warn!("cannot listen for signals; only Ctrl-C stops this process");
                let _ = tokio::signal::ctrl_c().await;
                STOP_SIGNAL.store(2, Ordering::Relaxed);
                t.cancel();
                return;
            };
            let (name, number) = tokio::select! {
                _ = int.recv() => ("SIGINT", 2),
                _ = term.recv() => ("SIGTERM", 15),
                _ = hup.recv() => ("SIGHUP", 1),
            };
            STOP_SIGNAL.store(number, Ordering::Relaxed);
            tracing::info!("{name}: shutting down");
        }
        #[cfg(not(unix))]
        {
            let _ = tokio::signal::ctrl_c().await;
        }
        t.cancel();
    });
    if std::env::var_os(WATCH_PARENT_ENV).is_some() {
        let t = token.clone();
        let spawned = std::thread::Builder::new().name("parent-watch".into()).spawn(move || {
            use std::io::Read;
            let mut buf = [0u8; 64];
            let mut stdin = std::io::stdin();
            // Nothing is ever written: a read returns only at end-of-file or an error.
            while matches!(stdin.read(&mut buf), Ok(n) if n > 0) {}
            if !t.is_cancelled() {
                STOP_SIGNAL.compare_exchange(0, 15, Ordering::Relaxed, Ordering::Relaxed).ok();
                t.cancel();
                tracing::warn!("the launcher went away (standard input closed): shutting down");
            }
        });
        if let Err(e) = spawned {
            tracing::warn!(err = %e, "cannot watch for the launcher's end");
        }
    }
    token
}

/// Standard error that drops what it cannot write. When the launcher dies, the pipe it read a
/// child's log from breaks; tracing-subscriber would then report the failed write with
/// `eprintln!`, which panics on a broken pipe, and a panicking thread would stop the child
/// from shutting down. A log line lost is better than a process that cannot stop.
struct LossyStderr(std::io::Stderr);

impl std::io::Write for LossyStderr {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let _ = self.0.write_all(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        let _ = self.0.flush();
        Ok(())
    }
}

/// Logs to stderr with the process name; `RUST_LOG` overrides the default (`info`, with Zenoh
/// itself at `warn`).
pub fn init_tracing(name: &str) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| {
        tracing_subscriber::EnvFilter::new("info,zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn")
    });
    let ansi = std::env::var_os("NO_COLOR").is_none() && std::io::IsTerminal::is_terminal(&std::io::stderr());
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(|| LossyStderr(std::io::stderr()))
        .with_ansi(ansi)
        .with_target(false)
        .try_init();
    tracing::debug!(process = name, "logging initialised");
}
