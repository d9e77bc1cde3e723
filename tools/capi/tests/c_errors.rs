//! The C-side error-path tests (`tests/c/errors.c`), compiled with the system C compiler against the shared
//! library this build produced, and run: bad paths, damaged bundles (on disk and in memory), wrong skeletons,
//! unknown parts, non-finite numbers, too-small buffers, calls out of order, handles of the wrong kind.

mod support;

use support::*;

#[test]
fn c_error_paths_get_their_status_and_message() {
    let dir = scratch("c-errors");
    let exe = dir.join("errors");
    compile(&[crate_dir().join("tests/c/errors.c")], &exe, Link::Shared);
    // A tiny random-weight bundle for the dataset-2 sample clips' skeleton, and a copy with one byte of the
    // sampler's weights flipped (the manifest's digest must catch it).
    let clips = repo().join("assets/clips");
    let walk = phasewise::motion::bvh::load(&clips.join("dataset-2_walk_normal_013.bvh")).unwrap();
    let bundle = dir.join("bundle");
    phasewise::api::testing::tiny_bundle("bandai", &walk, 2, 5).unwrap().save(&bundle).unwrap();
    let damaged = dir.join("damaged");
    std::fs::create_dir_all(&damaged).unwrap();
    for f in std::fs::read_dir(&bundle).unwrap() {
        let f = f.unwrap().path();
        std::fs::copy(&f, damaged.join(f.file_name().unwrap())).unwrap();
    }
    let sampler = damaged.join("sampler.safetensors");
    let mut bytes = std::fs::read(&sampler).unwrap();
    let at = bytes.len() - 16;
    bytes[at] ^= 0x01;
    std::fs::write(&sampler, bytes).unwrap();
    let other_rig = repo().join("tests/fixtures/bvh/odd/base.bvh");
    let args = [&bundle, &damaged, &clips, &other_rig].map(|p| p.to_str().unwrap().to_string());
    let o = run(&exe, &args.each_ref().map(|s| s.as_str()), &repo());
    let (stdout, stderr) = (String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "errors.c failed ({}):\n{stdout}{stderr}", o.status);
    // The harness counts its checks; a run that checked nothing would be a broken test, not a pass.
    let summary = stdout.lines().last().unwrap_or("");
    let passed: usize = summary.split(' ').next().and_then(|n| n.parse().ok()).unwrap_or(0);
    assert!(summary.ends_with(" passed, 0 failed") && passed >= 100, "errors.c: {summary:?}\n{stderr}");
    println!("errors.c: {summary}");
}
