//! What a process or a prefix left in iceoryx2's directories, and its removal: a
//! killed process's dead nodes, a prefix's services and the files named after them.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;
use iceoryx2::service::service_hash::ServiceHash;
use vibroplant_schemas::ServiceNames;

use crate::Domain;

/// Removes the iceoryx2 resources of the dead nodes of process `pid` (a
/// server or controller that was killed). Returns how many nodes were
/// removed; live nodes are left alone.
pub fn remove_stale_resources_of(pid: u32) -> usize {
    remove_stale_resources_in(&env_domain(), pid)
}

/// [`remove_stale_resources_of`] in `domain`.
pub fn remove_stale_resources_in(domain: &Domain, pid: u32) -> usize {
    let mut removed = 0;
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        if let NodeState::Dead(view) = state
            && node_pid(view.id(), view.details()) == Some(pid)
        {
            let (id, details_gone) = (view.id().value(), view.details().is_none());
            if view.try_remove_stale_resources().is_ok()
                || (details_gone && domain.remove_dead_node_leftovers(id))
            {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    });
    removed
}

fn node_pid(
    id: &iceoryx2::identifiers::UniqueNodeId,
    details: &Option<iceoryx2::node::NodeDetails>,
) -> Option<u32> {
    match details {
        Some(details) => Some(details.process_id().value() as u32),
        None => id.pid::<ipc::Service>().ok().map(|p| p.value() as u32),
    }
}

/// The iceoryx2 nodes (alive or dead) that process `pid` registered and
/// that still exist, as `"<id> alive|dead|…"`.
pub fn nodes_of_process(pid: u32) -> Vec<String> {
    nodes_of_process_in(&env_domain(), pid)
}

/// [`nodes_of_process`] in `domain`.
pub fn nodes_of_process_in(domain: &Domain, pid: u32) -> Vec<String> {
    let mut found = Vec::new();
    let _ = Node::<ipc::Service>::list(domain.config(), |state| {
        let (kind, id, pid_of) = match &state {
            NodeState::Alive(v) => ("alive", *v.id(), node_pid(v.id(), v.details())),
            NodeState::Dead(v) => ("dead", *v.id(), node_pid(v.id(), v.details())),
            NodeState::Inaccessible(id) => ("inaccessible", *id, node_pid(id, &None)),
            NodeState::Undefined(id) => ("undefined", *id, node_pid(id, &None)),
        };
        if pid_of == Some(pid) {
            found.push(format!("{id} {kind}"));
        }
        CallbackProgression::Continue
    });
    found
}

/// What a prefix left behind: services that still exist and files in the
/// iceoryx2 directories (`/dev/shm`, `/tmp/iceoryx2`) named after them.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Residue {
    /// `"<service name> (<messaging pattern>)"` of each existing service.
    pub services: Vec<String>,
    /// Files whose name contains the hash of one of the prefix's services.
    pub files: Vec<PathBuf>,
}

impl Residue {
    /// Nothing left.
    pub fn is_empty(&self) -> bool {
        self.services.is_empty() && self.files.is_empty()
    }
}

/// The iceoryx2 resources under `prefix` that still exist, found by name:
/// its services, and files named after their hashes. Ports' files (named by
/// ids, not by the prefix) are only found by a [`Resources`] captured while
/// they existed.
pub fn residue(prefix: &str) -> Residue {
    Resources {
        prefix: prefix.to_owned(),
        domain: env_domain(),
        ..Resources::default()
    }
    .with_hashes()
    .left()
}

/// Every iceoryx2 resource of one prefix, as names to look for: the services'
/// hashes and ids, and the ids of every node registered at them and of
/// those nodes' ports (data segments, event and connection files are named
/// after these). Capture it while the processes run, then check
/// [`Resources::left`] after they stopped.
///
/// ```no_run
/// use vibroplant_client::testing::{Resources, TestServer};
///
/// let server = TestServer::builder().spawn().unwrap();
/// let client = server.client().unwrap();
/// let resources = Resources::capture(server.prefix());
/// drop(client);
/// server.terminate().unwrap();
/// assert!(resources.left().is_empty(), "{:?}", resources.left());
/// ```
#[derive(Debug, Clone, Default)]
pub struct Resources {
    prefix: String,
    domain: Domain,
    /// Service hashes: matched as substrings of file names.
    hashes: BTreeSet<String>,
    /// Node, port and service ids: matched as whole `_`/`.`-separated tokens.
    ids: BTreeSet<String>,
}

impl Resources {
    /// The resources of `prefix` that exist now, in the domain of
    /// [`Domain::from_env`].
    pub fn capture(prefix: &str) -> Self {
        Self::capture_in(&env_domain(), prefix)
    }

    /// The resources of `prefix` in `domain` that exist now.
    pub fn capture_in(domain: &Domain, prefix: &str) -> Self {
        let mut resources = Self {
            prefix: prefix.to_owned(),
            domain: domain.clone(),
            ..Self::default()
        };
        resources.add_now();
        resources
    }

    /// Adds the resources of the prefix that exist now (ports created since
    /// the last capture, nodes that joined).
    pub fn add_now(&mut self) {
        let mut node_ids = BTreeSet::new();
        for (name, pattern) in service_names_and_patterns(&self.prefix) {
            let hash =
                ServiceHash::new::<<ipc::Service as Service>::ServiceNameHasher>(&name, pattern);
            self.hashes.insert(hash.as_str().to_owned());
            if let Ok(Some(details)) = ipc::Service::details(&name, self.domain.config(), pattern) {
                let id = details.static_details.unique_service_id().value();
                self.ids.insert(id.to_string());
                for node in details.dynamic_details.iter().flat_map(|d| &d.nodes) {
                    node_ids.insert(node.node_id().value().to_string());
                }
            }
        }
        // A node's directory lists the services it uses (`<hash>.service_tag`)
        // and its ports (`<port id>.port_tag`).
        let nodes_dir = self.domain.root().join("nodes");
        let file_prefix = self.domain.file_prefix();
        for entry in fs::read_dir(&nodes_dir).into_iter().flatten().flatten() {
            let node_id = entry.file_name().to_string_lossy().into_owned();
            let Ok(tags) = fs::read_dir(entry.path()) else {
                continue;
            };
            let tags: Vec<String> = tags
                .flatten()
                .map(|t| t.file_name().to_string_lossy().into_owned())
                .collect();
            let uses_prefix = tags.iter().any(|t| {
                t.ends_with(".service_tag") && self.hashes.iter().any(|h| t.contains(h.as_str()))
            });
            if uses_prefix || node_ids.contains(&node_id) {
                for tag in &tags {
                    if let Some(port) = tag.strip_suffix(".port_tag") {
                        let port = port.trim_start_matches(file_prefix.as_str());
                        self.ids.insert(port.to_owned());
                    }
                }
                self.ids.insert(node_id);
            }
        }
        self.ids.extend(node_ids);
    }

    /// What still exists: services of the prefix, and files in `/dev/shm`
    /// and the iceoryx2 root named after any captured resource.
    pub fn left(&self) -> Residue {
        let mut residue = Residue::default();
        for (name, pattern) in service_names_and_patterns(&self.prefix) {
            if ipc::Service::does_exist(&name, self.domain.config(), pattern).unwrap_or(false) {
                residue
                    .services
                    .push(format!("{} ({pattern:?})", name.as_str()));
            }
        }
        let matches = |file_name: &str| {
            self.hashes.iter().any(|h| file_name.contains(h.as_str()))
                || file_name
                    .split(['_', '.'])
                    .any(|token| self.ids.contains(token))
        };
        for dir in self.domain.dirs() {
            scan_with(&dir, &matches, &mut residue.files);
        }
        residue
    }
}

impl Resources {
    fn with_hashes(mut self) -> Self {
        for (name, pattern) in service_names_and_patterns(&self.prefix) {
            let hash =
                ServiceHash::new::<<ipc::Service as Service>::ServiceNameHasher>(&name, pattern);
            self.hashes.insert(hash.as_str().to_owned());
        }
        self
    }
}

fn service_names_and_patterns(prefix: &str) -> Vec<(ServiceName, MessagingPattern)> {
    let names = ServiceNames::new(prefix);
    let patterns = [
        MessagingPattern::PublishSubscribe,
        MessagingPattern::Event,
        MessagingPattern::RequestResponse,
        MessagingPattern::Blackboard,
    ];
    [
        &names.force,
        &names.state,
        &names.status,
        &names.control,
        &names.state_event,
        &names.force_event,
    ]
    .into_iter()
    .filter_map(|n| ServiceName::new(n).ok())
    .flat_map(|n| patterns.map(|p| (n, p)))
    .collect()
}

/// The domain of [`Domain::from_env`], or the default one when the env names
/// an invalid domain (the server then refuses to start and says why).
pub(super) fn env_domain() -> Domain {
    Domain::from_env().unwrap_or_default()
}

fn scan_with(dir: &Path, matches: &impl Fn(&str) -> bool, found: &mut Vec<PathBuf>) {
    let Ok(entries) = fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if matches(&entry.file_name().to_string_lossy()) {
            found.push(path.clone());
        }
        if entry.file_type().is_ok_and(|t| t.is_dir()) {
            scan_with(&path, matches, found);
        }
    }
}

/// The directories iceoryx2 keeps `ipc` resources in: `/dev/shm` and the
/// root of the domain of [`Domain::from_env`].
pub fn iceoryx2_dirs() -> Vec<PathBuf> {
    env_domain().dirs()
}
