//! [`Domain`]: the one iceoryx2 configuration of every vibroplant process.
//!
//! iceoryx2 processes see each other only within one *domain*: the same file
//! prefix (in `/dev/shm`) and the same root directory (node and service
//! records). The server, every client of this crate, `vibroplant ctl`, the
//! bridge and the Python peer build their iceoryx2 nodes from a [`Domain`], so
//! a rig lives in its own domain instead of iceoryx2's shared default one:
//!
//! | setting | from | default |
//! |---|---|---|
//! | name | `--domain NAME`, else `$VIBROPLANT_DOMAIN` | `vibroplant` |
//! | file prefix | the name | `iox2_<name>_` |
//! | root directory | `$VIBROPLANT_DOMAIN_ROOT` | `/tmp/iceoryx2/<name>/` |
//!
//! Everything else is iceoryx2's built-in default: a `config/iceoryx2.toml` in
//! the working directory or the user's iceoryx2 config is *not* read, so what a
//! process connects to does not depend on where it was started.
//!
//! [`Domain::check`] (run by the server at start) refuses a domain another
//! user could tamper with: a root directory, a parent of it, or a domain file
//! owned by another user, or writable by group or others. iceoryx2 0.10 makes
//! its node registry (`/dev/shm/iox2_<name>_node.<version>.global_mgmt`)
//! mode 0666; the check tightens the server's own copy to 0600.

use std::fmt;
use std::fs;
use std::io;
use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeCreationFailure};
use iceoryx2::prelude::{FileName, FilePath, NodeBuilder, SemanticString};
use iceoryx2::service::Service;

/// Env variable naming the domain when no `--domain` is given.
pub const DOMAIN_ENV: &str = "VIBROPLANT_DOMAIN";
/// Env variable overriding the domain's root directory.
pub const DOMAIN_ROOT_ENV: &str = "VIBROPLANT_DOMAIN_ROOT";
/// The domain's name unless `--domain` or [`DOMAIN_ENV`] gives one.
pub const DEFAULT_DOMAIN: &str = "vibroplant";
/// Where iceoryx2 keeps shared memory (and the node registry).
pub const SHM_DIR: &str = "/dev/shm";
/// The parent of every default root directory (iceoryx2's own root).
pub const DEFAULT_ROOT_PARENT: &str = "/tmp/iceoryx2";
/// The longest domain name (iceoryx2 file names stay well below their limit).
pub const MAX_NAME_LEN: usize = 32;

/// Why a domain cannot be used. Every variant caused by ownership or modes
/// says "permission" and names the path and the fix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DomainError {
    /// The name is empty, too long or has characters other than letters,
    /// digits and `-` (no `_`: the file prefix `iox2_<name>_` of one domain
    /// must never start another's).
    #[error(
        "invalid iceoryx2 domain name {name:?}: use 1 to {MAX_NAME_LEN} letters, digits or `-` (--domain / {DOMAIN_ENV})"
    )]
    InvalidName { name: String },
    /// The root directory is not an absolute path iceoryx2 accepts.
    #[error("invalid iceoryx2 domain root {root:?} ({DOMAIN_ROOT_ENV}): {reason}")]
    InvalidRoot { root: String, reason: &'static str },
    /// A path of the domain belongs to another user.
    #[error(
        "permission: {path} belongs to uid {owner}, but this process runs as uid {uid}: that user could squat or blind the domain `{domain}`; remove it as its owner or root (`rm -rf {path}`), or run every process of the rig as uid {owner}, or choose another domain (--domain NAME / {DOMAIN_ENV})"
    )]
    NotOwned {
        domain: String,
        path: String,
        owner: u32,
        uid: u32,
    },
    /// A path of the domain is writable by group or others.
    #[error(
        "permission: {path} is writable by {who} (mode {mode:04o}): any local user could replace the domain `{domain}`'s files; fix: `chmod go-w {path}` (or remove it and let vibroplant create it)"
    )]
    Writable {
        domain: String,
        path: String,
        mode: u32,
        who: &'static str,
    },
    /// The OS refused access (EACCES/EPERM) to a path of the domain.
    #[error(
        "permission denied on {path} ({detail}) in the iceoryx2 domain `{domain}`: it belongs to uid {owner}, this process runs as uid {uid}; run the rig's processes as one user, or choose another domain (--domain NAME / {DOMAIN_ENV})"
    )]
    Denied {
        domain: String,
        path: String,
        detail: String,
        owner: u32,
        uid: u32,
    },
    /// The node registry is empty (truncated, or left by a process killed while
    /// creating it): iceoryx2 0.10 would wait for it for ever.
    #[error(
        "the node registry {path} of the iceoryx2 domain `{domain}` is empty (damaged, or its creator died): iceoryx2 would wait on it for ever; fix: stop every process of the domain and `rm {path}`"
    )]
    DamagedRegistry { domain: String, path: String },
    /// iceoryx2 could not draw a node id from the node registry (its
    /// `UnableToGenerateUniqueNodeId`): the file at the registry's path is not one it
    /// can use — planted (a squatted domain), or damaged.
    #[error(
        "the node registry {path} of the iceoryx2 domain `{domain}` cannot be used (iceoryx2: UnableToGenerateUniqueNodeId): it is not a registry iceoryx2 made (planted by another process — a squatted domain — or damaged); fix: stop every process of the domain and remove it as its owner (`rm -rf {path}`), or choose another domain (--domain NAME / {DOMAIN_ENV})"
    )]
    UnusableRegistry { domain: String, path: String },
    /// Another I/O error while checking or creating a path.
    #[error("iceoryx2 domain `{domain}`: {what} {path}: {detail}")]
    Io {
        domain: String,
        what: &'static str,
        path: String,
        detail: String,
    },
}

/// Why [`Domain::create_node`] failed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NodeError {
    /// The domain's node registry is another user's or damaged.
    #[error(transparent)]
    Domain(#[from] DomainError),
    /// iceoryx2 could not create the node.
    #[error("iceoryx2: creating the node failed: {0:?}")]
    Create(NodeCreationFailure),
}

/// How long an empty node registry may stay empty before it counts as damaged:
/// iceoryx2 creates the file, then sizes it, so another process may be between
/// the two.
const REGISTRY_SETTLE: Duration = Duration::from_millis(500);

/// What [`Domain::check`] changed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct DomainCheck {
    /// Our own files whose mode iceoryx2 left open to everybody, now 0600.
    pub tightened: Vec<PathBuf>,
}

/// The iceoryx2 domain of a rig: its name, root directory and the iceoryx2
/// [`Config`] every node of it is built with.
///
/// | setting | from | default |
/// |---|---|---|
/// | name | `--domain NAME`, else `$VIBROPLANT_DOMAIN` | `vibroplant` |
/// | file prefix | the name | `iox2_<name>_` |
/// | root directory | `$VIBROPLANT_DOMAIN_ROOT` | `/tmp/iceoryx2/<name>/` |
///
/// Everything else is iceoryx2's built-in default: no `config/iceoryx2.toml` is
/// read. [`Domain::check`] refuses a domain another user could tamper with.
///
/// ```
/// use vibroplant_ipc::Domain;
///
/// let domain = Domain::new("rig2").unwrap();
/// assert_eq!(domain.file_prefix(), "iox2_rig2_");
/// assert_eq!(domain.root(), std::path::Path::new("/tmp/iceoryx2/rig2/"));
/// assert!(Domain::new("no spaces").is_err());
/// ```
#[derive(Clone)]
pub struct Domain {
    name: String,
    root: PathBuf,
    config: Arc<Config>,
}

impl fmt::Debug for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Domain")
            .field("name", &self.name)
            .field("root", &self.root)
            .finish_non_exhaustive()
    }
}

impl Default for Domain {
    /// The domain [`DEFAULT_DOMAIN`] at its default root.
    fn default() -> Self {
        Self::with(DEFAULT_DOMAIN, default_root(DEFAULT_DOMAIN)).expect("the default domain")
    }
}

impl PartialEq for Domain {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name && self.root == other.root
    }
}

impl Eq for Domain {}

impl Domain {
    /// The domain `name`, at `$VIBROPLANT_DOMAIN_ROOT` if set, else at
    /// `/tmp/iceoryx2/<name>/`.
    pub fn new(name: &str) -> Result<Self, DomainError> {
        match std::env::var_os(DOMAIN_ROOT_ENV) {
            Some(root) if !root.is_empty() => Self::with(name, PathBuf::from(root)),
            _ => Self::with(name, default_root(name)),
        }
    }

    /// `--domain NAME` if given, else `$VIBROPLANT_DOMAIN`, else [`DEFAULT_DOMAIN`].
    pub fn from_arg(name: Option<&str>) -> Result<Self, DomainError> {
        match name {
            Some(name) => Self::new(name),
            None => Self::from_env(),
        }
    }

    /// `domain` if a builder was given one, else [`Domain::from_env`].
    pub fn given_or_env(domain: Option<Domain>) -> Result<Self, DomainError> {
        match domain {
            Some(domain) => Ok(domain),
            None => Self::from_env(),
        }
    }

    /// `$VIBROPLANT_DOMAIN`, else [`DEFAULT_DOMAIN`] (root as in [`Domain::new`]).
    pub fn from_env() -> Result<Self, DomainError> {
        match std::env::var(DOMAIN_ENV) {
            Ok(name) if !name.is_empty() => Self::new(&name),
            _ => Self::new(DEFAULT_DOMAIN),
        }
    }

    /// The domain `name` with its root directory at `root`.
    pub fn with(name: &str, root: impl Into<PathBuf>) -> Result<Self, DomainError> {
        let name_ok = !name.is_empty()
            && name.len() <= MAX_NAME_LEN
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '-');
        if !name_ok {
            return Err(DomainError::InvalidName {
                name: name.to_owned(),
            });
        }
        let mut root: PathBuf = root.into();
        let text = root.to_string_lossy().into_owned();
        let bad = |reason| DomainError::InvalidRoot {
            root: text.clone(),
            reason,
        };
        if !root.is_absolute() {
            return Err(bad("not an absolute path"));
        }
        if !text.ends_with('/') {
            root = PathBuf::from(format!("{text}/"));
        }
        let mut config = Config::default();
        config.global.prefix = FileName::new(format!("iox2_{name}_").as_bytes()).map_err(|_| {
            DomainError::InvalidName {
                name: name.to_owned(),
            }
        })?;
        let iox_root = iceoryx2::prelude::Path::new(root.to_string_lossy().as_bytes())
            .map_err(|_| bad("iceoryx2 refuses it as a path (too long or invalid characters)"))?;
        config.global.set_root_path(&iox_root);
        Ok(Self {
            name: name.to_owned(),
            root,
            config: Arc::new(config),
        })
    }

    /// The domain's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The root directory (iceoryx2's `nodes/` and `services/` records), with a
    /// trailing `/`.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The prefix of every file of the domain: `iox2_<name>_`.
    pub fn file_prefix(&self) -> String {
        format!("iox2_{}_", self.name)
    }

    /// The iceoryx2 configuration of the domain.
    pub fn config(&self) -> &Config {
        self.install_as_global();
        &self.config
    }

    /// A node builder in this domain: `domain.node_builder().name(..).create::<ipc::Service>()`.
    pub fn node_builder(&self) -> NodeBuilder {
        self.install_as_global();
        NodeBuilder::new().config(&self.config)
    }

    /// Creates `builder`'s node (from [`node_builder`](Self::node_builder)) with
    /// the domain's node registry guarded, as every vibroplant process does:
    ///
    /// - before: a registry of another user is refused ([`DomainError::NotOwned`]:
    ///   that user could truncate it and hang every process of the domain); an
    ///   empty one, which iceoryx2 0.10 would wait on for ever, is refused after
    ///   half a second ([`DomainError::DamagedRegistry`]); our own one open
    ///   to others is made 0600;
    /// - after: the registry this process may just have created (iceoryx2 makes
    ///   it 0666) is made 0600.
    ///
    /// ```no_run
    /// use iceoryx2::prelude::*;
    /// use vibroplant_ipc::Domain;
    ///
    /// let domain = Domain::with("doc-node", std::env::temp_dir().join("vp-doc-node")).unwrap();
    /// let node = domain.create_node::<ipc::Service>(domain.node_builder()).unwrap();
    /// # drop(node);
    /// ```
    pub fn create_node<S: Service>(&self, builder: NodeBuilder) -> Result<Node<S>, NodeError> {
        self.guard_registry()?;
        let node = builder
            .create::<S>()
            .map_err(|e| self.creation_failure(e))?;
        self.guard_registry()?;
        Ok(node)
    }

    /// Names the cause of a failed node creation where iceoryx2's own name says little:
    /// a permission problem, or a node registry it cannot draw an id from.
    fn creation_failure(&self, e: NodeCreationFailure) -> NodeError {
        if let Some(problem) = self.permission_problem() {
            return NodeError::Domain(problem);
        }
        let registry = self.shm_files().into_iter().find(|p| is_node_registry(p));
        match (e, registry) {
            (NodeCreationFailure::UnableToGenerateUniqueNodeId, Some(path)) => {
                NodeError::Domain(DomainError::UnusableRegistry {
                    domain: self.name.clone(),
                    path: path.display().to_string(),
                })
            }
            (e, _) => NodeError::Create(e),
        }
    }

    /// The node-registry half of [`create_node`](Self::create_node), for a
    /// process that creates its nodes otherwise.
    pub fn guard_registry(&self) -> Result<(), DomainError> {
        let uid = effective_uid();
        for path in self.shm_files().into_iter().filter(|p| is_node_registry(p)) {
            let settle = Instant::now() + REGISTRY_SETTLE;
            // Until it is removed meanwhile (iceoryx2 creates a new one) or sized.
            while let Ok(meta) = fs::symlink_metadata(&path) {
                if meta.uid() != uid {
                    return Err(self.not_owned(&path, meta.uid(), uid));
                }
                if meta.mode() & 0o077 != 0 {
                    fs::set_permissions(&path, fs::Permissions::from_mode(0o600))
                        .map_err(|e| self.io_error("tightening", &path, e))?;
                }
                if meta.len() > 0 {
                    break;
                }
                if Instant::now() >= settle {
                    return Err(DomainError::DamagedRegistry {
                        domain: self.name.clone(),
                        path: path.display().to_string(),
                    });
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        }
        Ok(())
    }

    /// iceoryx2 cleans a dead node whose details are gone (a process killed while it
    /// created the node) with its *global* config, not the node's: without this, such
    /// a node of our domain could never be removed (`Dead` forever). The first domain
    /// a process uses becomes its global config, once, before iceoryx2 loads its own.
    fn install_as_global(&self) {
        static INSTALLED: std::sync::Once = std::sync::Once::new();
        INSTALLED.call_once(|| {
            // Best effort: without it only that rare cleanup falls back to iceoryx2's default.
            let _ = self.try_install_as_global();
        });
    }

    fn try_install_as_global(&self) -> io::Result<()> {
        use std::io::Write;
        use std::os::unix::fs::OpenOptionsExt;
        fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&self.root)?;
        let path = self
            .root
            .join(format!(".vibroplant-iceoryx2-{}.toml", std::process::id()));
        let quote = |text: &str| text.replace('\\', "\\\\").replace('"', "\\\"");
        let text = format!(
            "[global]\nroot-path = \"{}\"\nprefix = \"{}\"\n",
            quote(&self.root.to_string_lossy()),
            quote(&self.file_prefix())
        );
        let mut file = fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&path)?;
        file.write_all(text.as_bytes())?;
        drop(file);
        if let Ok(file_path) = FilePath::new(path.to_string_lossy().as_bytes()) {
            let _ = Config::setup_global_config_from_file(&file_path);
        }
        fs::remove_file(&path)
    }

    /// The directories the domain keeps files in: `/dev/shm` and the root.
    pub fn dirs(&self) -> Vec<PathBuf> {
        vec![PathBuf::from(SHM_DIR), self.root.clone()]
    }

    /// The domain's files in `/dev/shm` (names starting with [`file_prefix`](Self::file_prefix)).
    pub fn shm_files(&self) -> Vec<PathBuf> {
        let prefix = self.file_prefix();
        fs::read_dir(SHM_DIR)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
            .map(|e| e.path())
            .collect()
    }

    /// Removes what is left of a dead node whose details are gone, after iceoryx2's
    /// own `try_remove_stale_resources` failed on it: iceoryx2 0.10 cannot remove a
    /// node directory that still holds a port tag once the details file is gone (a
    /// process killed mid-cleanup), so such a node stays `Dead` for ever. Its node
    /// directory and monitor files are all that is left (the services were cleaned).
    /// Returns whether anything was removed. Only for nodes iceoryx2 lists as dead.
    pub fn remove_dead_node_leftovers(&self, node_id: u128) -> bool {
        let nodes = self.root.join("nodes");
        let id = node_id.to_string();
        let mut removed = fs::remove_dir_all(nodes.join(&id)).is_ok();
        let monitor = format!("{}{id}.node_monitor", self.file_prefix());
        for suffix in ["", "_context", "_owner_lock"] {
            removed |= fs::remove_file(nodes.join(format!("{monitor}{suffix}"))).is_ok();
        }
        removed
    }

    /// Creates the root directory (mode 0700) if missing, then refuses the
    /// domain if another user could tamper with it:
    ///
    /// - the root, or a directory above it, owned by another user (above the
    ///   root, `root` may own it too);
    /// - the root or a directory in it writable by group or others; a directory
    ///   above the root writable by group or others without the sticky bit
    ///   (`/tmp` is fine);
    /// - a file or directory in the root, or a `/dev/shm/iox2_<name>_*` file,
    ///   owned by another user, or (except the node registry) writable by group
    ///   or others.
    ///
    /// The node registry iceoryx2 creates mode 0666 is set to 0600 when it is
    /// ours (reported in [`DomainCheck::tightened`]).
    pub fn check(&self) -> Result<DomainCheck, DomainError> {
        let uid = effective_uid();
        self.create_root()?;
        let mut check = DomainCheck::default();
        // Above the root: owned by us or root; writable by others only when sticky.
        let mut above = self.root.parent();
        while let Some(dir) = above {
            let meta = self.meta(dir)?;
            if meta.uid() != uid && meta.uid() != 0 {
                return Err(self.not_owned(dir, meta.uid(), uid));
            }
            if meta.mode() & 0o022 != 0 && meta.mode() & 0o1000 == 0 {
                return Err(self.writable(dir, meta.mode()));
            }
            above = dir.parent();
        }
        self.check_tree(&self.root, uid)?;
        for path in self.shm_files() {
            let Ok(meta) = fs::symlink_metadata(&path) else {
                continue; // removed meanwhile
            };
            if meta.uid() != uid {
                return Err(self.not_owned(&path, meta.uid(), uid));
            }
            if meta.mode() & 0o022 != 0 {
                if is_node_registry(&path) {
                    fs::set_permissions(&path, fs::Permissions::from_mode(0o600))
                        .map_err(|e| self.io_error("tightening", &path, e))?;
                    check.tightened.push(path);
                } else {
                    return Err(self.writable(&path, meta.mode()));
                }
            }
        }
        Ok(check)
    }

    /// Why this process cannot use the domain, if the cause is a permission:
    /// a root, record directory or node registry owned by another user or
    /// refused by the OS. Used to explain iceoryx2 errors (which say
    /// `InternalError` or "does not exist" instead).
    pub fn permission_problem(&self) -> Option<DomainError> {
        let uid = effective_uid();
        let mut paths = vec![
            self.root.clone(),
            self.root.join("nodes"),
            self.root.join("services"),
        ];
        paths.extend(self.shm_files().into_iter().filter(|p| is_node_registry(p)));
        if let Some(parent) = self.root.parent() {
            paths.insert(0, parent.to_owned());
        }
        for path in paths {
            let Ok(meta) = fs::metadata(&path) else {
                continue;
            };
            let access = if meta.is_dir() {
                fs::read_dir(&path).map(|_| ())
            } else {
                fs::OpenOptions::new()
                    .read(true)
                    .write(true)
                    .open(&path)
                    .map(|_| ())
            };
            if let Err(e) = access
                && matches!(e.raw_os_error(), Some(libc::EACCES) | Some(libc::EPERM))
            {
                return Some(DomainError::Denied {
                    domain: self.name.clone(),
                    path: path.display().to_string(),
                    detail: e.to_string(),
                    owner: meta.uid(),
                    uid,
                });
            }
            if path != self.root.parent().unwrap_or(&self.root) && meta.uid() != uid && uid != 0 {
                return Some(self.not_owned(&path, meta.uid(), uid));
            }
        }
        None
    }

    fn create_root(&self) -> Result<(), DomainError> {
        if self.root.is_dir() {
            return Ok(());
        }
        fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(&self.root)
            .map_err(|e| {
                if matches!(e.raw_os_error(), Some(libc::EACCES) | Some(libc::EPERM)) {
                    let parent = first_existing_parent(&self.root);
                    let owner = fs::metadata(&parent).map_or(0, |m| m.uid());
                    DomainError::Denied {
                        domain: self.name.clone(),
                        path: parent.display().to_string(),
                        detail: format!("cannot create {}: {e}", self.root.display()),
                        owner,
                        uid: effective_uid(),
                    }
                } else {
                    self.io_error("creating", &self.root, e)
                }
            })
    }

    fn check_tree(&self, dir: &Path, uid: u32) -> Result<(), DomainError> {
        let meta = self.meta(dir)?;
        if meta.uid() != uid {
            return Err(self.not_owned(dir, meta.uid(), uid));
        }
        if meta.mode() & 0o022 != 0 {
            return Err(self.writable(dir, meta.mode()));
        }
        if !meta.is_dir() {
            return Ok(());
        }
        let entries = fs::read_dir(dir).map_err(|e| self.io_error("reading", dir, e))?;
        for entry in entries.flatten() {
            match fs::symlink_metadata(entry.path()) {
                Ok(_) => self.check_tree(&entry.path(), uid)?,
                Err(_) => continue, // removed meanwhile
            }
        }
        Ok(())
    }

    fn meta(&self, path: &Path) -> Result<fs::Metadata, DomainError> {
        fs::symlink_metadata(path).map_err(|e| self.io_error("inspecting", path, e))
    }

    fn not_owned(&self, path: &Path, owner: u32, uid: u32) -> DomainError {
        DomainError::NotOwned {
            domain: self.name.clone(),
            path: path.display().to_string(),
            owner,
            uid,
        }
    }

    fn writable(&self, path: &Path, mode: u32) -> DomainError {
        let who = match (mode & 0o020 != 0, mode & 0o002 != 0) {
            (true, true) => "group and others",
            (true, false) => "its group",
            _ => "others",
        };
        DomainError::Writable {
            domain: self.name.clone(),
            path: path.display().to_string(),
            mode: mode & 0o7777,
            who,
        }
    }

    fn io_error(&self, what: &'static str, path: &Path, e: io::Error) -> DomainError {
        DomainError::Io {
            domain: self.name.clone(),
            what,
            path: path.display().to_string(),
            detail: e.to_string(),
        }
    }
}

fn default_root(name: &str) -> PathBuf {
    PathBuf::from(format!("{DEFAULT_ROOT_PARENT}/{name}/"))
}

/// iceoryx2's node registry (`…node.<version>.global_mgmt`), created mode 0666.
fn is_node_registry(path: &Path) -> bool {
    path.to_string_lossy().ends_with(".global_mgmt")
}

fn first_existing_parent(path: &Path) -> PathBuf {
    let mut p = path;
    while let Some(parent) = p.parent() {
        if parent.exists() {
            return parent.to_owned();
        }
        p = parent;
    }
    PathBuf::from("/")
}

/// The effective user id of this process.
pub fn effective_uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> Domain {
        let name = format!("vpt{}{tag}", std::process::id());
        let root = std::env::temp_dir().join(format!("vibroplant-domain-test-{name}"));
        Domain::with(&name, root).unwrap()
    }

    #[test]
    fn names_roots_and_prefixes() {
        let d = Domain::with("rig2", "/run/vibroplant").unwrap();
        assert_eq!(d.root(), Path::new("/run/vibroplant/"));
        assert_eq!(d.file_prefix(), "iox2_rig2_");
        assert_eq!(d.config().global.prefix.as_bytes(), b"iox2_rig2_");
        assert!(Domain::with("", "/tmp/x").is_err());
        assert!(Domain::with(&"x".repeat(MAX_NAME_LEN + 1), "/tmp/x").is_err());
        assert!(Domain::with("a/b", "/tmp/x").is_err());
        assert!(Domain::with("a_b", "/tmp/x").is_err());
        assert!(matches!(
            Domain::with("ok", "relative/dir"),
            Err(DomainError::InvalidRoot { .. })
        ));
    }

    #[test]
    fn a_fresh_root_is_created_private_and_passes() {
        let d = scratch("fresh");
        let _ = fs::remove_dir_all(d.root());
        d.check().unwrap();
        let mode = fs::metadata(d.root()).unwrap().mode();
        assert_eq!(mode & 0o777, 0o700, "{mode:o}");
        fs::remove_dir_all(d.root()).unwrap();
    }

    #[test]
    fn a_world_writable_root_is_refused_naming_the_path_and_the_fix() {
        let d = scratch("open");
        fs::create_dir_all(d.root()).unwrap();
        fs::set_permissions(d.root(), fs::Permissions::from_mode(0o777)).unwrap();
        let err = d.check().unwrap_err();
        let text = err.to_string();
        fs::remove_dir_all(d.root()).unwrap();
        assert!(matches!(err, DomainError::Writable { .. }), "{err:?}");
        assert!(text.starts_with("permission"), "{text}");
        assert!(
            text.contains(d.root().to_str().unwrap().trim_end_matches('/')),
            "{text}"
        );
        assert!(text.contains("chmod go-w"), "{text}");
    }

    #[test]
    fn a_group_writable_file_in_the_root_is_refused() {
        let d = scratch("file");
        fs::create_dir_all(d.root().join("services")).unwrap();
        let file = d.root().join("services/planted");
        fs::write(&file, b"x").unwrap();
        fs::set_permissions(&file, fs::Permissions::from_mode(0o664)).unwrap();
        let err = d.check().unwrap_err().to_string();
        fs::remove_dir_all(d.root()).unwrap();
        assert!(err.contains("services/planted"), "{err}");
        assert!(err.contains("its group"), "{err}");
    }
}
