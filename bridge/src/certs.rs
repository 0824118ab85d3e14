//! The rig's certificates: who may connect to an expose bridge.
//!
//! `vibroplant-bridge certs` makes a certificate authority of the rig's own and
//! signs two certificates with it, one for expose (the listener) and one for
//! attach and zenoh controllers (the connecting side); the CA's private key is
//! never written, so no further certificate can be signed with it (running
//! `certs` again makes a new CA and replaces all five files). Both sides use
//! mutual TLS with the CA as their only trust anchor on the listener: a peer
//! without a certificate of this CA — another local user, any host — fails the
//! TLS handshake before it sees a sample. The private keys are readable by their
//! owner only (the directory 0700, the files 0600), and the bridge refuses keys
//! that group or others could read, as ssh does.

use std::fs;
use std::io::Write as _;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

use rcgen::{
    BasicConstraints, CertificateParams, DnType, ExtendedKeyUsagePurpose, IsCa, Issuer, KeyPair,
    KeyUsagePurpose,
};

/// The CA certificate (the trust anchor of both sides).
pub const CA: &str = "ca.pem";

/// Which side of the link a certificate is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `vibroplant-bridge expose`: the TLS listener.
    Expose,
    /// `vibroplant-bridge attach` and zenoh controllers (`ZenohPlant`, the Python
    /// example): the connecting side.
    Attach,
}

impl Role {
    /// The file name stem: `expose` or `attach`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Expose => "expose",
            Self::Attach => "attach",
        }
    }
}

/// The five files of one certificate directory.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CertDir {
    /// The directory (`--certs DIR`, else [`default_dir`]).
    pub dir: PathBuf,
}

/// Why the certificates could not be made or used (exit code 2: the message names the fix).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CertError(pub String);

impl CertDir {
    /// The files in `dir`.
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// `ca.pem`.
    pub fn ca(&self) -> PathBuf {
        self.dir.join(CA)
    }

    /// `expose.pem` / `attach.pem`.
    pub fn certificate(&self, role: Role) -> PathBuf {
        self.dir.join(format!("{}.pem", role.name()))
    }

    /// `expose.key` / `attach.key` (PKCS#8, ECDSA P-256).
    pub fn private_key(&self, role: Role) -> PathBuf {
        self.dir.join(format!("{}.key", role.name()))
    }

    fn files(&self) -> [PathBuf; 5] {
        [
            self.ca(),
            self.certificate(Role::Expose),
            self.private_key(Role::Expose),
            self.certificate(Role::Attach),
            self.private_key(Role::Attach),
        ]
    }

    /// Makes the CA and the two certificates. `hosts`: the names and addresses
    /// controllers connect to besides `localhost`, 127.0.0.1, ::1 and this host's
    /// name (attach checks the expose certificate against the host of its
    /// `--connect tls/HOST:PORT`). Existing files are refused unless `replace`.
    pub fn make(&self, hosts: &[String], replace: bool) -> Result<(), CertError> {
        let fail = |what: &str, e: &dyn std::fmt::Display| {
            CertError(format!("{}: {what}: {e}", self.dir.display()))
        };
        if !replace && let Some(existing) = self.files().into_iter().find(|f| f.exists()) {
            return Err(CertError(format!(
                "{} exists: `vibroplant-bridge certs --replace` makes a new CA and new \
                 certificates (the old ones stop working on both hosts)",
                existing.display()
            )));
        }
        fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&self.dir)
            .map_err(|e| fail("creating the directory", &e))?;
        // An existing directory keeps its mode: make it the owner's only.
        fs::set_permissions(&self.dir, fs::Permissions::from_mode(0o700))
            .map_err(|e| fail("chmod 700", &e))?;

        let rcgen = |e: rcgen::Error| fail("making a certificate", &e);
        let ca_key = KeyPair::generate().map_err(rcgen)?;
        let mut ca_params = CertificateParams::new(Vec::new()).map_err(rcgen)?;
        ca_params
            .distinguished_name
            .push(DnType::CommonName, "vibroplant-bridge rig CA");
        ca_params.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
        ca_params.key_usages = vec![KeyUsagePurpose::KeyCertSign, KeyUsagePurpose::CrlSign];
        let ca_cert = ca_params.self_signed(&ca_key).map_err(rcgen)?;
        let issuer = Issuer::new(ca_params, ca_key);

        let mut names = vec!["localhost".to_owned(), "127.0.0.1".into(), "::1".into()];
        names.extend(hostname());
        names.extend(hosts.iter().cloned());
        names.sort_unstable();
        names.dedup();
        write_private(&self.ca(), &ca_cert.pem()).map_err(|e| fail(CA, &e))?;
        for (role, sans, purpose) in [
            (Role::Expose, names, ExtendedKeyUsagePurpose::ServerAuth),
            (
                Role::Attach,
                vec!["attach".to_owned()],
                ExtendedKeyUsagePurpose::ClientAuth,
            ),
        ] {
            let key = KeyPair::generate().map_err(rcgen)?;
            let mut params = CertificateParams::new(sans).map_err(rcgen)?;
            params.distinguished_name.push(DnType::CommonName, role.name());
            params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
            params.extended_key_usages = vec![purpose];
            let cert = params.signed_by(&key, &issuer).map_err(rcgen)?;
            write_private(&self.certificate(role), &cert.pem())
                .map_err(|e| fail("writing a certificate", &e))?;
            write_private(&self.private_key(role), &key.serialize_pem())
                .map_err(|e| fail("writing a private key", &e))?;
        }
        Ok(())
    }

    /// Checks that the CA and `role`'s certificate and key are there and that no
    /// other user could read the key or replace the files.
    pub fn check(&self, role: Role) -> Result<(), CertError> {
        // SAFETY: geteuid(2) has no preconditions.
        let euid = unsafe { libc::geteuid() };
        let missing = |path: &Path, e: std::io::Error| {
            if e.kind() == std::io::ErrorKind::PermissionDenied {
                return CertError(format!(
                    "permission: {}: {e}: this process (uid {euid}) cannot read the rig's \
                     certificates; run it as the rig's user",
                    path.display()
                ));
            }
            CertError(format!(
                "no bridge certificates: {}: {e}; make them with `vibroplant-bridge certs{}` \
                 (or, unauthenticated, use a tcp/ endpoint with --insecure-listener)",
                path.display(),
                self.dir_arg()
            ))
        };
        let dir = fs::metadata(&self.dir).map_err(|e| missing(&self.dir, e))?;
        if dir.uid() != euid || dir.mode() & 0o022 != 0 {
            return Err(CertError(format!(
                "permission: {} belongs to uid {}, mode {:04o}, and this process runs as uid \
                 {euid}: the rig's certificates must be this user's and writable by it only; \
                 fix: run as the rig's user, or `chmod 700 {0}` (owner uid {euid})",
                self.dir.display(),
                dir.uid(),
                dir.mode() & 0o7777,
            )));
        }
        for path in [self.ca(), self.certificate(role)] {
            fs::metadata(&path).map_err(|e| missing(&path, e))?;
        }
        let key = self.private_key(role);
        let meta = fs::metadata(&key).map_err(|e| missing(&key, e))?;
        if meta.uid() != euid || meta.mode() & 0o077 != 0 {
            return Err(CertError(format!(
                "permission: the private key {} belongs to uid {} with mode {:04o}: it must be \
                 this user's (uid {euid}) and readable by it only; fix: `chmod 600 {0}`",
                key.display(),
                meta.uid(),
                meta.mode() & 0o7777,
            )));
        }
        fs::File::open(&key).map_err(|e| missing(&key, e))?;
        Ok(())
    }

    /// ` --dir DIR` unless this is the default directory.
    fn dir_arg(&self) -> String {
        match default_dir() {
            Ok(default) if default == self.dir => String::new(),
            _ => format!(" --dir {}", self.dir.display()),
        }
    }
}

/// `$XDG_CONFIG_HOME/vibroplant/bridge`, else `$HOME/.config/vibroplant/bridge`.
pub fn default_dir() -> Result<PathBuf, CertError> {
    let base = match std::env::var_os("XDG_CONFIG_HOME").filter(|v| !v.is_empty()) {
        Some(config) => PathBuf::from(config),
        None => match std::env::var_os("HOME").filter(|v| !v.is_empty()) {
            Some(home) => PathBuf::from(home).join(".config"),
            None => {
                return Err(CertError(
                    "neither XDG_CONFIG_HOME nor HOME is set: give the certificates' \
                     directory with --certs DIR"
                        .into(),
                ));
            }
        },
    };
    Ok(base.join("vibroplant").join("bridge"))
}

/// A new file of mode 0600 (never a world-readable moment).
fn write_private(path: &Path, text: &str) -> std::io::Result<()> {
    let _ = fs::remove_file(path);
    let mut file = fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)?;
    file.write_all(text.as_bytes())?;
    file.sync_all()
}

/// This host's name (gethostname(2)), if it has one.
fn hostname() -> Option<String> {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; the name is NUL-terminated on success.
    let ok = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) } == 0;
    let end = buf.iter().position(|&b| b == 0)?;
    let name = std::str::from_utf8(&buf[..end]).ok()?;
    (ok && !name.is_empty() && name != "localhost").then(|| name.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "vibroplant-certs-{name}-{}",
            std::process::id()
        ));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn made_certificates_are_the_owners_only_and_pass_the_check() {
        let dir = scratch("made").join("bridge");
        let certs = CertDir::new(&dir);
        certs.make(&["plant-host".into()], false).unwrap();
        assert_eq!(fs::metadata(&dir).unwrap().mode() & 0o777, 0o700);
        for file in certs.files() {
            assert_eq!(
                fs::metadata(&file).unwrap().mode() & 0o777,
                0o600,
                "{}",
                file.display()
            );
        }
        certs.check(Role::Expose).unwrap();
        certs.check(Role::Attach).unwrap();
        // Made once: a second run must be asked to replace them.
        let again = certs.make(&[], false).unwrap_err().to_string();
        assert!(again.contains("--replace"), "{again}");
        certs.make(&[], true).unwrap();
        let _ = fs::remove_dir_all(dir.parent().unwrap());
    }

    #[test]
    fn a_key_others_can_read_is_refused_with_the_fix() {
        let dir = scratch("open");
        let certs = CertDir::new(&dir);
        certs.make(&[], false).unwrap();
        let key = certs.private_key(Role::Attach);
        fs::set_permissions(&key, fs::Permissions::from_mode(0o644)).unwrap();
        let refused = certs.check(Role::Attach).unwrap_err().to_string();
        assert!(refused.contains("chmod 600"), "{refused}");
        // The other role's key is still fine.
        certs.check(Role::Expose).unwrap();
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_certificates_name_the_command_that_makes_them() {
        let certs = CertDir::new(scratch("none"));
        let refused = certs.check(Role::Expose).unwrap_err().to_string();
        assert!(
            refused.contains("vibroplant-bridge certs --dir") && refused.contains("--insecure-listener"),
            "{refused}"
        );
    }
}
