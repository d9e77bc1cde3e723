//! Compiling and running C programs against the library this test build produced.
//!
//! Cargo builds the capi crate's `cdylib` and `staticlib` next to the test binaries (`target/<profile>/deps/`),
//! from the same source and profile as the `rlib` the Rust tests call, so a C program linked from there runs
//! exactly the code under test. The C compiler is the system's `cc` (CI has it); without it these tests fail
//! with a message saying so, they do not skip.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().expect("the repository root exists")
}

/// The capi crate's folder.
pub fn crate_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// `target/<profile>/deps`, where this test binary and the built libraries are.
pub fn deps_dir() -> PathBuf {
    std::env::current_exe().expect("the test binary's path").parent().expect("it is in a folder").to_path_buf()
}

/// The cargo target directory (`target/`).
pub fn target_dir() -> PathBuf {
    deps_dir().ancestors().nth(2).expect("target/<profile>/deps has a target/ above it").to_path_buf()
}

/// A fresh scratch folder for one test under `target/capi-tests/`.
pub fn scratch(name: &str) -> PathBuf {
    let d = target_dir().join("capi-tests").join(name);
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("create the scratch folder under target/");
    d
}

/// The shared library this build produced.
pub fn cdylib() -> PathBuf {
    let name = format!("{}phasewise_capi{}", std::env::consts::DLL_PREFIX, std::env::consts::DLL_SUFFIX);
    let p = deps_dir().join(&name);
    assert!(
        p.is_file(),
        "{} is missing: cargo builds the cdylib next to the test binaries when the capi crate's crate-type lists it",
        p.display()
    );
    p
}

/// The static library this build produced.
pub fn staticlib() -> PathBuf {
    let p = deps_dir().join("libphasewise_capi.a");
    assert!(p.is_file(), "{} is missing: the capi crate's crate-type lists staticlib", p.display());
    p
}

/// The C compiler, or a failure that says how to get one.
pub fn cc() -> String {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    match Command::new(&cc).arg("--version").output() {
        Ok(o) if o.status.success() => cc,
        Ok(o) => panic!(
            "the C compiler `{cc}` does not run (`{cc} --version`: {}); install gcc or clang, or set CC",
            o.status
        ),
        Err(e) => panic!(
            "no C compiler: `{cc}` cannot be run ({e}). These tests compile C programs against the library; install \
             one (Debian: apt-get install gcc) or set CC to it"
        ),
    }
}

/// How a C program links the library.
#[derive(Clone, Copy, Debug)]
pub enum Link {
    /// `-lphasewise_capi` against the shared library, found at run time through an rpath.
    Shared,
    /// The static archive, plus the system libraries the Rust standard library needs (what
    /// `rustc --print native-static-libs` lists on Linux with glibc).
    Static,
}

/// Compiles `sources` (C99, every warning an error) with the committed header into the executable `out`.
pub fn compile(sources: &[PathBuf], out: &Path, link: Link) {
    let cc = cc();
    let mut cmd = Command::new(&cc);
    cmd.args(["-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", "-pedantic"])
        .arg("-I")
        .arg(crate_dir().join("include"))
        .args(sources)
        .arg("-o")
        .arg(out);
    match link {
        Link::Shared => {
            let dir = deps_dir();
            cmd.arg("-L").arg(&dir).arg("-lphasewise_capi").arg(format!("-Wl,-rpath,{}", dir.display()));
        }
        Link::Static => {
            cmd.arg(staticlib()).args(["-lgcc_s", "-lutil", "-lrt", "-lpthread", "-lm", "-ldl", "-lc"]);
        }
    }
    cmd.arg("-lm");
    let o = cmd.output().unwrap_or_else(|e| panic!("run {cc}: {e}"));
    assert!(
        o.status.success(),
        "{cc} failed to build {}:\n{}{}",
        out.display(),
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Runs `exe` with `args` in `cwd`.
pub fn run(exe: &Path, args: &[&str], cwd: &Path) -> Output {
    // Cargo puts target/<profile> on LD_LIBRARY_PATH for tests, and that folder may hold an older copy of the
    // library from a `cargo build`; the search path would win over the program's rpath (deps/, this build).
    Command::new(exe)
        .args(args)
        .current_dir(cwd)
        .env_remove("LD_LIBRARY_PATH")
        .env_remove("DYLD_LIBRARY_PATH")
        .output()
        .unwrap_or_else(|e| panic!("run {}: {e}", exe.display()))
}

/// Runs `exe` and requires exit 0, returning its stdout.
pub fn run_ok(exe: &Path, args: &[&str], cwd: &Path) -> String {
    let o = run(exe, args, cwd);
    assert!(
        o.status.success(),
        "{} {args:?} failed ({}):\nstdout:\n{}\nstderr:\n{}",
        exe.display(),
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).expect("the C program prints UTF-8")
}
