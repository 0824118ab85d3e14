//! The documentation runs as written: every shell block of README.md, of every page
//! in `docs/` and of every crate README (`*/README.md`), and every "what you'll see"
//! block checked against the real output of its command.
//!
//! # How the blocks are run
//!
//! The files are README.md, then `docs/*.md`, then `*/README.md`, each list sorted
//! ([`documents`]); every file's blocks run in order, and a block's `of=NAME` names a
//! block of the same file. Each ```` ```sh ```` block runs in a fresh working
//! directory whose entries are symbolic links to the repository's (so
//! `python/examples/…` resolve, and the files a block writes, `run.csv` and the like,
//! land in the scratch directory), with the binaries of this build on `PATH` and
//! `VIBROPLANT_DOMAIN` / `VIBROPLANT_DOMAIN_ROOT` naming an iceoryx2 domain of the
//! block's own (so the docs' prefixes, `vibroplant` and `rig2`, never meet another
//! test's or another checkout's server; the output shows that domain as the default
//! one, `vibroplant` at `/tmp/iceoryx2/vibroplant/`, as the docs do). Every command
//! line (comment lines are skipped, `\` continues a line) runs through `bash -c` in its
//! own process group, in order, and must exit 0:
//!
//! - `cargo run --release -p vibroplant-cli --` is run as `vibroplant`, and
//!   `cargo run --release -p vibroplant-cli --bin X --` as `X` (the docs say they are
//!   the same thing); the binaries are this build's. Any other `cargo` command fails
//!   the block (it would build the workspace again in the scratch directory): such a
//!   block is marked `skip`, naming who runs it.
//! - A command that runs until Ctrl-C — `vibroplant [serve]` without `--duration`,
//!   `vibroplant-drive` or a Python example without `--duration`, `vibroplant-monitor`
//!   without `--once` or `--duration` — gets SIGINT on its process group (what Ctrl-C does) after
//!   `interrupt-after` seconds (2 unless the block's marker says otherwise), and must
//!   then exit 0.
//! - A command labelled `Terminal 1` (a `# Terminal 1` comment on it or on the line
//!   before) is started in the background; the next command starts once it has printed
//!   its first line. After the block's last command the harness waits 2 s (a status
//!   period and then some, so the server reports the controller's departure) and stops it
//!   with SIGINT; it must exit 0.
//! - After each block no file of the block's iceoryx2 domain is left in `/dev/shm`; the
//!   scratch directory and the domain are removed.
//!
//! # Markers
//!
//! An HTML comment on the line before a block's fence (invisible on GitHub) says what
//! the harness does with it; `key="a value"` or `key=value`:
//!
//! | marker | on | means |
//! |---|---|---|
//! | `<!-- readme-test: skip="REASON" -->` | sh | not run: printed and counted with its reason (the reason names who runs it instead) |
//! | `<!-- readme-test: skip-cmd="PREFIX" reason="REASON" -->` | sh | the commands starting with `PREFIX` are not run (printed and counted) |
//! | `<!-- readme-test: skip-test-command reason="REASON" -->` | sh | the block's [`TEST_COMMAND`] is not run (this test is one of its tests); the block must contain it and `.ci/run` must run it, as a line of its own (alone or after `.ci/with-cpu-hog`) |
//! | `<!-- readme-test: python -->` | sh | needs the Python venv: runs when `VIBROPLANT_README_VENV` names one (`bash python/ci.sh` does that), the line creating `.venv` becoming a link to it; otherwise skipped, printed and counted |
//! | `<!-- readme-test: id=NAME interrupt-after=S -->` | sh | a name for the block's output, and its Ctrl-C time |
//! | `<!-- readme-test: exact -->` | text | lines `$ CMD` are commands, the lines up to the next `$` their output (stdout and stderr), compared exactly |
//! | `<!-- readme-test: pattern run="CMD" [exit=N] -->` | text | the block is the output of `CMD`, run as above (and ending with exit code `N`, 0 unless given: GNU `timeout` exits 124 when it stopped the command); compared by pattern |
//! | `<!-- readme-test: pattern of=NAME cmd="TEXT" -->` | text | the output of the command containing `TEXT` in block `NAME`; compared by pattern |
//!
//! A text block without a marker is an illustration (listed, not checked). A shell block
//! always runs unless marked.
//!
//! # Pattern comparison (timing-dependent output)
//!
//! Both the block and the real output are normalised line by line: every number
//! becomes `#`, `controllers` becomes `controller`, `vibroplant-drive`'s `flags …` list
//! of non-zero flag counts becomes `flags …`. Lines that only a loaded machine
//! prints, or that race, are dropped from both (overrun and overload lines; input lost
//! and recovered — a controller starved of CPU trips the watchdog's timeout, and whether
//! the timeout or the departure check sees a controller leave first is a race —; their
//! "more … in the last" counts; the start-up rate warning "expect overruns"; the Python
//! example's "settled within" line, printed only once settled). Runs of
//! spaces count as one (numbers are padded to a width). Consecutive equal lines are
//! collapsed into one (the number of status lines depends on how long the run took).
//! What remains must be equal: the same lines, the same keys and units, in the same
//! order — never the same numbers.
//!
//! `VIBROPLANT_README_ONLY=python` runs only the Python blocks (and the text blocks of
//! blocks whose id starts with `python`): what `bash python/ci.sh` does after pytest.
//!
//! `VIBROPLANT_README_CAPTURE=DIR` writes every real output the harness compared into
//! `DIR` (to re-capture a block).

use crate::support;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

/// Longest any command that ends by itself may take (a liveness bound, not a timing
/// assertion: `vibroplant doctor` alone measures for 10 s).
const ENDS_WITHIN: Duration = Duration::from_secs(180);
/// How long a stopped (SIGINT) process may take to exit.
const STOPS_WITHIN: Duration = Duration::from_secs(30);
/// Ctrl-C after this long, unless the marker says otherwise.
const DEFAULT_INTERRUPT_AFTER_S: f64 = 2.0;
/// The default domain's root: what the docs show for the block's own.
const DEFAULT_ROOT: &str = "/tmp/iceoryx2/vibroplant/";
/// Pause between a block's last command and stopping its background processes.
const SETTLE: Duration = Duration::from_secs(2);

#[derive(Debug, Clone, PartialEq)]
enum Lang {
    Sh,
    Text,
    Other(String),
}

#[derive(Debug, Clone)]
struct Block {
    lang: Lang,
    /// `FILE:LINE` of the opening fence (1-based line).
    at: String,
    body: Vec<String>,
    marker: BTreeMap<String, String>,
}

/// Parses the fenced blocks of the markdown file `file` (its text `markdown`) and the
/// marker on the line before each.
fn blocks(file: &str, markdown: &str) -> Vec<Block> {
    let lines: Vec<&str> = markdown.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let Some(info) = lines[i].strip_prefix("```") else {
            i += 1;
            continue;
        };
        let lang = match info.trim() {
            "sh" | "bash" | "shell" => Lang::Sh,
            "text" => Lang::Text,
            other => Lang::Other(other.to_owned()),
        };
        let marker = i
            .checked_sub(1)
            .and_then(|p| parse_marker(lines[p]))
            .unwrap_or_default();
        let start = i;
        let mut body = Vec::new();
        i += 1;
        while i < lines.len() && !lines[i].starts_with("```") {
            body.push(lines[i].to_owned());
            i += 1;
        }
        out.push(Block {
            lang,
            at: format!("{file}:{}", start + 1),
            body,
            marker,
        });
        i += 1;
    }
    out
}

/// `<!-- readme-test: a=1 b="two words" flag -->` → {a: 1, b: two words, flag: ""}.
fn parse_marker(line: &str) -> Option<BTreeMap<String, String>> {
    let inner = line
        .trim()
        .strip_prefix("<!-- readme-test:")?
        .strip_suffix("-->")?;
    let mut map = BTreeMap::new();
    let mut chars = inner.trim().chars().peekable();
    loop {
        while chars.peek().is_some_and(|c| c.is_whitespace()) {
            chars.next();
        }
        let mut key = String::new();
        while let Some(&c) = chars.peek() {
            if c == '=' || c.is_whitespace() {
                break;
            }
            key.push(c);
            chars.next();
        }
        if key.is_empty() {
            break;
        }
        let mut value = String::new();
        if chars.peek() == Some(&'=') {
            chars.next();
            if chars.peek() == Some(&'"') {
                chars.next();
                for c in chars.by_ref() {
                    if c == '"' {
                        break;
                    }
                    value.push(c);
                }
            } else {
                while let Some(&c) = chars.peek() {
                    if c.is_whitespace() {
                        break;
                    }
                    value.push(c);
                    chars.next();
                }
            }
        }
        map.insert(key, value);
    }
    Some(map)
}

/// One command of a shell block.
#[derive(Debug, Clone)]
struct Cmd {
    /// As README writes it (continuations joined).
    text: String,
    /// Labelled `Terminal 1`: runs in the background.
    background: bool,
}

fn commands(body: &[String]) -> Vec<Cmd> {
    let mut out = Vec::new();
    let mut previous_comment = String::new();
    let mut pending = String::new();
    for raw in body {
        let line = raw.trim();
        if pending.is_empty() && (line.is_empty() || line.starts_with('#')) {
            previous_comment = line.to_owned();
            continue;
        }
        if let Some(head) = line.strip_suffix('\\') {
            pending.push_str(head.trim_end());
            pending.push(' ');
            continue;
        }
        pending.push_str(line);
        let text = std::mem::take(&mut pending);
        let background =
            text.contains("# Terminal 1") || previous_comment.starts_with("# Terminal 1");
        out.push(Cmd { text, background });
        previous_comment.clear();
    }
    out
}

/// The docs' `cargo run --release -p … --` spellings of the binaries, as the binaries.
fn substitute(command: &str) -> String {
    const FORMS: [(&str, &str); 3] = [
        (
            "cargo run --release -p vibroplant-cli --bin vibroplant-drive --",
            "vibroplant-drive",
        ),
        (
            "cargo run --release -p vibroplant-cli --bin vibroplant-monitor --",
            "vibroplant-monitor",
        ),
        ("cargo run --release -p vibroplant-cli --", "vibroplant"),
    ];
    let mut s = command.to_owned();
    for (form, binary) in FORMS {
        s = s.replace(form, binary);
    }
    s
}

/// Does this command (substituted) run cargo? In a scratch directory that would build
/// the workspace again, outside this build: a block must spell a binary as one of
/// [`substitute`]'s forms, or be marked `skip` with who runs it.
fn runs_cargo(command: &str) -> bool {
    words(command).first() == Some(&"cargo")
}

/// The words of a command up to its comment.
fn words(command: &str) -> Vec<&str> {
    command
        .split(" #")
        .next()
        .unwrap_or("")
        .split_whitespace()
        .collect()
}

/// Does this command run until Ctrl-C?
fn runs_until_stopped(command: &str) -> bool {
    let w = words(command);
    let has = |flag: &str| {
        w.iter()
            .any(|x| *x == flag || x.starts_with(&format!("{flag}=")))
    };
    match w.first().copied() {
        Some("vibroplant") => {
            (w.len() == 1 || w[1] == "serve" || w[1].starts_with("--")) && !has("--duration")
        }
        Some("vibroplant-drive") => !has("--duration"),
        Some("vibroplant-monitor") => !has("--once") && !has("--duration"),
        Some(p) if p.ends_with("python") => {
            w.iter().any(|x| x.starts_with("python/examples/")) && !has("--duration")
        }
        _ => false,
    }
}

/// Every number as `#`; `controllers` as `controller`; the drive's `flags …` list (the
/// non-zero flag counts: which flags occur depends on the load) as `flags …`.
fn normalise(line: &str) -> String {
    let mut line = line.trim_end().replace("controllers", "controller");
    if let Some(at) = line.rfind("  flags ").or_else(|| line.rfind("  flags: ")) {
        line.truncate(at);
        line.push_str("  flags …");
    }
    let chars: Vec<char> = line.chars().collect();
    let mut out = String::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let sign_start = (c == '-' || c == '+')
            && chars.get(i + 1).is_some_and(char::is_ascii_digit)
            && (i == 0 || !chars[i - 1].is_alphanumeric());
        if c.is_ascii_digit() || sign_start {
            i += 1;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            if i + 1 < chars.len() && chars[i] == '.' && chars[i + 1].is_ascii_digit() {
                i += 1;
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            if i + 1 < chars.len()
                && (chars[i] == 'e' || chars[i] == 'E')
                && (chars[i + 1].is_ascii_digit()
                    || (matches!(chars[i + 1], '-' | '+')
                        && chars.get(i + 2).is_some_and(char::is_ascii_digit)))
            {
                i += 2;
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            out.push('#');
        } else {
            // Numbers are padded to their width: runs of spaces count as one.
            if !(c == ' ' && out.ends_with(' ')) {
                out.push(c);
            }
            i += 1;
        }
    }
    out
}

/// Lines only a loaded machine prints.
fn load_dependent(line: &str) -> bool {
    line.contains(": overrun: tick")
        || line.contains("OVERLOAD")
        || line.contains("more overruns in the last")
        || line.contains("more overloads in the last")
        || line.contains("expect overruns")
        // Input loss and recovery: a controller starved of CPU trips the watchdog's
        // timeout, and whether the timeout or the departure check sees a controller
        // leave first is a race.
        || line.contains(": input: lost at tick")
        || line.contains(": input: recovered at tick")
        || line.contains("more input losses in the last")
        || line.contains("more input recoveries in the last")
        // The Python example's settling line: printed once settled, which a starved
        // controller may not reach within the run.
        || line.contains("  settled within ")
}

fn pattern_lines(text: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for line in text.lines().filter(|l| !load_dependent(l)) {
        let n = normalise(line);
        if out.last() != Some(&n) {
            out.push(n);
        }
    }
    out
}

/// `None` if `actual` has the shape of `expected`, else a description.
fn pattern_mismatch(expected: &str, actual: &str) -> Option<String> {
    let e = pattern_lines(expected);
    let a = pattern_lines(actual);
    if e == a {
        return None;
    }
    let mut msg = String::from("normalised lines differ (README | real):\n");
    for i in 0..e.len().max(a.len()) {
        let l = e.get(i).map_or("<none>", String::as_str);
        let r = a.get(i).map_or("<none>", String::as_str);
        let mark = if l == r { "  " } else { "!!" };
        let _ = writeln!(msg, "{mark} {l}\n   {r}");
    }
    Some(msg)
}

/// The scratch working directory of one block, with its own iceoryx2 domain.
#[derive(Debug)]
struct Scratch {
    dir: PathBuf,
    /// The block's vibroplant domain (`VIBROPLANT_DOMAIN`) and its root
    /// (`VIBROPLANT_DOMAIN_ROOT`).
    domain: String,
    root: PathBuf,
    file_prefix: String,
    logs: PathBuf,
}

static SCRATCH: AtomicUsize = AtomicUsize::new(0);

impl Scratch {
    fn new(repo: &Path, venv: Option<&Path>) -> Self {
        let tag = format!(
            "{}x{}",
            std::process::id(),
            SCRATCH.fetch_add(1, Ordering::Relaxed)
        );
        let tmp = std::env::temp_dir();
        let dir = tmp.join(format!("vibroplant-readme-{tag}"));
        let root = tmp.join(format!("vibroplant-readme-{tag}-iox2"));
        let logs = tmp.join(format!("vibroplant-readme-{tag}-logs"));
        // Letters, digits and `-` only: a vibroplant domain name.
        let domain = format!("vprd{tag}");
        let file_prefix = format!("iox2_{domain}_");
        for d in [&dir, &root, &logs] {
            let _ = fs::remove_dir_all(d);
            fs::create_dir_all(d).expect("scratch dir");
        }
        for entry in fs::read_dir(repo).expect("repo").flatten() {
            let name = entry.file_name();
            if matches!(name.to_str(), Some("target" | ".git" | "config" | ".venv")) {
                continue;
            }
            std::os::unix::fs::symlink(entry.path(), dir.join(&name)).expect("link");
        }
        if let Some(venv) = venv {
            std::os::unix::fs::symlink(venv, dir.join(".venv")).expect("link venv");
        }
        Self {
            dir,
            domain,
            root,
            file_prefix,
            logs,
        }
    }

    fn shm_files(&self) -> Vec<String> {
        fs::read_dir("/dev/shm")
            .map(|entries| {
                entries
                    .flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|name| name.starts_with(&self.file_prefix))
                    .collect()
            })
            .unwrap_or_default()
    }

    /// Waits for the block's processes to release their shared memory. The domain's
    /// `…global_mgmt` file outlives every node by design (the default domain keeps its
    /// own too); [`Drop`] removes it with the domain.
    fn residue(&self) -> Vec<String> {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let mut left = self.shm_files();
            left.retain(|name| !name.ends_with(".global_mgmt"));
            if left.is_empty() || Instant::now() >= deadline {
                return left;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        for name in self.shm_files() {
            let _ = fs::remove_file(Path::new("/dev/shm").join(name));
        }
        for d in [&self.dir, &self.root, &self.logs] {
            let _ = fs::remove_dir_all(d);
        }
    }
}

/// A started command: its process group and its output file.
#[derive(Debug)]
struct Running {
    text: String,
    child: Child,
    out: PathBuf,
    stopped: bool,
    /// The block's domain name and root, shown as the default domain's.
    domain: (String, PathBuf),
}

impl Running {
    /// What it printed so far, the block's domain shown as the default one.
    fn output(&self) -> String {
        let raw = fs::read_to_string(&self.out).unwrap_or_default();
        let (name, root) = &self.domain;
        let root = root.display().to_string();
        raw.replace(&format!("{root}/"), DEFAULT_ROOT)
            .replace(&root, DEFAULT_ROOT)
            .replace(name.as_str(), "vibroplant")
    }

    fn interrupt(&mut self) {
        // SAFETY: signals our own child's process group.
        unsafe {
            libc::killpg(self.child.id() as libc::pid_t, libc::SIGINT);
        }
        self.stopped = true;
    }

    fn wait_within(&mut self, limit: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + limit;
        loop {
            if let Some(status) = self.child.try_wait().expect("try_wait") {
                return Some(status);
            }
            if Instant::now() >= deadline {
                return None;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Waits; `Err` with the output if it does not end, or ends other than 0.
    fn finish(&mut self, limit: Duration) -> Result<String, String> {
        self.finish_with(limit, 0)
    }

    /// Waits; `Err` with the output if it does not end, or ends other than `code`.
    fn finish_with(&mut self, limit: Duration, code: i32) -> Result<String, String> {
        match self.wait_within(limit) {
            Some(status) if status.code() == Some(code) => Ok(self.output()),
            Some(status) => Err(format!(
                "`{}` exited with {status}{}:\n{}",
                self.text,
                if self.stopped { " after SIGINT" } else { "" },
                self.output()
            )),
            None => {
                self.kill();
                Err(format!(
                    "`{}` did not end within {limit:?}{}:\n{}",
                    self.text,
                    if self.stopped { " of SIGINT" } else { "" },
                    self.output()
                ))
            }
        }
    }

    fn kill(&mut self) {
        // SAFETY: as in `interrupt`.
        unsafe {
            libc::killpg(self.child.id() as libc::pid_t, libc::SIGKILL);
        }
        let _ = self.child.wait();
    }
}

impl Drop for Running {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            self.kill();
        }
    }
}

/// Where the binaries of this build are, and what they run with.
#[derive(Debug)]
struct Harness {
    repo: PathBuf,
    path: String,
    venv: Option<PathBuf>,
    capture: Option<PathBuf>,
    started: usize,
}

impl Harness {
    fn new() -> Self {
        let bin = support::bin();
        support::drive_bin();
        support::monitor_bin();
        let bin_dir = bin.parent().expect("bin dir").to_path_buf();
        let path = format!(
            "{}:{}",
            bin_dir.display(),
            std::env::var("PATH").unwrap_or_default()
        );
        let venv = std::env::var_os("VIBROPLANT_README_VENV").map(PathBuf::from);
        let capture = std::env::var_os("VIBROPLANT_README_CAPTURE").map(PathBuf::from);
        if let Some(dir) = &capture {
            fs::create_dir_all(dir).expect("capture dir");
        }
        Self {
            repo: PathBuf::from(env!("CARGO_MANIFEST_DIR")),
            path,
            venv,
            capture,
            started: 0,
        }
    }

    fn start(&mut self, scratch: &Scratch, text: &str) -> Running {
        self.started += 1;
        let out = scratch.logs.join(format!("{}.out", self.started));
        let file = fs::File::create(&out).expect("output file");
        let child = Command::new("bash")
            .arg("-c")
            .arg(substitute(text))
            .current_dir(&scratch.dir)
            .env("PATH", &self.path)
            .env("VIBROPLANT_DOMAIN", &scratch.domain)
            .env("VIBROPLANT_DOMAIN_ROOT", &scratch.root)
            .stdin(Stdio::null())
            .stdout(file.try_clone().expect("dup"))
            .stderr(file)
            .process_group(0)
            .spawn()
            .expect("spawn bash");
        Running {
            text: text.to_owned(),
            child,
            out,
            stopped: false,
            domain: (scratch.domain.clone(), scratch.root.clone()),
        }
    }

    /// Runs one command to its end (interrupting it if it runs until Ctrl-C).
    fn run(
        &mut self,
        scratch: &Scratch,
        text: &str,
        interrupt_after: f64,
    ) -> Result<String, String> {
        let mut running = self.start(scratch, text);
        if runs_until_stopped(&substitute(text)) {
            if let Some(status) = running.wait_within(Duration::from_secs_f64(interrupt_after)) {
                return Err(format!(
                    "`{text}` should run until Ctrl-C but ended with {status}:\n{}",
                    running.output()
                ));
            }
            running.interrupt();
            running.finish(STOPS_WITHIN)
        } else {
            running.finish(ENDS_WITHIN)
        }
    }

    fn save(&self, name: &str, output: &str) {
        if let Some(dir) = &self.capture {
            fs::write(dir.join(name), output).expect("capture");
        }
    }
}

/// Outputs of the commands of named blocks: (command, output).
type Outputs = BTreeMap<String, Vec<(String, String)>>;

#[derive(Debug, Default)]
struct Tally {
    blocks_run: usize,
    commands_run: usize,
    skipped: Vec<String>,
    checked_exact: usize,
    checked_pattern: usize,
    unchecked_text: Vec<String>,
    failures: Vec<String>,
}

/// The quick start's test command: what README tells users to run, and `.ci/run` runs.
const TEST_COMMAND: &str = "cargo test --workspace --no-fail-fast";

/// What `.ci/run` may run [`TEST_COMMAND`] under: the CPU hog (a loaded machine)
/// changes the load, not the command.
const CI_WRAPPER: &str = ".ci/with-cpu-hog";

/// For a block marked `skip-test-command`: the block shows [`TEST_COMMAND`] and
/// `.ci/run` runs exactly it (a line of its own, alone or under [`CI_WRAPPER`]), so CI
/// runs what README tells users to.
fn check_test_command(h: &Harness, block: &Block) -> Result<(), String> {
    if !commands(&block.body).iter().any(|c| c.text == TEST_COMMAND) {
        return Err(format!(
            "marked skip-test-command but `{TEST_COMMAND}` is not in the block"
        ));
    }
    let ci = fs::read_to_string(h.repo.join(".ci/run")).map_err(|e| format!(".ci/run: {e}"))?;
    let runs_it = |line: &str| {
        let line = line.trim();
        line == TEST_COMMAND
            || line.strip_prefix(CI_WRAPPER).map(str::trim_start) == Some(TEST_COMMAND)
    };
    if !ci.lines().any(runs_it) {
        return Err(format!(
            ".ci/run does not run `{TEST_COMMAND}` (a line of its own, alone or after `{CI_WRAPPER}`)"
        ));
    }
    Ok(())
}

/// Runs a shell block; the outputs of its commands.
fn run_sh(
    h: &mut Harness,
    block: &Block,
    tally: &mut Tally,
) -> Result<Vec<(String, String)>, String> {
    let interrupt_after = block
        .marker
        .get("interrupt-after")
        .map_or(DEFAULT_INTERRUPT_AFTER_S, |s| {
            s.parse().expect("interrupt-after")
        });
    let python = block.marker.contains_key("python");
    let scratch = Scratch::new(&h.repo, h.venv.as_deref().filter(|_| python));
    let mut background: Vec<Running> = Vec::new();
    let mut outputs = Vec::new();
    let mut result = Ok(());
    let skip_test_command = block.marker.contains_key("skip-test-command");
    if skip_test_command {
        check_test_command(h, block)?;
    }
    for cmd in commands(&block.body) {
        let skipped = block
            .marker
            .get("skip-cmd")
            .is_some_and(|prefix| cmd.text.starts_with(prefix.as_str()))
            || (skip_test_command && cmd.text == TEST_COMMAND);
        if skipped {
            tally.skipped.push(format!(
                "{} command `{}`: {}",
                block.at,
                cmd.text,
                block.marker.get("reason").map_or("", String::as_str)
            ));
            continue;
        }
        if python && cmd.text.starts_with("python3 -m venv .venv") {
            println!(
                "{}: `{}` is python/ci.sh's venv ($VIBROPLANT_README_VENV), linked as .venv",
                block.at, cmd.text
            );
            continue;
        }
        if runs_cargo(&substitute(&cmd.text)) {
            result = Err(format!(
                "`{}` runs cargo, which is not one of the binaries this test puts on PATH \
                 (the forms of `substitute` in tests/vibroplant/readme.rs): spell the binary, or mark the \
                 block `skip` naming who runs it",
                cmd.text
            ));
            break;
        }
        tally.commands_run += 1;
        println!("{}: $ {}", block.at, cmd.text);
        if cmd.background {
            let running = h.start(&scratch, &cmd.text);
            background.push(running);
            let r = background.last_mut().expect("just pushed");
            // Ready once it has said something (the server's banner comes after its
            // services exist).
            let deadline = Instant::now() + ENDS_WITHIN;
            while !r.output().contains('\n') {
                if let Some(status) = r.child.try_wait().expect("try_wait") {
                    result = Err(format!(
                        "`{}` (Terminal 1) ended at once with {status}:\n{}",
                        r.text,
                        r.output()
                    ));
                    break;
                }
                if Instant::now() >= deadline {
                    result = Err(format!("`{}` (Terminal 1) printed nothing", r.text));
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            if result.is_err() {
                break;
            }
            continue;
        }
        match h.run(&scratch, &cmd.text, interrupt_after) {
            Ok(out) => outputs.push((cmd.text.clone(), out)),
            Err(e) => {
                result = Err(e);
                break;
            }
        }
    }
    if !background.is_empty() {
        std::thread::sleep(SETTLE);
    }
    for r in &mut background {
        if r.child.try_wait().expect("try_wait").is_none() {
            r.interrupt();
        }
    }
    for r in &mut background {
        match r.finish(STOPS_WITHIN) {
            Ok(out) => outputs.push((r.text.clone(), out)),
            Err(e) if result.is_ok() => result = Err(e),
            Err(e) => eprintln!("also: {e}"),
        }
    }
    drop(background);
    let left = scratch.residue();
    if result.is_ok() && !left.is_empty() {
        result = Err(format!("left in /dev/shm: {left:?}"));
    }
    result.map(|()| outputs)
}

/// Checks an `exact` text block: `$ CMD` lines and their output.
fn check_exact(h: &mut Harness, block: &Block) -> Result<(), String> {
    let scratch = Scratch::new(&h.repo, None);
    let mut pairs: Vec<(String, Vec<String>)> = Vec::new();
    for line in &block.body {
        if let Some(cmd) = line.strip_prefix("$ ") {
            pairs.push((cmd.to_owned(), Vec::new()));
        } else if let Some((_, expected)) = pairs.last_mut() {
            expected.push(line.clone());
        }
    }
    for (cmd, mut expected) in pairs {
        while expected.last().is_some_and(|l| l.trim().is_empty()) {
            expected.pop();
        }
        let out = h.run(&scratch, &cmd, DEFAULT_INTERRUPT_AFTER_S)?;
        h.save(&capture_name("exact", &block.at), &out);
        let actual: Vec<&str> = out.trim_end().lines().collect();
        if actual != expected {
            return Err(format!(
                "`{cmd}`: README shows\n{}\nreal output\n{}",
                expected.join("\n"),
                actual.join("\n")
            ));
        }
    }
    Ok(())
}

fn check_pattern(h: &mut Harness, block: &Block, outputs: &Outputs) -> Result<bool, String> {
    let expected = block.body.join("\n");
    let actual = if let Some(cmd) = block.marker.get("run") {
        let scratch = Scratch::new(&h.repo, None);
        let exit = block
            .marker
            .get("exit")
            .map_or(0, |e| e.parse().expect("exit"));
        let mut running = h.start(&scratch, cmd);
        let out = running.finish_with(ENDS_WITHIN, exit)?;
        drop(running);
        if let left @ [_, ..] = scratch.residue().as_slice() {
            return Err(format!("left in /dev/shm: {left:?}"));
        }
        out
    } else {
        let of = block.marker.get("of").expect("pattern needs run= or of=");
        let Some(outs) = outputs.get(of) else {
            return Ok(false); // its block was skipped (counted there)
        };
        let want = block.marker.get("cmd").map_or("", String::as_str);
        outs.iter()
            .find(|(c, _)| c.contains(want))
            .map(|(_, o)| o.clone())
            .ok_or_else(|| format!("block {of} has no command containing {want:?}"))?
    };
    h.save(&capture_name("pattern", &block.at), &actual);
    match pattern_mismatch(&expected, &actual) {
        None => Ok(true),
        Some(m) => Err(format!("{m}\nreal output:\n{actual}")),
    }
}

/// `KIND-FILE-LINE.txt` for the captured output of the block at `at` (`FILE:LINE`).
fn capture_name(kind: &str, at: &str) -> String {
    format!("{kind}-{}.txt", at.replace(['/', ':'], "-"))
}

/// The markdown files whose blocks run, repository-relative: README.md, every page of
/// `docs/`, and every crate's README (`*/README.md`), each list sorted.
fn documents(repo: &Path) -> Vec<String> {
    let mut docs: Vec<String> = fs::read_dir(repo.join("docs"))
        .expect("docs/")
        .flatten()
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|name| name.ends_with(".md"))
        .map(|name| format!("docs/{name}"))
        .collect();
    docs.sort();
    let mut crates: Vec<String> = fs::read_dir(repo)
        .expect("repository")
        .flatten()
        .filter(|e| e.path().is_dir())
        .filter_map(|e| e.file_name().into_string().ok())
        .filter(|dir| !dir.starts_with('.') && dir != "target")
        .map(|dir| format!("{dir}/README.md"))
        .filter(|readme| repo.join(readme).is_file())
        .collect();
    crates.sort();
    std::iter::once("README.md".to_owned())
        .chain(docs)
        .chain(crates)
        .collect()
}

#[test]
fn every_readme_block_runs_as_written_and_shows_what_readme_says() {
    let _serial = support::serial();
    let mut h = Harness::new();
    let started = Instant::now();
    let files = documents(&h.repo);
    let mut tally = Tally::default();
    // python/ci.sh runs only the Python blocks (the rest ran in `cargo test`).
    let only_python = std::env::var("VIBROPLANT_README_ONLY").is_ok_and(|v| v == "python");
    let mut not_this_run = 0;
    let mut per_file = Vec::new();
    for file in &files {
        let text = fs::read_to_string(h.repo.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        let found = blocks(file, &text);
        per_file.push(format!(
            "{file}: {} shell, {} text",
            found.iter().filter(|b| b.lang == Lang::Sh).count(),
            found.iter().filter(|b| b.lang == Lang::Text).count()
        ));
        // `of=NAME` refers to a block of the same file.
        let mut outputs: Outputs = BTreeMap::new();
        for block in found {
            let here = block.at.clone();
            let python_block = block.marker.contains_key("python")
                || block
                    .marker
                    .get("of")
                    .is_some_and(|id| id.starts_with("python"));
            if only_python && !python_block {
                not_this_run += usize::from(matches!(block.lang, Lang::Sh | Lang::Text));
                continue;
            }
            match &block.lang {
                Lang::Sh => {
                    if let Some(reason) = block.marker.get("skip") {
                        tally.skipped.push(format!("{here} block: {reason}"));
                        continue;
                    }
                    if block.marker.contains_key("python") && h.venv.is_none() {
                        tally.skipped.push(format!(
                            "{here} block: needs the Python venv; `bash python/ci.sh` runs it (VIBROPLANT_README_VENV)"
                        ));
                        continue;
                    }
                    match run_sh(&mut h, &block, &mut tally) {
                        Ok(outs) => {
                            tally.blocks_run += 1;
                            if let Some(id) = block.marker.get("id") {
                                outputs.insert(id.clone(), outs);
                            }
                        }
                        Err(e) => tally.failures.push(format!("{here}: {e}")),
                    }
                }
                Lang::Text if block.marker.contains_key("exact") => {
                    match check_exact(&mut h, &block) {
                        Ok(()) => tally.checked_exact += 1,
                        Err(e) => tally.failures.push(format!("{here}: {e}")),
                    }
                }
                Lang::Text if block.marker.contains_key("pattern") => {
                    match check_pattern(&mut h, &block, &outputs) {
                        Ok(true) => tally.checked_pattern += 1,
                        Ok(false) => tally.skipped.push(format!(
                            "{here} what-you'll-see: its block ({}) was skipped",
                            block.marker["of"]
                        )),
                        Err(e) => tally.failures.push(format!("{here}: {e}")),
                    }
                }
                Lang::Text => tally.unchecked_text.push(format!(
                    "{here}: {}",
                    block.body.first().map_or("", String::as_str)
                )),
                Lang::Other(_) => {}
            }
        }
    }
    println!("README test: {} files:", files.len());
    for f in &per_file {
        println!("  {f}");
    }
    println!(
        "README test: {} shell blocks run ({} commands); {} skipped:",
        tally.blocks_run,
        tally.commands_run,
        tally.skipped.len()
    );
    for s in &tally.skipped {
        println!("  skipped {s}");
    }
    println!(
        "README test: what-you'll-see blocks checked: {} exact, {} by pattern; text blocks not checked (illustrations): {}",
        tally.checked_exact,
        tally.checked_pattern,
        tally.unchecked_text.len()
    );
    for s in &tally.unchecked_text {
        println!("  illustration {s}");
    }
    if only_python {
        println!(
            "README test: VIBROPLANT_README_ONLY=python: {not_this_run} other blocks left to `cargo test --test vibroplant readme::`"
        );
    }
    println!("README test: {:.1} s", started.elapsed().as_secs_f64());
    assert!(
        tally.failures.is_empty(),
        "{} block(s) fail:\n\n{}",
        tally.failures.len(),
        tally.failures.join("\n\n")
    );
}

#[test]
fn the_documents_are_readme_every_docs_page_and_every_crate_readme() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let files = documents(repo);
    assert_eq!(files.first().map(String::as_str), Some("README.md"));
    for expected in [
        "docs/server.md",
        "docs/architecture.md",
        "bridge/README.md",
        "python/README.md",
    ] {
        assert!(
            files.iter().any(|f| f == expected),
            "{expected} not in {files:?}"
        );
    }
    // No page is listed twice, and every listed file exists.
    let mut unique = files.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), files.len(), "{files:?}");
    assert!(files.iter().all(|f| repo.join(f).is_file()), "{files:?}");
}

#[test]
fn pattern_comparison_ignores_numbers_and_load_lines_but_not_keys() {
    let readme = "vibroplant serve: overrun: tick 1000 started 162.9 µs late\n\
                  t=1.041 s  tray 1.937 mm | overruns 267 | inputs: 0 controllers\n\
                  t=2.041 s  tray 1.909 mm | overruns 1075 | inputs: 0 controllers\n\
                  vibroplant serve: stopped by SIGINT";
    let real = "t=1.000 s  tray 0.5 mm | overruns 0 | inputs: 1 controller\n\
                vibroplant serve: stopped by SIGINT\n";
    assert_eq!(pattern_mismatch(readme, real), None);
    let renamed = "t=1.000 s  tray 0.5 mm | overrun 0 | inputs: 1 controller\n\
                   vibroplant serve: stopped by SIGINT\n";
    assert!(pattern_mismatch(readme, renamed).is_some());
    assert_eq!(normalise("p99.9=-1.5e-3 µs x86"), "p#=# µs x#");
    assert_eq!(normalise("force   -455.2 N"), normalise("force    +45.3 N"));
    assert_eq!(
        normalise("t 1.0 s  flags stale 3, overrun 2"),
        "t # s flags …"
    );
}

#[test]
fn commands_that_run_until_ctrl_c_are_recognised() {
    for (cmd, until_stopped) in [
        ("vibroplant serve", true),
        ("vibroplant", true),
        ("vibroplant serve --duration 3", false),
        ("vibroplant simulate --csv x.csv", false),
        ("vibroplant-drive amplitude --target-mm 0.7", true),
        ("vibroplant-drive sine --duration 2", false),
        ("vibroplant-monitor --once --json", false),
        (
            ".venv/bin/python python/examples/amplitude_control.py",
            true,
        ),
        (".venv/bin/python -m vibroplant.ctl status", false),
    ] {
        assert_eq!(runs_until_stopped(cmd), until_stopped, "{cmd}");
    }
    assert_eq!(
        substitute("cargo run --release -p vibroplant-cli -- serve --set a=b"),
        "vibroplant serve --set a=b"
    );
    assert_eq!(
        substitute("cargo run --release -p vibroplant-cli --bin vibroplant-drive -- sine"),
        "vibroplant-drive sine"
    );
    assert_eq!(
        substitute("cargo run --release -p vibroplant-cli --bin vibroplant-monitor -- --once"),
        "vibroplant-monitor --once"
    );
    // Any other cargo command is not one of the binaries: run_sh refuses it.
    assert!(runs_cargo(&substitute(
        "cargo run --release -p vibroplant-server -- serve"
    )));
    assert!(!runs_cargo("vibroplant serve # cargo"));
    let cmds = commands(&[
        "# Terminal 1: the server".to_owned(),
        "vibroplant serve".to_owned(),
        "vibroplant-drive sine \\".to_owned(),
        "    --duration 1".to_owned(),
    ]);
    assert!(cmds[0].background && !cmds[1].background);
    assert_eq!(cmds[1].text, "vibroplant-drive sine --duration 1");
}
