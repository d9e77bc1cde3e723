//! Loads every BVH under `<repo>/../shared/data` (skipped, with the reason printed, when that folder is
//! absent, as in a fresh clone). Files a built-in profile covers must fit it, agree with bvh_anim, survive
//! write -> read within 1e-3 of the file's unit, and mirror; the others must at least load.

use std::path::{Path, PathBuf};
use std::time::Instant;

use phasewise::motion::bvh::{self, CrossCheck};
use phasewise::motion::kinematics::{forward_all, mirror, resample};
use phasewise::motion::profile;
use rayon::prelude::*;

fn shared_data() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    p.is_dir().then_some(p)
}

fn bvh_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            bvh_files(&p, out);
        } else if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
}

/// Which built-in profile the shared data's README says each folder is.
fn expected_profile(path: &Path) -> Option<&'static str> {
    let s = path.to_string_lossy();
    if s.contains("/bandai_namco/") || s.contains("/bandai_namco_more/") {
        Some("bandai")
    } else if s.contains("/100style/") || s.contains("/100style_derived/") {
        Some("100style")
    } else if s.contains("/cmu_m21_zzzark/") {
        Some("cmu21")
    } else {
        None
    }
}

/// (frames, duration in s, detected profile, worst write/read joint error).
type Summary = (usize, f64, Option<String>, f64);

#[test]
fn every_shared_bvh_loads_and_covered_ones_round_trip() {
    let Some(root) = shared_data() else {
        println!("skipped: {}/../shared/data is absent (a fresh clone has no shared data)", env!("CARGO_MANIFEST_DIR"));
        return;
    };
    let mut files = Vec::new();
    bvh_files(&root, &mut files);
    assert!(!files.is_empty(), "no BVH under {}", root.display());
    let t0 = Instant::now();
    let results: Vec<(PathBuf, Result<Summary, String>)> = files
        .par_iter()
        .map(|path| {
            let r = (|| -> Result<Summary, String> {
                let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
                let (clip, check) = bvh::parse_checked(&bytes, "clip").map_err(|e| e.to_string())?;
                if check != CrossCheck::Agreed {
                    return Err(format!("bvh_anim cross-check: {check:?}"));
                }
                let detected = profile::detect(&clip.skeleton).map(|p| p.name);
                let want = expected_profile(path);
                if detected.as_deref() != want {
                    return Err(format!("profile detected {detected:?}, expected {want:?}"));
                }
                let mut err = 0.0;
                if let Some(name) = want {
                    let back = bvh::parse(bvh::to_string(&clip).as_bytes(), "back").map_err(|e| e.to_string())?;
                    let (_, a) = forward_all(&clip);
                    let (_, b) = forward_all(&back);
                    err = a.iter().zip(&b).map(|(x, y)| (x - y).norm()).fold(0.0, f64::max);
                    let m = mirror(&clip, &profile::builtin(name).unwrap()).map_err(|e| e.to_string())?;
                    if m.frames() != clip.frames() {
                        return Err("mirror changed the frame count".into());
                    }
                    let r = resample(&clip, 30.0);
                    if (r.duration() - clip.duration()).abs() > 0.5 / 30.0 + 1e-9 {
                        return Err("resampling changed the duration".into());
                    }
                }
                Ok((clip.frames(), clip.duration(), detected, err))
            })();
            (path.clone(), r)
        })
        .collect();
    let elapsed = t0.elapsed();
    let mut failures = Vec::new();
    let (mut frames, mut seconds, mut covered, mut worst) = (0usize, 0.0, 0usize, 0.0f64);
    for (path, r) in &results {
        match r {
            Ok((f, d, p, e)) => {
                frames += f;
                seconds += d;
                covered += p.is_some() as usize;
                worst = worst.max(*e);
            }
            Err(e) => failures.push(format!("{}: {e}", path.display())),
        }
    }
    println!(
        "{} files ({covered} covered by a built-in profile), {frames} frames, {:.1} min, worst write/read joint error {worst:.2e}, {:.1} s",
        results.len(),
        seconds / 60.0,
        elapsed.as_secs_f64()
    );
    assert!(failures.is_empty(), "{} failures:\n{}", failures.len(), failures.join("\n"));
    assert!(worst < 1e-3, "write/read error {worst}");
}
