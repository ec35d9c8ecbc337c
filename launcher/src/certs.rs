//! `fleet certs`: a certificate authority and one certificate + key per identity of a fleet
//! (router, simulator, chaos, tender, operator, observer, agent-1..N), the identity in the
//! certificate's common name: what Zenoh's access control matches a TLS session against.
//!
//! Layout of the directory: `ca.pem` (the CA certificate every process trusts), `ca.key` (the
//! CA's key: keep it off the fleet's machines once the certificates are issued), and
//! `<identity>.pem` / `<identity>.key` for each identity. Keys are written with mode 0600.

use anyhow::{Context, Result, bail};
use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair, KeyUsagePurpose,
};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// What `fleet certs` writes.
#[derive(Debug, Clone)]
pub struct CertSpec {
    /// The directory.
    pub out: PathBuf,
    /// Agents 1..=robots get an identity per agent process.
    pub robots: usize,
    /// Robots per agent process (1: an identity per robot, else one per agent host).
    pub per: usize,
    /// Names the router's certificate is valid for (besides localhost, 127.0.0.1 and ::1):
    /// the host names or addresses the other machines connect to.
    pub hosts: Vec<String>,
    /// Overwrite existing files.
    pub force: bool,
    /// Validity in days.
    pub days: u32,
}

fn write_file(path: &Path, text: &str, private: bool, force: bool) -> Result<()> {
    let mut o = std::fs::OpenOptions::new();
    o.write(true);
    if force {
        o.create(true).truncate(true);
    } else {
        o.create_new(true);
    }
    if private {
        o.mode(0o600);
    }
    let mut f = o.open(path).with_context(|| {
        if path.exists() && !force {
            format!("{} exists: not overwritten (pass --force to make new certificates)", path.display())
        } else {
            format!("writing {}", path.display())
        }
    })?;
    f.write_all(text.as_bytes()).with_context(|| format!("writing {}", path.display()))
}

fn validity(p: &mut CertificateParams, days: u32) {
    // From an hour ago (clocks of the fleet's machines differ a little) for `days` days.
    let now = time::OffsetDateTime::now_utc();
    p.not_before = now - time::Duration::hours(1);
    p.not_after = now + time::Duration::days(i64::from(days));
}

/// Makes the CA and every identity's certificate; returns the identities written.
pub fn make(spec: &CertSpec) -> Result<Vec<String>> {
    if spec.robots == 0 {
        bail!("--robots must be at least 1");
    }
    std::fs::create_dir_all(&spec.out).with_context(|| format!("creating {}", spec.out.display()))?;
    let identities = formation_bus::acl::identities(spec.robots, spec.per);
    // Refuse before writing anything, so a half-made directory never happens.
    if !spec.force {
        let mut names = vec!["ca".to_string()];
        names.extend(identities.iter().cloned());
        for n in &names {
            for ext in ["pem", "key"] {
                let p = spec.out.join(format!("{n}.{ext}"));
                if p.exists() {
                    bail!("{} exists: not overwritten (pass --force to make new certificates)", p.display());
                }
            }
        }
    }
    let ca_key = KeyPair::generate().context("generating the CA key")?;
    let mut ca = CertificateParams::new(Vec::<String>::new())?;
    ca.distinguished_name.push(DnType::CommonName, "formation fleet CA");
    ca.distinguished_name.push(DnType::OrganizationName, "formation fleet");
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign, KeyUsagePurpose::DigitalSignature];
    validity(&mut ca, spec.days);
    let ca_cert = ca.self_signed(&ca_key).context("signing the CA certificate")?;
    write_file(&spec.out.join("ca.pem"), &ca_cert.pem(), false, spec.force)?;
    write_file(&spec.out.join("ca.key"), &ca_key.serialize_pem(), true, spec.force)?;
    let issuer = Issuer::new(ca, ca_key);
    for name in &identities {
        // Every certificate names its identity as common name; those of the processes that may
        // host the router (`fleet router`, and the simulator or the chaos proxy in its place)
        // also name the hosts clients connect to (checked by TLS), and every one may act as
        // client and server.
        let mut sans = vec!["localhost".to_string(), "127.0.0.1".to_string(), "::1".to_string()];
        if ["router", "simulator", "chaos"].contains(&name.as_str()) {
            sans.extend(spec.hosts.iter().cloned());
        }
        let mut p = CertificateParams::new(sans).with_context(|| format!("the names of {name}'s certificate"))?;
        p.distinguished_name.push(DnType::CommonName, name.as_str());
        p.distinguished_name.push(DnType::OrganizationName, "formation fleet");
        p.key_usages = vec![KeyUsagePurpose::DigitalSignature, KeyUsagePurpose::KeyEncipherment];
        p.extended_key_usages = vec![ExtendedKeyUsagePurpose::ServerAuth, ExtendedKeyUsagePurpose::ClientAuth];
        p.use_authority_key_identifier_extension = true;
        validity(&mut p, spec.days);
        let key = KeyPair::generate().with_context(|| format!("generating {name}'s key"))?;
        let cert = p.signed_by(&key, &issuer).with_context(|| format!("signing {name}'s certificate"))?;
        write_file(&spec.out.join(format!("{name}.pem")), &cert.pem(), false, spec.force)?;
        write_file(&spec.out.join(format!("{name}.key")), &key.serialize_pem(), true, spec.force)?;
    }
    Ok(identities)
}
