//! The committed header is what cbindgen generates from the source today, and it compiles as C and C++.
//!
//! The generator (`tools/capi/header`, a crate outside the workspace so cbindgen stays out of the shipped
//! dependency tree) is built with its committed lockfile into `target/capi-header/` the first time (about a
//! minute of CPU on a cold target directory), then reused.

mod support;

use std::process::Command;

use support::*;

#[test]
fn the_committed_header_is_what_cbindgen_generates_from_the_source() {
    let out = scratch("header").join("phasewise.h");
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let o = Command::new(&cargo)
        .args(["run", "--quiet", "--locked", "--manifest-path"])
        .arg(crate_dir().join("header/Cargo.toml"))
        .arg("--target-dir")
        .arg(target_dir().join("capi-header"))
        .arg("--")
        .arg(crate_dir())
        .arg(&out)
        // The generator is its own workspace; do not let this test's profile or flags leak into it.
        .env_remove("CARGO_TARGET_DIR")
        .env_remove("RUSTFLAGS")
        .output()
        .expect("cargo runs");
    assert!(
        o.status.success(),
        "the header generator failed:\n{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let generated = std::fs::read_to_string(&out).expect("the generator wrote the header");
    let committed = std::fs::read_to_string(crate_dir().join("include/phasewise.h")).expect("include/phasewise.h");
    if generated != committed {
        let line = generated.lines().zip(committed.lines()).position(|(a, b)| a != b).map(|i| i + 1);
        panic!(
            "tools/capi/include/phasewise.h is stale (first difference at line {}); regenerate it from the \
             repository root with\n  cargo run --manifest-path tools/capi/header/Cargo.toml -- tools/capi \
             tools/capi/include/phasewise.h\nand commit it",
            line.map_or("past the shorter file's end".to_string(), |l| l.to_string())
        );
    }
}

#[test]
fn the_header_compiles_as_strict_c99_c11_and_cxx() {
    let cc = cc();
    let dir = scratch("header-compile");
    let src = dir.join("include_only.c");
    std::fs::write(&src, "#include \"phasewise.h\"\nint main(void) { return pw_version() == 0; }\n").unwrap();
    for (std, lang) in [("-std=c99", "c"), ("-std=c11", "c"), ("-std=c++11", "c++")] {
        let o = Command::new(&cc)
            .args(["-fsyntax-only", "-Wall", "-Wextra", "-Werror", "-pedantic", std, "-x", lang])
            .arg("-I")
            .arg(crate_dir().join("include"))
            .arg(&src)
            .output()
            .expect("cc runs");
        assert!(o.status.success(), "the header does not compile with {std}:\n{}", String::from_utf8_lossy(&o.stderr));
    }
}
