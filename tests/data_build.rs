//! Dataset builds end to end: on a small folder made from the real fixtures (always runs), and on the real
//! Bandai data in ../shared/data (skipped with a printed reason when absent).

use nalgebra::Vector3;
use phasewise::data::build::{self, clip_frames, BuildOptions, Freshness};
use phasewise::data::features::{self, FrameLayout};
use phasewise::data::{CacheError, Dataset, Dtype, Settings, Split, WindowKind};
use phasewise::motion::bvh;
use phasewise::motion::profile::builtin;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

mod fixture_support;

use fixture_support::{fixture, slowed};

static DIRS: AtomicUsize = AtomicUsize::new(0);

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "phasewise-data-build-{}-{tag}-{}",
        std::process::id(),
        DIRS.fetch_add(1, Ordering::Relaxed)
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A small bandai-like folder:
///   dataset-1_walk_normal_001..009  (the walk fixture, slowed 2x..4x: 61..121 frames)
///   dataset-1_run_sad_001..002      (the run fixture, slowed 3x and 4x)
///   dataset-1_bow_happy_001         (walk, slowed 2.5x)
///   take_x.bvh + take_x.json        (labels only from the sidecar + cfg: content bow, style happy)
///   dataset-1_walk_normal_010       (the walk fixture as is: 31 frames, too short)
///   dataset-1_walk_old_001          (a CMU-skeleton file: wrong skeleton)
///   dataset-1_walk_old_002          (garbage: parse error)
fn make_folder(root: &Path) -> PathBuf {
    let d = root.join("dataset-1");
    std::fs::create_dir_all(d.join("cfg")).unwrap();
    for take in 1..=9u32 {
        let slow = 2.0 + 0.25 * (take - 1) as f64;
        bvh::write(
            &slowed("dataset-1_walk_normal_002.bvh", slow),
            &d.join(format!("dataset-1_walk_normal_{take:03}.bvh")),
        )
        .unwrap();
    }
    bvh::write(&slowed("dataset-1_run_normal_001.bvh", 3.0), &d.join("dataset-1_run_sad_001.bvh")).unwrap();
    bvh::write(&slowed("dataset-1_run_normal_001.bvh", 4.0), &d.join("dataset-1_run_sad_002.bvh")).unwrap();
    bvh::write(&slowed("dataset-1_walk_normal_002.bvh", 2.5), &d.join("dataset-1_bow_happy_001.bvh")).unwrap();
    bvh::write(&slowed("dataset-1_walk_normal_002.bvh", 3.5), &d.join("take_x.bvh")).unwrap();
    std::fs::write(d.join("take_x.json"), r#"{"content": 1, "style": 1}"#).unwrap();
    std::fs::write(d.join("cfg/content_label.txt"), "dataset-1_walk\ndataset-1_bow\n").unwrap();
    std::fs::write(d.join("cfg/style_label.txt"), "dataset-1_normal\ndataset-1_happy\n").unwrap();
    bvh::write(&fixture("dataset-1_walk_normal_002.bvh"), &d.join("dataset-1_walk_normal_010.bvh")).unwrap();
    std::fs::copy(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bvh/real/STRUTTING-2.bvh"),
        d.join("dataset-1_walk_old_001.bvh"),
    )
    .unwrap();
    std::fs::write(d.join("dataset-1_walk_old_002.bvh"), b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 \x00\xff garbage")
        .unwrap();
    d
}

fn options(folder: &Path) -> BuildOptions {
    BuildOptions {
        folders: vec![folder.to_path_buf()],
        profile: builtin("bandai").unwrap(),
        settings: Settings::default(),
    }
}

fn build_quiet(opts: &BuildOptions) -> Dataset {
    build::build(opts, &|_| {}).unwrap_or_else(|e| panic!("{e}"))
}

fn clip_named<'a>(ds: &'a Dataset, name: &str) -> (usize, &'a phasewise::data::ClipInfo) {
    ds.clips.iter().enumerate().find(|(_, c)| c.name == name).unwrap_or_else(|| panic!("no clip {name}"))
}

#[test]
fn build_reports_skips_and_cuts_windows_inside_their_clips() {
    let root = temp_dir("windows");
    let folder = make_folder(&root);
    let calls = AtomicUsize::new(0);
    let ds = build::build(&options(&folder), &|p| {
        assert!(p.done >= 1 && p.done <= p.total);
        calls.fetch_add(1, Ordering::Relaxed);
    })
    .unwrap();
    assert_eq!(calls.load(Ordering::Relaxed), 16, "one progress call per file");
    assert_eq!(ds.clips.len(), 13);
    let reason =
        |file: &str| ds.skipped.iter().find(|s| s.path.ends_with(file)).map(|s| s.reason.clone()).unwrap_or_default();
    assert!(
        reason("dataset-1_walk_normal_010.bvh").starts_with("too short: 31 frames"),
        "{}",
        reason("dataset-1_walk_normal_010.bvh")
    );
    assert!(
        reason("dataset-1_walk_old_001.bvh").starts_with("wrong skeleton"),
        "{}",
        reason("dataset-1_walk_old_001.bvh")
    );
    assert!(
        reason("dataset-1_walk_old_002.bvh").starts_with("parse error"),
        "{}",
        reason("dataset-1_walk_old_002.bvh")
    );
    let (_, side) = clip_named(&ds, "take_x");
    assert_eq!(
        (ds.contents[side.content].as_str(), ds.styles[side.style].as_str()),
        ("bow", "happy"),
        "labels from the sidecar"
    );

    // Each original sequence holds exactly its own clip's frames (so offsets do not bleed between clips).
    let profile = builtin("bandai").unwrap();
    for (i, s) in ds.sequences.iter().enumerate().filter(|(_, s)| !s.augmented()) {
        let clip = bvh::load(Path::new(&ds.clips[s.clip].path)).unwrap();
        let cf = clip_frames(&clip, &profile, &ds.settings).unwrap();
        assert_eq!(ds.frames(i).pos, &cf.pos[..], "sequence {i}");
        assert_eq!(ds.seq_contacts(i), &cf.contacts[..]);
    }
    assert_eq!(ds.sequences.iter().filter(|s| s.mirrored && s.time_scale.is_none()).count(), 13, "one mirror per clip");
    for kind in ds.settings.window_kinds() {
        let mut expect = 0;
        for (i, s) in ds.sequences.iter().enumerate() {
            let (len, step) = (kind.length(), kind.step(ds.settings.pae_step));
            let keep = !matches!(kind, WindowKind::Eval(_)) || !s.augmented();
            if keep && s.frames >= len {
                expect += (s.frames - len) / step + 1;
            }
            for w in ds.windows(kind).iter().filter(|w| w.seq as usize == i) {
                assert!(
                    w.len as usize == len && w.start + w.len <= s.frames as u32,
                    "{kind:?} {w:?} crosses sequence {i} of {}",
                    s.frames
                );
                assert!(keep, "{kind:?} window on an augmented sequence");
            }
        }
        assert_eq!(ds.windows(kind).len(), expect, "{kind:?}");
    }
    assert!(!ds.windows(WindowKind::Manifold).is_empty() && !ds.windows(WindowKind::Eval(40)).is_empty());
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn split_is_disjoint_by_source_clip_and_holds_out_a_style() {
    let root = temp_dir("split");
    let folder = make_folder(&root);
    let ds = build_quiet(&options(&folder));
    let test: BTreeSet<&str> = ds.clips.iter().filter(|c| c.split == Split::Test).map(|c| c.name.as_str()).collect();
    // walk/normal: 9 takes -> max(1, 9/8) = 1 test, the last take; run/sad: 2 -> take 2;
    // bow/happy: take_x (take 0) and _001 (take 1) -> _001.
    let expect: BTreeSet<&str> =
        ["dataset-1_walk_normal_009", "dataset-1_run_sad_002", "dataset-1_bow_happy_001"].into();
    assert_eq!(test, expect);
    let paths: BTreeSet<&str> = ds.clips.iter().map(|c| c.path.as_str()).collect();
    assert_eq!(paths.len(), ds.clips.len(), "no clip twice");
    for (i, s) in ds.sequences.iter().enumerate() {
        assert_eq!(ds.split_of(i), ds.clips[s.clip].split, "sequences follow their source clip");
    }
    for (st, name) in ds.styles.iter().enumerate() {
        assert!(ds.clips.iter().any(|c| c.style == st && c.split == Split::Train), "style {name} in train");
    }

    let mut opts = options(&folder);
    opts.settings.holdout_style = Some("sad".into());
    let held = build_quiet(&opts);
    for c in &held.clips {
        assert_eq!(c.split == Split::Unseen, held.styles[c.style] == "sad", "{}", c.name);
    }
    opts.settings.holdout_style = Some("nosuchstyle".into());
    let e = build::build(&opts, &|_| {}).unwrap_err();
    assert!(e.to_string().contains("styles found"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn statistics_come_from_the_train_split_only() {
    let root = temp_dir("stats");
    let folder = make_folder(&root);
    let opts = options(&folder);
    let before = build_quiet(&opts);
    let (ti, test_clip) = clip_named(&before, "dataset-1_walk_normal_009");
    assert_eq!(test_clip.split, Split::Test);

    // Replace the test clip's motion (the run, slowed 5x): its frames change, the statistics must not.
    bvh::write(&slowed("dataset-1_run_normal_001.bvh", 5.0), &folder.join("dataset-1_walk_normal_009.bvh")).unwrap();
    let after = build_quiet(&opts);
    let (ai, _) = clip_named(&after, "dataset-1_walk_normal_009");
    let seq_of = |ds: &Dataset, c: usize| ds.sequences.iter().position(|s| s.clip == c && !s.augmented()).unwrap();
    assert_ne!(
        before.frames(seq_of(&before, ti)).pos,
        after.frames(seq_of(&after, ai)).pos,
        "the test clip did change"
    );
    assert_eq!(before.frame_norm, after.frame_norm);
    assert_eq!(before.joint_norm, after.joint_norm);

    // Control: changing a train clip does move them.
    bvh::write(&slowed("dataset-1_run_normal_001.bvh", 5.0), &folder.join("dataset-1_walk_normal_001.bvh")).unwrap();
    let control = build_quiet(&opts);
    assert_ne!(after.frame_norm, control.frame_norm);
    assert_ne!(after.joint_norm, control.joint_norm);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn cache_round_trip_refuses_damage_and_detects_staleness() {
    let root = temp_dir("cache");
    let folder = make_folder(&root);
    let opts = options(&folder);
    let mut ds = build_quiet(&opts);
    ds.set_extra("phase.parts2.A", Dtype::F32, vec![0u8; 16]);
    let path = root.join("d.pwdata");
    ds.save(&path).unwrap();
    let back = Dataset::load(&path).unwrap();
    assert_eq!(back, ds, "load(save(ds)) == ds, later sections included");
    assert_eq!(back.summary(), ds.summary());

    let files = build::find_bvh_files(&opts.folders).unwrap();
    assert!(matches!(build::freshness(&path, &files, &opts).unwrap(), Freshness::Current(_)));
    assert!(matches!(build::freshness(&root.join("missing.pwdata"), &files, &opts).unwrap(), Freshness::Missing));
    let foreign = root.join("notes.txt");
    std::fs::write(&foreign, "not a cache").unwrap();
    assert!(matches!(build::freshness(&foreign, &files, &opts).unwrap(), Freshness::Foreign), "never overwritten");
    let mut other = options(&folder);
    other.settings.seed += 1;
    assert!(matches!(build::freshness(&path, &files, &other).unwrap(), Freshness::Stale(w) if w.contains("settings")));

    // Damage: truncation and a flipped byte are refused with the fix in the message, and seen as stale.
    let bytes = std::fs::read(&path).unwrap();
    let bad = root.join("bad.pwdata");
    for damage in 0..2 {
        let mut b = bytes.clone();
        if damage == 0 {
            b.truncate(b.len() - 100);
        } else {
            let at = b.len() / 2;
            b[at] ^= 1;
        }
        std::fs::write(&bad, &b).unwrap();
        let e = Dataset::load(&bad).unwrap_err();
        assert!(matches!(e, CacheError::Corrupt { .. }) && e.to_string().contains("phasewise data build"), "{e}");
        assert!(matches!(build::freshness(&bad, &files, &opts).unwrap(), Freshness::Stale(_)));
    }

    // Inputs: a changed file, then an added one.
    bvh::write(&slowed("dataset-1_walk_normal_002.bvh", 2.1), &folder.join("dataset-1_walk_normal_003.bvh")).unwrap();
    assert!(matches!(build::freshness(&path, &files, &opts).unwrap(), Freshness::Stale(w) if w.contains("input")));
    ds.save(&path).unwrap();
    bvh::write(&slowed("dataset-1_walk_normal_002.bvh", 2.0), &folder.join("dataset-1_walk_normal_011.bvh")).unwrap();
    let files2 = build::find_bvh_files(&opts.folders).unwrap();
    assert_eq!(files2.len(), files.len() + 1);
    assert!(matches!(build::freshness(&path, &files2, &opts).unwrap(), Freshness::Stale(_)));
    std::fs::remove_dir_all(&root).unwrap();
}

/// Reads `Frames:` from a BVH header (the independent count the real-data test compares with).
fn header_frames(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    let line = text.lines().find(|l| l.trim_start().starts_with("Frames:")).unwrap();
    line.split(':').nth(1).unwrap().trim().parse().unwrap()
}

#[test]
fn real_bandai_build_counts_are_plausible() {
    let data = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/bandai_namco");
    if !data.is_dir() {
        println!("skipped: {} is absent (a fresh clone has no ../shared)", data.display());
        return;
    }
    let opts = options(&data);
    let t0 = std::time::Instant::now();
    let ds = build_quiet(&opts);
    println!("real bandai build: {:.1} s", t0.elapsed().as_secs_f64());
    // Independent counts from the headers: every file is 30 fps; those under 61 frames are skipped.
    let files = build::find_bvh_files(&opts.folders).unwrap();
    let frames: Vec<usize> = files.iter().map(|f| header_frames(f)).collect();
    let kept: Vec<usize> = frames.iter().copied().filter(|&n| n >= 61).collect();
    assert_eq!(ds.clips.len(), kept.len());
    assert_eq!(ds.clips.iter().map(|c| c.frames).sum::<usize>(), kept.iter().sum::<usize>());
    assert_eq!(ds.skipped.len(), frames.len() - kept.len());
    assert!(ds.skipped.iter().all(|s| s.reason.starts_with("too short")), "{:?}", ds.skipped);
    let styles: BTreeSet<String> = files
        .iter()
        .zip(&frames)
        .filter(|(_, &n)| n >= 61)
        .map(|(f, _)| f.file_stem().unwrap().to_string_lossy().split('_').nth(2).unwrap().to_string())
        .collect();
    assert_eq!(ds.styles.iter().cloned().collect::<BTreeSet<_>>(), styles);
    let count = |split: Split| ds.clips.iter().filter(|c| c.split == split).count();
    let test_share = count(Split::Test) as f64 / ds.clips.len() as f64;
    assert!((0.08..0.3).contains(&test_share), "test share {test_share}");
    assert_eq!(count(Split::Unseen), 0);
    for (st, name) in ds.styles.iter().enumerate() {
        assert!(ds.clips.iter().any(|c| c.style == st && c.split == Split::Train), "style {name} in train");
    }
    assert_eq!(ds.sequences.iter().filter(|s| s.mirrored && s.time_scale.is_none()).count(), ds.clips.len());
    assert!(ds.windows_in(WindowKind::Eval(160), Split::Test).count() > 10, "long test windows exist");
    assert!(ds.windows_in(WindowKind::Manifold, Split::Train).count() > 1000);
    // Plausible statistics: standing hip height ~90 cm (PROFILES.md), hip-relative head height 50-80 cm.
    let layout = ds.layout();
    let hip_y = ds.frame_norm.mean[layout.hip_pos().start + 1];
    assert!((75.0..100.0).contains(&hip_y), "mean hip height {hip_y}");
    let head = ds.skeleton.joints.iter().position(|j| j == "Head").unwrap();
    let head_y = ds.frame_norm.mean[layout.rel_pos().start + 3 * head + 1];
    assert!((45.0..80.0).contains(&head_y), "mean head height above the hips {head_y}");
    // Facing on real windows: the faced facing direction at frame 9 is +X.
    let d = FrameLayout { joints: ds.joints(), feet: ds.rig.feet.len() }.width();
    for w in ds.windows(WindowKind::Manifold).iter().step_by(97) {
        let f = ds.window_features(w);
        let row = &f[features::FACING_FRAME * d..(features::FACING_FRAME + 1) * d];
        let at = |j: usize| Vector3::new(row[3 * j] as f64, row[3 * j + 1] as f64, row[3 * j + 2] as f64);
        let dir = features::facing_direction(&at(ds.rig.left_hip), &at(ds.rig.right_hip)).unwrap();
        assert!((dir - Vector3::x()).norm() < 1e-4, "{w:?}: {dir:?}");
    }
    let per_style: BTreeMap<_, _> = ds.summary().styles.into_iter().map(|(k, v)| (k, v.splits.len())).collect();
    println!("clips {} frames {} styles {:?}", ds.clips.len(), kept.iter().sum::<usize>(), per_style);
}
