//! The viewer page (`phasewise view`) in a real browser: headless Chromium loads the written file from a
//! file:// URL with its network off, the test steps it to chosen frames over the DevTools protocol
//! (`support/cdp.rs`) and reads the screenshots' pixels.
//!
//! What is checked, for each clip and frame: the joints the project's forward kinematics puts in the file,
//! projected by this test's own perspective maths with the camera the page reports, land on pixels of that
//! clip's colour (and the page's own `project` agrees to half a pixel); pixels away from that figure and its
//! label are never its colour; the keyframe's ghost is drawn grey at its place; the timeline names the
//! context and generated frames and the last frame gives the distance to the keyframe. Over the whole run the
//! page logs no error, throws nothing and requests nothing but its own file. One page per kind of skeleton:
//! bandai, cmu21, 100style and one no profile fits.
//!
//! Without a browser the tests say why and pass (skipped); with `CI` set they fail, since `.ci/run` installs
//! Chromium. `PHASEWISE_CHROMIUM` picks the binary; `PHASEWISE_VIEWER_SCREENSHOT=FILE.png` keeps one screenshot.

use std::path::{Path, PathBuf};

use serde_json::{json, Value};

#[path = "support/cdp.rs"]
mod cdp;
#[path = "support/cli.rs"]
mod cli;

use cdp::{find_browser, Browser};
use cli::{repo, run, temp_dir, text};
use phasewise::motion::{bvh, kinematics, profile};
use phasewise::plot::viewer::WorldFrame;

/// The browser's viewport, CSS pixels (device scale 1, so also screenshot pixels).
const WIDTH: u32 = 1280;
const HEIGHT: u32 = 800;
/// The first two palette colours, as the page draws clips 0 and 1.
const COLORS: [[u8; 3]; 2] = [[0x00, 0x72, 0xb2], [0xd5, 0x5e, 0x00]];

fn real(name: &str) -> PathBuf {
    repo().join("tests/fixtures/bvh/real").join(name)
}

/// A started browser, or `None` (printed) when there is none and CI is not set.
fn browser(tag: &str) -> Option<Browser> {
    let bin = match find_browser() {
        Ok(b) => b,
        Err(why) if std::env::var_os("CI").is_some() => {
            panic!("CI is set but no browser was found: {why}; .ci/run installs chromium, so the install failed")
        }
        Err(why) => {
            eprintln!("SKIPPED: the viewer's browser test needs Chromium: {why}");
            return None;
        }
    };
    let profile = temp_dir(&format!("{tag}-profile"));
    Some(Browser::launch(&bin, &profile, WIDTH, HEIGHT).unwrap_or_else(|e| panic!("{}: {e}", bin.display())))
}

/// One clip as the test expects to see it: positions from forward kinematics, Y up, cm.
struct Expected {
    label: String,
    color: [u8; 3],
    /// `(T, J)` positions.
    positions: Vec<[f64; 3]>,
    joints: usize,
    shown: Vec<usize>,
    bones: Vec<(usize, usize)>,
}

impl Expected {
    fn of_file(path: &Path, label: &str, color: [u8; 3]) -> Expected {
        let clip = bvh::load(path).unwrap();
        let (world, hidden) = match profile::detect(&clip.skeleton) {
            Some(p) => (WorldFrame::of_profile(&p), p.check(&clip.skeleton).unwrap().static_joints),
            None => (WorldFrame::guess(&clip), Vec::new()),
        };
        let (_, pos) = kinematics::forward_all(&clip);
        let joints = clip.joints();
        let shown: Vec<usize> = (0..joints).filter(|j| !hidden.contains(j)).collect();
        let bones = (0..joints)
            .filter_map(|j| clip.skeleton.joints[j].parent.map(|p| (p, j)))
            .filter(|(p, j)| shown.contains(p) && shown.contains(j))
            .collect();
        Expected {
            label: label.into(),
            color,
            positions: pos.iter().map(|p| world.to_view(p)).collect(),
            joints,
            shown,
            bones,
        }
    }

    fn pose(&self, f: usize) -> &[[f64; 3]] {
        let f = f.min(self.positions.len() / self.joints - 1);
        &self.positions[f * self.joints..(f + 1) * self.joints]
    }
}

fn v3(v: &Value) -> [f64; 3] {
    [0, 1, 2].map(|i| v[i].as_f64().expect("a number"))
}

/// This test's own perspective projection from what the page says its camera is: the eye looks at the
/// target with +Y up; a point's right, up and forward coordinates from the eye go through a pinhole of
/// vertical field `fovY` onto the canvas at (`left`, `top`) of `width x height` CSS pixels.
fn project(cam: &Value, offset: [f64; 3], p: [f64; 3]) -> Option<(f64, f64)> {
    let (eye, target) = (v3(&cam["eye"]), v3(&cam["target"]));
    let norm = |a: [f64; 3]| {
        let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
        a.map(|c| c / n)
    };
    let cross =
        |a: [f64; 3], b: [f64; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let f = norm([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
    let r = norm(cross(f, [0.0, 1.0, 0.0]));
    let u = cross(r, f);
    let d = [p[0] + offset[0] - eye[0], p[1] + offset[1] - eye[1], p[2] + offset[2] - eye[2]];
    let (x, y, z) = (dot(d, r), dot(d, u), dot(d, f));
    if z < cam["near"].as_f64().unwrap() {
        return None;
    }
    let (w, h) = (cam["width"].as_f64().unwrap(), cam["height"].as_f64().unwrap());
    let k = (h / 2.0) / (cam["fovY"].as_f64().unwrap() / 2.0).tan();
    Some((cam["left"].as_f64().unwrap() + w / 2.0 + k * x / z, cam["top"].as_f64().unwrap() + h / 2.0 - k * y / z))
}

/// Distance (cm) of a point in front of the eye along the view direction.
fn depth(cam: &Value, offset: [f64; 3], p: [f64; 3]) -> f64 {
    let (eye, target) = (v3(&cam["eye"]), v3(&cam["target"]));
    let f = [target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]];
    let n = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt();
    (0..3).map(|i| (p[i] + offset[i] - eye[i]) * f[i] / n).sum()
}

struct Shot {
    width: u32,
    height: u32,
    rgb: Vec<u8>,
}

impl Shot {
    fn pixel(&self, x: i64, y: i64) -> Option<[u8; 3]> {
        if x < 0 || y < 0 || x >= self.width as i64 || y >= self.height as i64 {
            return None;
        }
        let i = 3 * (y as usize * self.width as usize + x as usize);
        Some([self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]])
    }

    /// Whether a pixel within `radius` of (x, y) satisfies `ok`.
    fn near(&self, (x, y): (f64, f64), radius: i64, ok: impl Fn([u8; 3]) -> bool) -> bool {
        let (cx, cy) = (x.floor() as i64, y.floor() as i64);
        (-radius..=radius).any(|dy| (-radius..=radius).any(|dx| self.pixel(cx + dx, cy + dy).is_some_and(&ok)))
    }

    fn save(&self, path: &Path) {
        let file = std::fs::File::create(path).unwrap();
        let mut enc = png::Encoder::new(std::io::BufWriter::new(file), self.width, self.height);
        enc.set_color(png::ColorType::Rgb);
        enc.write_header().unwrap().write_image_data(&self.rgb).unwrap();
    }
}

fn close_to(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
    (0..3).map(|i| (a[i] as i32 - b[i] as i32).pow(2)).sum::<i32>() <= tol * tol
}

fn segment_distance(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 { (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
    ((p.0 - a.0 - t * dx).powi(2) + (p.1 - a.1 - t * dy).powi(2)).sqrt()
}

/// Writes a page with `phasewise view`.
fn write_page(dir: &Path, name: &str, args: &[&str]) -> PathBuf {
    let page = dir.join(name);
    let mut all: Vec<&str> = vec!["view"];
    all.extend_from_slice(args);
    let page_arg = page.display().to_string();
    all.extend(["-o", &page_arg]);
    let o = run(&all);
    assert!(o.status.success(), "phasewise {}: {}", all.join(" "), text(&o.stderr));
    page
}

fn file_url(path: &Path) -> String {
    format!("file://{}", path.canonicalize().unwrap().display())
}

/// Loads a page and waits until it says it has drawn.
fn open(b: &mut Browser, page: &Path) {
    b.navigate(&file_url(page)).unwrap();
    for _ in 0..200 {
        if b.eval("document.documentElement.dataset.ready").unwrap() == json!("true") {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(25));
    }
    panic!("{} never said it had drawn", page.display());
}

/// Shows frame `f` in `layout` and checks every clip's figure against forward kinematics; returns the shot.
fn check_frame(b: &mut Browser, clips: &[Expected], f: usize, layout: &str) -> Shot {
    let shown = b.eval(&format!("phasewiseViewer.setLayout('{layout}'); phasewiseViewer.setFrame({f})")).unwrap();
    assert_eq!(shown, json!(f), "setFrame({f})");
    let joints: Vec<usize> = clips.iter().map(|c| c.joints).collect();
    let state = b
        .eval(&format!(
            "({{ camera: phasewiseViewer.camera, offsets: phasewiseViewer.offsets, colors: phasewiseViewer.colors, \
               frame: document.documentElement.dataset.frame, \
               page: {joints:?}.map((n, c) => Array.from({{ length: n }}, (_, j) => phasewiseViewer.project(c, {f}, j))) }})"
        ))
        .unwrap();
    assert_eq!(state["frame"], json!(f.to_string()), "the page drew frame {f}");
    let cam = &state["camera"];
    let (left, top) = (cam["left"].as_f64().unwrap(), cam["top"].as_f64().unwrap());
    let (cw, ch) = (cam["width"].as_f64().unwrap(), cam["height"].as_f64().unwrap());
    assert!(cw > 600.0 && ch > 300.0, "the canvas fills most of the window: {cam}");
    let inside = |p: (f64, f64)| p.0 >= left + 2.0 && p.1 >= top + 2.0 && p.0 < left + cw - 2.0 && p.1 < top + ch - 2.0;
    let (width, height, rgb) = b.screenshot().unwrap();
    assert_eq!((width, height), (WIDTH, HEIGHT));
    let shot = Shot { width, height, rgb };

    for (c, clip) in clips.iter().enumerate() {
        let color = clip.color;
        let css = format!("#{:02x}{:02x}{:02x}", color[0], color[1], color[2]);
        assert_eq!(state["colors"][c], json!(css), "clip {c}'s colour");
        let offset = v3(&state["offsets"][c]);
        let pose = clip.pose(f);
        let px: Vec<Option<(f64, f64)>> = pose.iter().map(|p| project(cam, offset, *p)).collect();
        // The page's own projection of its embedded data agrees with FK through our projection, to what the
        // data's rounding to 0.1 cm (at most 0.087 cm in 3D) moves a point at its depth, plus a little.
        let focal = (ch / 2.0) / (cam["fovY"].as_f64().unwrap() / 2.0).tan();
        for &j in &clip.shown {
            let ours = px[j].unwrap_or_else(|| panic!("clip {c} joint {j} behind the camera at frame {f}"));
            let theirs = &state["page"][c][j];
            let (x, y) = (theirs[0].as_f64().unwrap(), theirs[1].as_f64().unwrap());
            let tol = 0.05 + focal * 0.1 / depth(cam, offset, pose[j]);
            assert!(
                (x - ours.0).abs() < tol && (y - ours.1).abs() < tol,
                "clip {c} joint {j} frame {f}: the page puts it at ({x:.2}, {y:.2}), FK at ({:.2}, {:.2})",
                ours.0,
                ours.1
            );
        }
        // The joints stand on pixels of the clip's colour.
        let visible: Vec<usize> = clip.shown.iter().copied().filter(|&j| inside(px[j].unwrap())).collect();
        assert!(visible.len() * 2 >= clip.shown.len(), "clip {c}: most joints are in the picture at frame {f}");
        let missed: Vec<usize> =
            visible.iter().copied().filter(|&j| !shot.near(px[j].unwrap(), 2, |p| close_to(p, color, 40))).collect();
        assert!(
            missed.len() * 10 <= visible.len(),
            "clip {} ({}) frame {f} {layout}: joints {missed:?} of {} visible have no pixel of its colour",
            c,
            clip.label,
            visible.len()
        );
        // Pixels away from the figure and its label are not the clip's colour.
        let bones: Vec<((f64, f64), (f64, f64))> =
            clip.bones.iter().filter_map(|&(p, j)| Some((px[p]?, px[j]?))).collect();
        let head = clip
            .shown
            .iter()
            .copied()
            .max_by(|&a, &b| (pose[a][1] + offset[1]).total_cmp(&(pose[b][1] + offset[1])))
            .and_then(|j| px[j])
            .unwrap();
        let label_half = 8.0 * clip.label.len() as f64 + 20.0;
        let (mut sampled, mut wrong) = (0, Vec::new());
        let mut y = top + 6.0;
        while y < top + ch - 6.0 {
            let mut x = left + 6.0;
            while x < left + cw - 6.0 {
                let near_bone = bones.iter().any(|&(a, b)| segment_distance((x, y), a, b) < 24.0);
                let near_label = (x - head.0).abs() < label_half && y > head.1 - 45.0 && y < head.1 + 5.0;
                if !near_bone && !near_label {
                    sampled += 1;
                    if shot.pixel(x as i64, y as i64).is_some_and(|p| close_to(p, color, 40)) {
                        wrong.push((x as i64, y as i64));
                    }
                }
                x += 12.0;
            }
            y += 12.0;
        }
        assert!(sampled > 1000, "enough background sampled ({sampled})");
        assert!(wrong.is_empty(), "clip {c} frame {f}: its colour away from it at {:?}", &wrong[..wrong.len().min(10)]);
    }
    shot
}

/// The page's text of the status line and the distance line.
fn status(b: &mut Browser) -> (String, String) {
    let v = b
        .eval("[document.getElementById('status').textContent, document.getElementById('distance').textContent]")
        .unwrap();
    (v[0].as_str().unwrap().to_string(), v[1].as_str().unwrap().to_string())
}

/// No error, no exception, and no request but the page's own file.
fn check_quiet(b: &Browser, pages: &[PathBuf]) {
    let errors = b.errors();
    assert!(errors.is_empty(), "the page logged errors: {errors:#?}");
    let allowed: Vec<String> = pages.iter().map(|p| file_url(p)).collect();
    let requests = b.requests();
    assert!(!requests.is_empty(), "the page load is seen as a request");
    for r in &requests {
        let bare = r.split('#').next().unwrap();
        assert!(allowed.iter().any(|a| a == bare), "the page requested {r}; only its own file is allowed");
    }
}

#[test]
fn the_page_draws_each_clip_where_forward_kinematics_puts_it_and_loads_nothing() {
    let Some(mut b) = browser("bandai") else { return };
    let dir = temp_dir("bandai");
    let (walk, runc) = (real("dataset-1_walk_normal_002.bvh"), real("dataset-1_run_normal_001.bvh"));
    let target = format!("{}:23", runc.display());
    let args = [&walk.display().to_string(), &runc.display().to_string()].map(|s| s.to_string());
    let page = write_page(
        &dir,
        "view.html",
        &[&args[0], &args[1], "--context", "10", "--target", &target, "--labels", "walk,run"],
    );
    let clips = [Expected::of_file(&walk, "walk", COLORS[0]), Expected::of_file(&runc, "run", COLORS[1])];
    let key = Expected::of_file(&runc, "keyframe", [40, 40, 40]);
    let start = std::time::Instant::now();
    open(&mut b, &page);
    assert_eq!(b.eval("phasewiseViewer.frameCount").unwrap(), json!(31));

    for f in [0, 5, 15, 30] {
        let shot = check_frame(&mut b, &clips, f, "side");
        let (line, distance) = status(&mut b);
        assert!(line.contains(&format!("frame {f} / 30")), "{line}");
        assert!(line.contains(if f < 10 { "context" } else { "generated" }), "frame {f}: {line}");
        if f == 30 {
            assert!(distance.contains("distance to the keyframe") && distance.contains("cm"), "{distance}");
        }
        if f == 15 {
            let keep = std::env::var_os("PHASEWISE_VIEWER_SCREENSHOT").map(PathBuf::from);
            let path = keep.unwrap_or_else(|| dir.join("frame15.png"));
            shot.save(&path);
            eprintln!("screenshot: {}", path.display());
        }
    }
    // Overlaid, each clip at its own place.
    check_frame(&mut b, &clips, 12, "overlay");
    // The keyframe's ghost: grey (translucent dark grey over white) at its place in each lane.
    check_frame(&mut b, &clips, 0, "side");
    let shot = Shot { width: WIDTH, height: HEIGHT, rgb: b.screenshot().unwrap().2 };
    let state = b.eval("({ camera: phasewiseViewer.camera, offsets: phasewiseViewer.offsets })").unwrap();
    for c in 0..2 {
        let offset = v3(&state["offsets"][c]);
        let pose = key.pose(23);
        let grey = |p: [u8; 3]| {
            let (lo, hi) = (p.iter().min().unwrap(), p.iter().max().unwrap());
            hi - lo < 12 && *hi < 235 && *lo > 120
        };
        let hits =
            key.shown.iter().filter(|&&j| shot.near(project(&state["camera"], offset, pose[j]).unwrap(), 2, grey));
        assert!(hits.count() * 10 >= key.shown.len() * 7, "the keyframe's ghost in lane {c}");
    }
    check_controls(&mut b);
    check_quiet(&b, &[page]);
    eprintln!("bandai page: 6 frames checked and the controls used in {:.1} s", start.elapsed().as_secs_f64());
}

/// The mouse moves the camera as the page says (drag orbits, shift-drag and right-drag pan, the wheel zooms),
/// play advances the frames, and the layout button toggles; after each, the figures still stand where the
/// camera the page reports puts them.
fn check_controls(b: &mut Browser) {
    let camera = |b: &mut Browser| b.eval("phasewiseViewer.camera").unwrap();
    let mouse = |b: &mut Browser, kind: &str, x: f64, y: f64, button: &str, modifiers: u32| {
        let buttons = match button {
            "left" => 1,
            "right" => 2,
            _ => 0,
        };
        let pressed = if kind == "mouseReleased" { 0 } else { buttons };
        let params = json!({ "type": kind, "x": x, "y": y, "button": button, "buttons": pressed,
                             "clickCount": 1, "modifiers": modifiers });
        b.call("Input.dispatchMouseEvent", params).unwrap();
    };
    let drag = |b: &mut Browser, button: &str, modifiers: u32| {
        let c = camera(b);
        let (x, y) = (c["left"].as_f64().unwrap() + 300.0, c["top"].as_f64().unwrap() + 200.0);
        mouse(b, "mousePressed", x, y, button, modifiers);
        for k in 1..=5 {
            mouse(b, "mouseMoved", x + 20.0 * k as f64, y + 6.0 * k as f64, button, modifiers);
        }
        mouse(b, "mouseReleased", x + 100.0, y + 30.0, button, modifiers);
    };
    let get = |c: &Value, k: &str| c[k].as_f64().unwrap();
    b.eval("phasewiseViewer.setFrame(15)").unwrap();
    let before = camera(b);
    drag(b, "left", 0);
    let orbited = camera(b);
    assert!((get(&orbited, "yaw") - get(&before, "yaw")).abs() > 0.5, "a drag orbits: {before} -> {orbited}");
    assert!(get(&orbited, "pitch") != get(&before, "pitch"), "a drag tilts too");
    assert_eq!(orbited["target"], before["target"], "an orbit keeps the target");
    for (button, modifiers) in [("left", 8), ("right", 0)] {
        let before = camera(b);
        drag(b, button, modifiers);
        let panned = camera(b);
        assert_ne!(panned["target"], before["target"], "{button} drag, modifiers {modifiers}, pans");
        assert_eq!(panned["yaw"], before["yaw"], "a pan does not orbit");
    }
    let before = camera(b);
    let (x, y) = (get(&before, "left") + 400.0, get(&before, "top") + 300.0);
    b.call("Input.dispatchMouseEvent", json!({ "type": "mouseWheel", "x": x, "y": y, "deltaX": 0, "deltaY": 200 }))
        .unwrap();
    let zoomed = camera(b);
    assert!(get(&zoomed, "distance") > get(&before, "distance") * 1.2, "the wheel zooms out: {before} -> {zoomed}");
    // The moved camera still draws the figures where FK and the reported camera put them.
    let clips = [
        Expected::of_file(&real("dataset-1_walk_normal_002.bvh"), "walk", COLORS[0]),
        Expected::of_file(&real("dataset-1_run_normal_001.bvh"), "run", COLORS[1]),
    ];
    b.eval("phasewiseViewer.setFrame(16)").unwrap();
    let c = camera(b);
    let shot = Shot { width: WIDTH, height: HEIGHT, rgb: b.screenshot().unwrap().2 };
    let offsets = b.eval("phasewiseViewer.offsets").unwrap();
    for (i, clip) in clips.iter().enumerate() {
        let hits = clip
            .shown
            .iter()
            .filter_map(|&j| project(&c, v3(&offsets[i]), clip.pose(16)[j]))
            .filter(|&p| shot.near(p, 2, |px| close_to(px, clip.color, 40)))
            .count();
        assert!(hits * 10 >= clip.shown.len() * 8, "clip {i} after moving the camera: {hits} joints found");
    }
    // Play advances; the layout button toggles.
    b.eval("phasewiseViewer.setFrame(0); phasewiseViewer.play()").unwrap();
    let started = std::time::Instant::now();
    while b.eval("phasewiseViewer.frame").unwrap() == json!(0) && started.elapsed().as_secs() < 5 {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let frame = b.eval("phasewiseViewer.pause(); phasewiseViewer.frame").unwrap().as_u64().unwrap();
    assert!(frame > 0, "playing at 30 fps moves past frame 0 within 5 s");
    let layout = b.eval("document.getElementById('layout').click(); phasewiseViewer.layout").unwrap();
    assert_eq!(layout, json!("overlay"));
}

#[test]
fn the_page_draws_every_kind_of_skeleton() {
    let Some(mut b) = browser("profiles") else { return };
    let dir = temp_dir("profiles");
    let mut pages = Vec::new();
    // cmu21 at 60 fps, 100style at 60 fps, and a 31-joint CMU skeleton no built-in profile fits, at 120 fps.
    for (name, frames) in [("STRUTTING-2.bvh", 100), ("Swimming_FR_first240.bvh", 240), ("depressed_18_000.bvh", 105)] {
        let file = real(name);
        let page = write_page(&dir, &format!("{name}.html"), &[&file.display().to_string()]);
        open(&mut b, &page);
        assert_eq!(b.eval("phasewiseViewer.frameCount").unwrap(), json!(frames), "{name}");
        let clips = [Expected::of_file(&file, name, COLORS[0])];
        for f in [0, frames / 2, frames - 1] {
            check_frame(&mut b, &clips, f, "overlay");
        }
        pages.push(page);
    }
    check_quiet(&b, &pages);
}
