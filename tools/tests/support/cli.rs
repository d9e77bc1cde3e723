//! Shared by `tests/cli_errors.rs` and `tests/infill_cli.rs` (included with `#[path]`; in a subfolder, so cargo
//! does not build it as a test of its own): running the `phasewise` binary and checking the contract every user
//! mistake must keep.

#![allow(dead_code)] // each test uses its own subset

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The `phasewise` binary cargo built for this test.
pub const BIN: &str = env!("CARGO_BIN_EXE_phasewise");

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Runs `phasewise` with `args` (no colour) and waits for it.
pub fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).env("NO_COLOR", "1").output().expect("the phasewise binary runs")
}

/// Captured output as text.
pub fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// A fresh folder under the target dir, one per tag, named after the test (`cli_errors-{tag}`) so the tests
/// that share this module never share a folder. A test's shared folders (built once per run) are left for the
/// next run to replace.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("{}-{tag}", env!("CARGO_CRATE_NAME")));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Names in a folder (to see that a failed command left no output or temporary file).
pub fn listing(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir).map_or_else(
        |_| BTreeSet::new(),
        |rd| rd.map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect(),
    )
}

/// Runs a mistake and checks the contract: non-zero exit, one `error: ` line on stderr containing `expect`
/// (case-insensitive), no panic, nothing new in `watch` (the output's folder), and `output` unchanged.
/// Returns the error line.
pub fn mistake(args: &[&str], expect: &str, watch: Option<&Path>, output: Option<&Path>) -> String {
    let before_dir = watch.map(listing);
    let before_out = output.and_then(|p| std::fs::read(p).ok());
    let o = run(args);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    let shown =
        format!("`phasewise {}`\nexit {:?}\nstdout: {stdout}\nstderr: {stderr}", args.join(" "), o.status.code());
    assert!(!o.status.success(), "a mistake exited 0: {shown}");
    assert!(o.status.code().is_some(), "killed by a signal (abort?): {shown}");
    assert!(!stderr.contains("panicked at") && !stdout.contains("panicked at"), "panic: {shown}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "exactly one stderr line: {shown}");
    assert!(lines[0].starts_with("error: "), "the line starts `error: `: {shown}");
    assert!(lines[0].to_lowercase().contains(&expect.to_lowercase()), "the message should mention {expect:?}: {shown}");
    if let (Some(dir), Some(before)) = (watch, before_dir) {
        assert_eq!(listing(dir), before, "a failed command left files behind: {shown}");
    }
    if let Some(p) = output {
        assert_eq!(std::fs::read(p).ok(), before_out, "a failed command changed {}: {shown}", p.display());
    }
    lines[0].to_string()
}
