//! `phasewise view` and the viewer outputs of `infill` (`--html`, `--gif`) on the command line: every mistake
//! is one `error: ...` line, a non-zero exit and nothing written; a good run writes a page that loads nothing
//! and a GIF with one frame per frame of the clips, in the clips' colours, under its size budget.
//!
//! The browser's view of the page is `tests/viewer_browser.rs`. Unwritable outputs are paths under a regular
//! FILE or in `/proc`, because CI runs as root and root writes into read-only folders.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

#[path = "support/cli.rs"]
mod cli;
use cli::{listing, mistake, repo, run, temp_dir, text};
use phasewise::motion::bvh;
use phasewise::plot::PALETTE;

fn real(name: &str) -> String {
    repo().join("tests/fixtures/bvh/real").join(name).display().to_string()
}

fn clip(name: &str) -> String {
    repo().join("assets/clips").join(name).display().to_string()
}

/// What a GIF holds: its size, each frame's rectangle and delay, and every colour its frames use.
struct GifInfo {
    size: (u16, u16),
    frames: Vec<(u16, u16, u16, u16, u16)>,
    colors: HashSet<[u8; 3]>,
}

fn read_gif(path: &Path) -> GifInfo {
    let bytes = std::fs::read(path).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut r = opts.read_info(&bytes[..]).unwrap();
    let size = (r.width(), r.height());
    let (mut frames, mut colors) = (Vec::new(), HashSet::new());
    while let Some(f) = r.read_next_frame().unwrap() {
        frames.push((f.left, f.top, f.width, f.height, f.delay));
        colors.extend(f.buffer.chunks_exact(4).map(|p| [p[0], p[1], p[2]]));
    }
    GifInfo { size, frames, colors }
}

#[test]
fn view_refuses_every_mistake_and_writes_nothing() {
    let d = temp_dir("mistakes");
    let walk = real("dataset-1_walk_normal_002.bvh"); // 31 frames
    let out = d.join("view.html").display().to_string();
    let w = Some(d.as_path());
    let a_file = d.join("a-file");
    std::fs::write(&a_file, b"not a folder").unwrap();
    let under_file = a_file.join("view.html").display().to_string();

    let help = run(&["view", "--help"]);
    assert!(help.status.success() && text(&help.stdout).contains("--target"), "view --help");
    mistake(&["view", "no-such-clip.bvh", "-o", &out], "cannot read", w, None);
    mistake(&["view", &walk, "-o", &out, "--target", &format!("{walk}:31")], "31 frames", w, None);
    mistake(&["view", &walk, "-o", &out, "--target", &walk], "FILE.bvh:FRAME", w, None);
    mistake(&["view", &walk, "-o", &out, "--target", "no-such-target.bvh:3"], "cannot read", w, None);
    mistake(&["view", &walk, &walk, "-o", &out, "--labels", "only-one"], "one label per clip", w, None);
    mistake(&["view", &walk, "-o", &out, "--context", "32"], "--context 32", w, None);
    mistake(&["view", &walk, "-o", &out, "--profile", "cmu21"], "does not fit", w, None);
    mistake(&["view", &walk], "nothing to write", w, None);
    mistake(&["view", "-o", &out], "required", w, None);
    // Unwritable outputs: a folder, under a regular file, the input itself, in /proc; a bad --gif after a
    // good -o leaves the page unwritten too.
    mistake(&["view", &walk, "-o", &d.display().to_string()], "folder", w, None);
    mistake(&["view", &walk, "-o", &under_file], "does not exist", w, None);
    mistake(&["view", &walk, "-o", &walk], "already used", w, Some(Path::new(&walk)));
    mistake(&["view", &walk, "-o", "/proc/phasewise-view-test.html"], "cannot write", w, None);
    mistake(&["view", &walk, "-o", &out, "--gif", "/proc/phasewise-view-test.gif"], "cannot write", w, None);
    mistake(&["view", &walk, "-o", &out, "--gif", &out], "already used", w, None);
}

#[test]
fn view_writes_a_page_that_loads_nothing_and_a_gif_frame_per_frame() {
    let d = temp_dir("good");
    let (walk, runc) = (real("dataset-1_walk_normal_002.bvh"), real("dataset-1_run_normal_001.bvh"));
    let (page, pic) = (d.join("view.html"), d.join("view.gif"));
    let o = run(&[
        "view",
        &walk,
        &runc,
        "--context",
        "10",
        "--target",
        &format!("{runc}:23"),
        "--labels",
        "walk,run",
        "-o",
        &page.display().to_string(),
        "--gif",
        &pic.display().to_string(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("2 clip(s), 31 frames"), "{}", text(&o.stdout));

    let html = std::fs::read_to_string(&page).unwrap();
    assert!(html.contains("window.phasewiseViewer") && html.contains("\"walk\"") && html.contains("\"run\""));
    for far in ["http://", "https://", "src=", "href=", "url("] {
        assert!(!html.contains(far), "the page refers to {far}");
    }

    let g = read_gif(&pic);
    assert_eq!(g.size, (560, 315));
    assert_eq!(g.frames.len(), 31, "one GIF frame per frame");
    assert_eq!((g.frames[0].0, g.frames[0].1, g.frames[0].2, g.frames[0].3), (0, 0, 560, 315), "a whole first frame");
    let moving = g.frames[1..].iter().filter(|f| f.2 > 20 && f.3 > 20).count();
    assert!(moving >= 28, "the frames after the first change: {:?}", g.frames);
    assert!(g.frames[..30].iter().all(|f| (3..=4).contains(&f.4)), "30 fps is 3-4 hundredths a frame");
    assert!(g.frames[30].4 >= 100, "the last frame is held");
    for (i, c) in PALETTE[..2].iter().enumerate() {
        assert!(g.colors.contains(&[c.r, c.g, c.b]), "clip {i}'s colour");
    }
    assert!(g.colors.contains(&[255, 255, 255]), "the background");
    assert!(g.colors.len() <= 256);
    assert!(std::fs::metadata(&pic).unwrap().len() < 2 * 1024 * 1024);
}

#[test]
fn view_takes_any_skeleton_and_keeps_long_gifs_in_budget() {
    let d = temp_dir("any");
    // 100style at 60 fps with a cmu21 clip at 60 fps and a 120 fps skeleton no profile fits (resampled).
    let (swim, strut, odd) = (real("Swimming_FR_first240.bvh"), real("STRUTTING-2.bvh"), real("depressed_18_000.bvh"));
    let pic = d.join("all.gif");
    let o = run(&["view", &swim, &strut, &odd, "--gif", &pic.display().to_string()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("3 clip(s), 240 frames at 60 fps"), "{}", text(&o.stdout));
    let g = read_gif(&pic);
    assert!(!g.frames.is_empty() && g.frames.len() <= 240);
    for (i, c) in PALETTE[..3].iter().enumerate() {
        assert!(g.colors.contains(&[c.r, c.g, c.b]), "clip {i}'s colour");
    }
    assert!(std::fs::metadata(&pic).unwrap().len() <= 2 * 1024 * 1024);
    assert_eq!(listing(&d).len(), 1, "only the GIF: {:?}", listing(&d));
}

#[test]
fn infill_writes_its_result_as_a_page_and_a_gif_or_nothing() {
    let d = temp_dir("infill");
    let bundle = d.join("tiny-bundle");
    let walk = bvh::load(Path::new(&clip("dataset-2_walk_normal_013.bvh"))).unwrap();
    phasewise::api::testing::tiny_bundle("bandai", &walk, 2, 11).unwrap().save(&bundle).unwrap();
    let args = |out: &Path, extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = vec![
            "infill".into(),
            "--from".into(),
            format!("{}:100", clip("dataset-2_walk_normal_013.bvh")),
            "--to".into(),
            format!("{}:40", clip("dataset-2_run_normal_001.bvh")),
            "--frames".into(),
            "12".into(),
            "--style".into(),
            clip("dataset-2_walk_normal_013.bvh"),
            "-o".into(),
            out.display().to_string(),
            "--model".into(),
            bundle.display().to_string(),
        ];
        a.extend(extra.iter().map(|s| s.to_string()));
        a
    };
    let out = d.join("out.bvh");
    let (page, pic): (PathBuf, PathBuf) = (d.join("v.html"), d.join("v.gif"));
    let (p, g) = (page.display().to_string(), pic.display().to_string());
    let a = args(&out, &["--html", &p, "--gif", &g, "--part", "arms", "--amp", "2"]);
    let o = run(&a.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", text(&o.stderr));
    let html = std::fs::read_to_string(&page).unwrap();
    for label in ["\"unedited\"", "\"arms amp x2\"", "\"target keyframe\""] {
        assert!(html.contains(label), "the page shows {label}");
    }
    let gif = read_gif(&pic);
    assert_eq!(gif.frames.len(), 10 + 12, "context and generated frames");

    // Mistakes: the page to a folder, the GIF onto the BVH output; nothing is written.
    let fresh = d.join("fresh.bvh");
    let w = Some(d.as_path());
    let a = args(&fresh, &["--html", &d.display().to_string()]);
    mistake(&a.iter().map(String::as_str).collect::<Vec<_>>(), "folder", w, None);
    let a = args(&fresh, &["--gif", &fresh.display().to_string()]);
    mistake(&a.iter().map(String::as_str).collect::<Vec<_>>(), "already used", w, None);
    let a = args(&fresh, &["--html", "/proc/phasewise-infill-test.html"]);
    mistake(&a.iter().map(String::as_str).collect::<Vec<_>>(), "cannot write", w, None);
}
