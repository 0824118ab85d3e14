//! Names no other process uses: a test's prefix and its work directory.

use std::collections::hash_map::RandomState;
use std::fs;
use std::hash::{BuildHasher, Hasher};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};

use super::TestServerError;

static COUNTER: AtomicU64 = AtomicU64::new(0);

/// 32 random bits, from the std hasher's per-process random keys.
fn random_u32() -> u32 {
    let mut hasher = RandomState::new().build_hasher();
    hasher.write_u64(COUNTER.load(Ordering::Relaxed));
    hasher.finish() as u32
}

/// A prefix no other process uses: `vibroplant-test/<tag>-<pid>-<n>-<random>`.
pub fn unique_prefix(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "vibroplant-test/{tag}-{}-{n}-{:08x}",
        std::process::id(),
        random_u32()
    )
}

/// A fresh directory under the system's temporary directory.
pub(super) fn unique_work_dir() -> Result<PathBuf, TestServerError> {
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!(
        "vibroplant-test-{}-{n}-{:08x}",
        std::process::id(),
        random_u32()
    ));
    fs::create_dir_all(&dir).map_err(|source| TestServerError::Io {
        what: format!("creating {}", dir.display()),
        source,
    })?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::prelude::ServiceName;
    use vibroplant_schemas::ServiceNames;

    #[test]
    fn unique_prefixes_differ_and_are_valid_service_names() {
        let a = unique_prefix("t");
        let b = unique_prefix("t");
        assert_ne!(a, b);
        assert!(
            ServiceName::new(&ServiceNames::new(&a).state).is_ok(),
            "{a}"
        );
    }
}
