//! The `vibroplant` binary the server rows run.
//!
//! `$VIBROPLANT_BIN` if set; otherwise `vibroplant` in this bench's profile directory
//! (`target/release/` for `cargo bench`), brought up to date first with
//! `cargo build --release -p vibroplant-cli --bin vibroplant` (a no-op when it is fresh),
//! because cargo does not build another package's binaries for a bench.

use std::path::PathBuf;
use std::process::Command;

const BINARY_ENV: &str = "VIBROPLANT_BIN";

pub fn vibroplant_binary() -> Result<PathBuf, String> {
    if let Some(path) = std::env::var_os(BINARY_ENV) {
        let path = PathBuf::from(path);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(format!("${BINARY_ENV}={} is not a file", path.display()))
        };
    }
    let exe = std::env::current_exe().map_err(|e| format!("current_exe: {e}"))?;
    // target/<profile>/deps/latency-<hash> → target/<profile>
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .ok_or_else(|| format!("{} has no profile directory", exe.display()))?;
    let target_dir = profile_dir
        .parent()
        .ok_or_else(|| format!("{} has no target directory", profile_dir.display()))?;
    let profile = profile_dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let binary = profile_dir.join(format!("vibroplant{}", std::env::consts::EXE_SUFFIX));

    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let mut build = Command::new(cargo);
    build
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args([
            "build",
            "--quiet",
            "-p",
            "vibroplant-cli",
            "--bin",
            "vibroplant",
        ])
        .arg("--target-dir")
        .arg(target_dir);
    match profile.as_str() {
        "debug" => {}
        "release" => {
            build.arg("--release");
        }
        other => {
            build.args(["--profile", other]);
        }
    }
    eprintln!("latency: bringing the server binary up to date: {build:?}");
    // Its warnings are the server's business; they are shown when the build fails.
    let output = build
        .output()
        .map_err(|e| format!("running cargo to build the server: {e}"))?;
    if !output.status.success() && binary.is_file() {
        // A colleague's half-finished edit should not stop a measurement of the last build.
        eprintln!(
            "latency: WARNING: the server does not build now ({}); measuring the existing {} \
             (it may be stale). cargo said:\n{}",
            output.status,
            binary.display(),
            last_lines(&String::from_utf8_lossy(&output.stderr), 15)
        );
        return Ok(binary);
    }
    if !output.status.success() {
        return Err(format!(
            "`cargo build --release -p vibroplant-cli --bin vibroplant` failed ({}); \
             build it yourself or set {BINARY_ENV}:\n{}",
            output.status,
            String::from_utf8_lossy(&output.stderr)
        ));
    }
    if !binary.is_file() {
        return Err(format!("{} is missing after the build", binary.display()));
    }
    Ok(binary)
}

fn last_lines(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}
