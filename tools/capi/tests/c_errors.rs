//! The C-side error-path tests (`tests/c/errors.c`), compiled with the system C compiler against the shared
//! library this build produced, and run.

mod support;

use support::*;

#[test]
fn c_error_paths_get_their_status_and_message() {
    let dir = scratch("c-errors");
    let exe = dir.join("errors");
    compile(&[crate_dir().join("tests/c/errors.c")], &exe, Link::Shared);
    let walk = repo().join("assets/clips/dataset-1_walk_normal_001.bvh");
    let o = run(&exe, &[walk.to_str().unwrap()], &repo());
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "errors.c failed ({}):\n{stdout}{stderr}", o.status);
    // The harness counts its checks; a run that checked nothing would be a broken test, not a pass.
    let summary = stdout.lines().last().unwrap_or("");
    let passed: usize = summary.split(' ').next().and_then(|n| n.parse().ok()).unwrap_or(0);
    assert!(summary.ends_with(" passed, 0 failed") && passed >= 10, "errors.c: {summary:?}\n{stderr}");
}
