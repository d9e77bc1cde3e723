//! The shared library needs nothing beyond the C runtime: its dynamic section names only glibc's own
//! libraries and the GCC unwinder (`libgcc_s`, which every glibc system has: the Rust standard library unwinds
//! panics through it, and the API catches every panic before it reaches C).

mod support;

use std::process::Command;

use support::*;

/// Shared objects a Rust cdylib may need on Linux: glibc's parts (libc, libm, and on glibc < 2.34 the
/// separate libpthread / libdl / librt / libutil), the dynamic loader, and the GCC unwinder.
const ALLOWED: &[&str] = &[
    "libc.so.6",
    "libm.so.6",
    "libpthread.so.0",
    "libdl.so.2",
    "librt.so.1",
    "libutil.so.1",
    "libgcc_s.so.1",
    "ld-linux-x86-64.so.2",
    "ld-linux-aarch64.so.1",
];

#[test]
#[cfg(target_os = "linux")]
fn the_shared_library_needs_only_the_c_runtime() {
    let lib = cdylib();
    let o = Command::new("readelf")
        .arg("-d")
        .arg(&lib)
        .output()
        .expect("readelf runs (binutils, which comes with the C compiler these tests need)");
    assert!(o.status.success(), "readelf -d {}: {}", lib.display(), String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    // Lines like ` 0x0000000000000001 (NEEDED)  Shared library: [libc.so.6]`.
    let needed: Vec<&str> = text
        .lines()
        .filter(|l| l.contains("(NEEDED)"))
        .filter_map(|l| l.split('[').nth(1)?.split(']').next())
        .collect();
    assert!(needed.contains(&"libc.so.6"), "the parse found libc among {needed:?}:\n{text}");
    let extra: Vec<&&str> = needed.iter().filter(|n| !ALLOWED.contains(n)).collect();
    assert!(extra.is_empty(), "{} needs libraries beyond the C runtime: {extra:?}", lib.display());
    println!("{}: NEEDED {needed:?}", lib.display());
}
