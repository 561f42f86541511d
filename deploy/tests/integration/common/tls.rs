//! Throwaway TLS for the tests: a certificate authority, certificates it issues, the shipped
//! client-tls.json5 instantiated for a node, and a session opened from it.

use super::acl::instantiate;
use keyexprs::runtime::ZenohArgs;
use rcgen::{
    BasicConstraints, CertificateParams, CertifiedIssuer, DistinguishedName, DnType,
    ExtendedKeyUsagePurpose, IsCa, KeyPair, KeyUsagePurpose,
};
use std::io::Write;
use std::os::unix::fs::OpenOptionsExt;
use std::path::{Path, PathBuf};

/// A certificate authority of its own: the lab's, or an impostor's.
pub struct Authority(CertifiedIssuer<'static, KeyPair>);

/// A certificate and its private key, as PEM files.
pub struct CertFiles {
    pub cert: PathBuf,
    pub key: PathBuf,
}

impl Authority {
    /// A fresh self-signed CA named `name`; its certificate is written to `<dir>/<name>.pem`.
    pub fn new(name: &str, dir: &Path) -> (Self, PathBuf) {
        let mut params = CertificateParams::default();
        params.distinguished_name = DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, name);
        params.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
        params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        let ca = CertifiedIssuer::self_signed(params, KeyPair::generate().unwrap()).unwrap();
        let path = dir.join(format!("{name}.pem"));
        std::fs::write(&path, ca.pem()).unwrap();
        (Authority(ca), path)
    }

    /// A certificate with common name `cn` and the given subjectAltNames for `purposes`,
    /// written to `<dir>/<file>.pem` and `<dir>/<file>.key` (mode 600).
    pub fn issue(
        &self,
        cn: &str,
        alt_names: &[&str],
        purposes: &[ExtendedKeyUsagePurpose],
        dir: &Path,
        file: &str,
    ) -> CertFiles {
        let mut params =
            CertificateParams::new(alt_names.iter().map(|s| s.to_string()).collect::<Vec<_>>())
                .unwrap();
        params.distinguished_name = DistinguishedName::new();
        params.distinguished_name.push(DnType::CommonName, cn);
        params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
        params.extended_key_usages = purposes.to_vec();
        params.use_authority_key_identifier_extension = true;
        let key = KeyPair::generate().unwrap();
        let cert = params.signed_by(&key, &*self.0).unwrap();
        let files = CertFiles {
            cert: dir.join(format!("{file}.pem")),
            key: dir.join(format!("{file}.key")),
        };
        std::fs::write(&files.cert, cert.pem()).unwrap();
        std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&files.key)
            .and_then(|mut f| f.write_all(key.serialize_pem().as_bytes()))
            .unwrap();
        files
    }
}

/// The shipped client-tls.json5 for `user` with `password` and certificate `cert`,
/// connecting to the router at `host_port`, written to `<dir>/<name>.json5`.
pub fn client_config(
    dir: &Path,
    name: &str,
    host_port: &str,
    (user, password): (&str, &str),
    ca: &Path,
    cert: &CertFiles,
) -> PathBuf {
    let out = dir.join(format!("{name}.json5"));
    instantiate(
        "acl/client-tls.json5",
        &[
            ("ROUTER_HOST:7447", host_port),
            ("\"USER\"", &format!("{user:?}")),
            ("PASSWORD", password),
            ("CA_FILE", &ca.display().to_string()),
            ("NODE_CERT_FILE", &cert.cert.display().to_string()),
            ("NODE_KEY_FILE", &cert.key.display().to_string()),
        ],
        &out,
    );
    out
}

/// Opens a session of `fleet` from a client config file, as a node's `--zenoh-config` does.
pub async fn open(fleet: &str, config: &Path) -> zenoh::Result<zenoh::Session> {
    ZenohArgs {
        fleet: fleet.into(),
        zenoh_config: Some(config.to_owned()),
        ..ZenohArgs::default()
    }
    .open()
    .await
}
