//! Mutual TLS from a `fleet certs` directory (Zenoh's own TLS configuration, set by us).

use crate::error::BusError;

/// Mutual TLS from a `fleet certs` directory: trust only its CA, prove `identity` with its
/// certificate (as a client and, for a router, as a server), and require the peer's. With
/// `file_wins`, a key the `--zenoh-config` file already sets is left as the file says.
pub fn tls(config: &mut zenoh::Config, dir: &std::path::Path, identity: &str, file_wins: bool) -> Result<(), BusError> {
    let file = |name: String| -> Result<String, BusError> {
        let p = dir.join(&name);
        if p.is_file() {
            Ok(serde_json::to_string(&p.display().to_string()).unwrap_or_default())
        } else {
            Err(BusError::Config(format!(
                "--certs {}: no {name} (make the directory with `fleet certs --out {} --robots N`)",
                dir.display(),
                dir.display()
            )))
        }
    };
    let (ca, cert, key) = (file("ca.pem".into())?, file(format!("{identity}.pem"))?, file(format!("{identity}.key"))?);
    for (k, v) in [
        ("transport/link/tls/root_ca_certificate", ca),
        ("transport/link/tls/listen_certificate", cert.clone()),
        ("transport/link/tls/listen_private_key", key.clone()),
        ("transport/link/tls/connect_certificate", cert),
        ("transport/link/tls/connect_private_key", key),
        ("transport/link/tls/enable_mtls", "true".into()),
        ("transport/link/tls/verify_name_on_connect", "true".into()),
    ] {
        if file_wins && config.get_json(k).is_ok_and(|set| set != "null") {
            continue;
        }
        config.insert_json5(k, &v).map_err(|e| BusError::Config(format!("{k} = {v}: {e}")))?;
    }
    Ok(())
}

#[cfg(test)]
mod tls_tests {
    use super::*;

    fn dir_with(files: &[&str]) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("fleet-tls-{}-{}", std::process::id(), files.len()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("temp dir");
        for f in files {
            std::fs::write(d.join(f), "x").expect("file");
        }
        d
    }

    #[test]
    fn tls_sets_mutual_authentication_from_the_certificate_directory() {
        let d = dir_with(&["ca.pem", "agent-3.pem", "agent-3.key"]);
        let mut c = zenoh::Config::default();
        tls(&mut c, &d, "agent-3", false).expect("all files present");
        let get = |k: &str| c.get_json(&format!("transport/link/tls/{k}")).expect("key");
        assert!(get("connect_certificate").contains("agent-3.pem"));
        assert!(get("listen_private_key").contains("agent-3.key"));
        assert!(get("root_ca_certificate").contains("ca.pem"));
        assert_eq!(get("enable_mtls"), "true");
        // A key set by the --zenoh-config file wins.
        let mut c = zenoh::Config::default();
        c.insert_json5("transport/link/tls/root_ca_certificate", "\"/elsewhere/ca.pem\"").expect("insert");
        tls(&mut c, &d, "agent-3", true).expect("files present");
        assert_eq!(c.get_json("transport/link/tls/root_ca_certificate").expect("key"), "\"/elsewhere/ca.pem\"");
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_missing_certificate_is_named() {
        let d = dir_with(&["ca.pem"]);
        let err = tls(&mut zenoh::Config::default(), &d, "observer", false).expect_err("no observer.pem").to_string();
        assert!(err.contains("observer.pem") && err.contains("fleet certs"), "{err}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
