//! The rig's credentials: who may connect to an expose bridge.
//!
//! `vibroplant-bridge credentials` writes one file, `attach:<password>` (a random
//! 256-bit password, hex), readable by its owner only (the file 0600 in a 0700
//! directory). Expose takes it as zenoh's user/password dictionary; attach and
//! zenoh controllers present it (zenoh's `usrpwd`: an HMAC of the password over the
//! listener's nonce, the password never crosses the link). A peer without it —
//! another local user on loopback, another host — is refused while the zenoh
//! session is being opened, before any sample. The bridge refuses a file that
//! another user owns or that group or others can read, as ssh refuses keys.
//!
//! Why not zenoh's mutual TLS by default: zenoh 1.10's TLS link reads and writes
//! one rustls stream from two tasks at once (eclipse-zenoh/zenoh#2557), and under a
//! real-time bridge's traffic — states and commands both ways at 10 kHz — the link
//! broke within seconds here. TLS stays available through `--zenoh-config` (lockstep
//! traffic, which alternates, is not affected).

use std::fs;
use std::io::{Read as _, Write as _};
use std::os::unix::fs::{DirBuilderExt, MetadataExt, OpenOptionsExt, PermissionsExt};
use std::path::PathBuf;

/// The user name the credentials file holds.
pub const USER: &str = "attach";

/// The credentials file of one rig.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Credentials {
    /// `--credentials FILE`, else [`default_file`].
    pub file: PathBuf,
}

/// Why the credentials could not be made or used (exit code 2: the message names the fix).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct CredentialsError(pub String);

impl Credentials {
    /// The credentials in `file`.
    pub fn new(file: impl Into<PathBuf>) -> Self {
        Self { file: file.into() }
    }

    /// Writes a new password (its directory created 0700, the file 0600). An
    /// existing file is refused unless `replace`.
    pub fn make(&self, replace: bool) -> Result<(), CredentialsError> {
        let fail = |what: &str, e: &dyn std::fmt::Display| {
            CredentialsError(format!("{}: {what}: {e}", self.file.display()))
        };
        if !replace && self.file.exists() {
            return Err(CredentialsError(format!(
                "{} exists: `vibroplant-bridge credentials --replace` writes a new password \
                 (the old one stops working on every host)",
                self.file.display()
            )));
        }
        if let Some(dir) = self.file.parent().filter(|d| !d.as_os_str().is_empty()) {
            fs::DirBuilder::new()
                .recursive(true)
                .mode(0o700)
                .create(dir)
                .map_err(|e| fail("creating its directory", &e))?;
            // An existing directory keeps its mode: make it the owner's only.
            fs::set_permissions(dir, fs::Permissions::from_mode(0o700))
                .map_err(|e| fail("chmod 700 on its directory", &e))?;
        }
        let mut secret = [0u8; 32];
        fs::File::open("/dev/urandom")
            .and_then(|mut f| f.read_exact(&mut secret))
            .map_err(|e| fail("reading /dev/urandom", &e))?;
        let password: String = secret.iter().map(|b| format!("{b:02x}")).collect();
        let _ = fs::remove_file(&self.file);
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&self.file)
            .map_err(|e| fail("creating it", &e))?;
        file.write_all(format!("{USER}:{password}\n").as_bytes())
            .and_then(|()| file.sync_all())
            .map_err(|e| fail("writing it", &e))
    }

    /// The user and password, once the file is checked: this user's, readable by
    /// it only, in a directory no other user can write.
    pub fn read(&self) -> Result<(String, String), CredentialsError> {
        // SAFETY: geteuid(2) has no preconditions.
        let euid = unsafe { libc::geteuid() };
        let path = self.file.display();
        let unusable = |e: std::io::Error| {
            CredentialsError(if e.kind() == std::io::ErrorKind::PermissionDenied {
                format!(
                    "permission: {path}: {e}: this process (uid {euid}) cannot read the rig's \
                     credentials; run it as the rig's user"
                )
            } else {
                format!(
                    "no bridge credentials: {path}: {e}; make them with `vibroplant-bridge \
                     credentials{}` (or, unauthenticated, give --insecure-listener)",
                    self.file_arg()
                )
            })
        };
        let meta = fs::metadata(&self.file).map_err(unusable)?;
        if meta.uid() != euid || meta.mode() & 0o077 != 0 {
            return Err(CredentialsError(format!(
                "permission: {path} belongs to uid {} with mode {:04o}: it must be this user's \
                 (uid {euid}) and readable by it only; fix: `chmod 600 {path}`",
                meta.uid(),
                meta.mode() & 0o7777,
            )));
        }
        if let Some(dir) = self.file.parent().filter(|d| !d.as_os_str().is_empty()) {
            let meta = fs::metadata(dir).map_err(unusable)?;
            if meta.uid() != euid || meta.mode() & 0o022 != 0 {
                return Err(CredentialsError(format!(
                    "permission: {} belongs to uid {} with mode {:04o}: another user could \
                     replace the rig's credentials; fix: `chmod 700 {0}` (owner uid {euid})",
                    dir.display(),
                    meta.uid(),
                    meta.mode() & 0o7777,
                )));
            }
        }
        let text = fs::read_to_string(&self.file).map_err(unusable)?;
        text.trim()
            .split_once(':')
            .filter(|(user, password)| !user.is_empty() && !password.is_empty())
            .map(|(user, password)| (user.to_owned(), password.to_owned()))
            .ok_or_else(|| {
                CredentialsError(format!(
                    "{path} is not one `user:password` line: write a new one with \
                     `vibroplant-bridge credentials --replace{}`",
                    self.file_arg()
                ))
            })
    }

    /// ` --file FILE` unless this is the default file.
    fn file_arg(&self) -> String {
        match default_file() {
            Ok(default) if default == self.file => String::new(),
            _ => format!(" --file {}", self.file.display()),
        }
    }
}

/// `$XDG_CONFIG_HOME/vibroplant/bridge/credentials`, else
/// `$HOME/.config/vibroplant/bridge/credentials`.
pub fn default_file() -> Result<PathBuf, CredentialsError> {
    let base = match std::env::var_os("XDG_CONFIG_HOME").filter(|v| !v.is_empty()) {
        Some(config) => PathBuf::from(config),
        None => match std::env::var_os("HOME").filter(|v| !v.is_empty()) {
            Some(home) => PathBuf::from(home).join(".config"),
            None => {
                return Err(CredentialsError(
                    "neither XDG_CONFIG_HOME nor HOME is set: name the credentials file with \
                     --credentials FILE"
                        .into(),
                ));
            }
        },
    };
    Ok(base.join("vibroplant").join("bridge").join("credentials"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!(
            "vibroplant-credentials-{name}-{}",
            std::process::id()
        ));
        let _ = fs::remove_dir_all(&dir);
        dir
    }

    #[test]
    fn made_credentials_are_the_owners_only_and_read_back() {
        let dir = scratch("made");
        let credentials = Credentials::new(dir.join("bridge/credentials"));
        credentials.make(false).unwrap();
        let meta = |p: &Path| fs::metadata(p).unwrap().mode() & 0o777;
        assert_eq!(meta(&dir.join("bridge")), 0o700);
        assert_eq!(meta(&credentials.file), 0o600);
        let (user, password) = credentials.read().unwrap();
        assert_eq!(user, USER);
        assert_eq!(password.len(), 64, "{password}");
        // Made once: a second run must be asked to replace it, and then differs.
        let again = credentials.make(false).unwrap_err().to_string();
        assert!(again.contains("--replace"), "{again}");
        credentials.make(true).unwrap();
        assert_ne!(credentials.read().unwrap().1, password);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_file_others_can_read_is_refused_with_the_fix() {
        let dir = scratch("open");
        let credentials = Credentials::new(dir.join("credentials"));
        credentials.make(false).unwrap();
        fs::set_permissions(&credentials.file, fs::Permissions::from_mode(0o644)).unwrap();
        let refused = credentials.read().unwrap_err().to_string();
        assert!(refused.contains("chmod 600"), "{refused}");
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn missing_credentials_name_the_command_that_makes_them() {
        let credentials = Credentials::new(scratch("none").join("credentials"));
        let refused = credentials.read().unwrap_err().to_string();
        assert!(
            refused.contains("vibroplant-bridge credentials --file")
                && refused.contains("--insecure-listener"),
            "{refused}"
        );
    }
}
