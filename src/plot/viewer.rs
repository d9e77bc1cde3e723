//! Motion in 3D: a self-contained HTML viewer page and an animated GIF of the same scene.
//!
//! Why both: a contact sheet shows poses side by side but not the motion itself; the page lets a person play,
//! scrub and orbit the clips in any browser with nothing installed, and the GIF shows the motion where only a
//! picture fits (a README, an issue).
//!
//! The joint world positions are computed here, in Rust, with the project's own forward kinematics
//! (`motion::kinematics::forward_all`), turned Y up and into cm, and embedded in the page as JSON rounded to
//! whole millimetres, so the page only draws: its script (`viewer.js`) and style (`viewer.html`) are inline,
//! it loads nothing, and its small 3D renderer (a perspective camera on a Canvas2D) is written by hand.
//!
//! A [`Scene`] holds clips of any skeleton and length, how many of their first frames are context (the rest
//! are generated), and optionally a target keyframe, drawn as a translucent ghost at its place. Clips stand
//! side by side (each in its own lane across the screen) or overlaid. The page and the GIF share the
//! layout and the camera: the lanes, the camera's aim and angles are computed here ([`Scene::layout`]), and
//! the distance that fits them into a picture of a given aspect ratio by the same closed form in both
//! ([`Camera::fit`]).
//!
//! The page's hook for tests and scripts (documented at the top of `viewer.js`):
//! `window.phasewiseViewer = { frameCount, setFrame(i), project(clip, frame, joint), camera, offsets, ... }`,
//! and `document.documentElement.dataset.ready == "true"` once it has drawn.

use nalgebra::Vector3;
use serde_json::{json, Value};

use super::canvas::{palette, Align, Canvas, Color, VAlign};
use crate::motion::{kinematics, Axis, Clip, Profile};

/// The page's markup and style; the scene JSON and the script are put in at the two placeholders.
const PAGE_TEMPLATE: &str = include_str!("viewer.html");
/// The page's script: camera, drawing, controls and the test hook.
const PAGE_SCRIPT: &str = include_str!("viewer.js");
const SCENE_PLACEHOLDER: &str = "/*PHASEWISE_SCENE*/";
const SCRIPT_PLACEHOLDER: &str = "/*PHASEWISE_SCRIPT*/";

/// Vertical field of view of the camera, radians (35 degrees: a normal lens, little distortion).
pub const FOV_Y: f64 = 35.0 * std::f64::consts::PI / 180.0;
/// The camera's default elevation, radians: a little above the characters, so the feet and the grid show.
pub const DEFAULT_PITCH: f64 = 14.0 * std::f64::consts::PI / 180.0;
/// How far the default camera turns from facing the motion head on, radians: a three-quarter view, so the
/// travel shows across the picture and the lanes stand apart.
pub const THREE_QUARTER: f64 = 35.0 * std::f64::consts::PI / 180.0;
/// Gap between two lanes, cm.
const LANE_GAP_CM: f64 = 40.0;
/// Room above the highest joint for a clip's label, cm (kept inside the fitted picture).
const LABEL_ROOM_CM: f64 = 30.0;
/// The fitted picture leaves this fraction of each half-side free.
const FIT_MARGIN: f64 = 0.88;
/// The ghost's colour; it is drawn translucent on the page and pre-mixed with white in the GIF.
pub const GHOST: Color = Color::rgb(40, 40, 40);
/// How opaque the ghost is.
pub const GHOST_ALPHA: f32 = 0.3;

/// How a clip's coordinates map to the viewer's world: which axis is up and how many file units make a cm.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldFrame {
    /// The file's up axis.
    pub up: Axis,
    /// File units per centimetre (1 for cm, 0.01 for metres).
    pub units_per_cm: f64,
}

impl WorldFrame {
    /// Up axis and units from a skeleton profile.
    pub fn of_profile(profile: &Profile) -> WorldFrame {
        WorldFrame { up: profile.up, units_per_cm: profile.units_per_cm }
    }

    /// For a clip no profile describes: Y up (as BVH exporters write by default), and cm unless the first pose
    /// is under 5 units tall, which only a file in metres is (then 0.01 units per cm).
    pub fn guess(clip: &Clip) -> WorldFrame {
        let mut frame = WorldFrame { up: Axis::Y, units_per_cm: 1.0 };
        if clip.frames() > 0 {
            let (_, pos) = kinematics::forward_all(&clip.slice(0, 1));
            let (lo, hi) = pos.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| (lo.min(p.y), hi.max(p.y)));
            if hi - lo > 0.0 && hi - lo < 5.0 {
                frame.units_per_cm = 0.01;
            }
        }
        frame
    }

    /// A file position as a viewer position: Y up, in cm (a rotation, so handedness is kept).
    pub fn to_view(&self, p: &Vector3<f64>) -> [f64; 3] {
        let s = 1.0 / self.units_per_cm;
        let q = match self.up {
            Axis::Y => [p.x, p.y, p.z],
            // A quarter turn about X takes +Z to +Y.
            Axis::Z => [p.x, p.z, -p.y],
            // A quarter turn about Z takes +X to +Y.
            Axis::X => [-p.y, p.x, p.z],
        };
        q.map(|c| c * s)
    }
}

/// One clip as the viewer draws it.
#[derive(Clone, Debug, PartialEq)]
pub struct ViewClip {
    /// Shown next to the figure and in the legend.
    pub label: String,
    /// Parent of each joint (`J`).
    pub parents: Vec<Option<usize>>,
    /// Joints not drawn, nor their bones (a profile's static joints, such as a reference root on the ground
    /// that would draw a bone from the floor to the hips).
    pub hidden: Vec<usize>,
    /// `(T, J)` world positions, frame-major, Y up, cm.
    pub positions: Vec<[f64; 3]>,
    /// Distance of the last frame to the keyframe (cm) when known from elsewhere (the API's own measure);
    /// `None`: the mean over the drawn joints of the distances of their positions.
    pub keyframe_distance_cm: Option<f64>,
}

impl ViewClip {
    /// A clip's joint positions by forward kinematics.
    pub fn from_clip(label: impl Into<String>, clip: &Clip, world: WorldFrame) -> ViewClip {
        let (_, pos) = kinematics::forward_all(clip);
        ViewClip {
            label: label.into(),
            parents: clip.skeleton.joints.iter().map(|j| j.parent).collect(),
            hidden: Vec::new(),
            positions: pos.iter().map(|p| world.to_view(p)).collect(),
            keyframe_distance_cm: None,
        }
    }

    /// One frame of a clip (a keyframe).
    pub fn from_frame(label: impl Into<String>, clip: &Clip, frame: usize, world: WorldFrame) -> ViewClip {
        let mut c = ViewClip::from_clip(label, &clip.slice(frame, frame + 1), world);
        c.positions.truncate(c.parents.len());
        c
    }

    /// These joints are not drawn.
    pub fn with_hidden(mut self, hidden: &[usize]) -> ViewClip {
        self.hidden = hidden.to_vec();
        self
    }

    /// Joints per frame.
    pub fn joints(&self) -> usize {
        self.parents.len()
    }

    /// Frames held.
    pub fn frames(&self) -> usize {
        if self.parents.is_empty() {
            0
        } else {
            self.positions.len() / self.parents.len()
        }
    }

    /// The pose at frame `f`; a shorter clip holds its last pose.
    pub fn pose(&self, f: usize) -> &[[f64; 3]] {
        let j = self.joints();
        let f = f.min(self.frames().saturating_sub(1));
        &self.positions[f * j..(f + 1) * j]
    }

    fn drawn(&self, j: usize) -> bool {
        !self.hidden.contains(&j) && self.positions.iter().skip(j).step_by(self.joints()).all(|p| finite(*p))
    }

    /// The bones drawn: (parent, joint) pairs, both shown.
    pub fn bones(&self) -> Vec<(usize, usize)> {
        let n = self.joints();
        let shown: Vec<bool> = (0..n).map(|j| self.drawn(j)).collect();
        (0..n)
            .filter_map(|j| self.parents[j].filter(|&p| p < n && p != j && shown[p] && shown[j]).map(|p| (p, j)))
            .collect()
    }

    /// The joints drawn.
    pub fn shown_joints(&self) -> Vec<usize> {
        (0..self.joints()).filter(|&j| self.drawn(j)).collect()
    }
}

fn finite(p: [f64; 3]) -> bool {
    p.iter().all(|c| c.is_finite())
}

/// What the viewer shows: clips, their context and the target keyframe.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    /// The page's title and the GIF's caption.
    pub title: String,
    /// Playback rate.
    pub fps: f64,
    /// The clips, drawn in palette order.
    pub clips: Vec<ViewClip>,
    /// How many first frames of every clip are context; the rest are generated (0: no segments).
    pub context: usize,
    /// The target keyframe (one frame), drawn as a ghost at its place in every lane.
    pub keyframe: Option<ViewClip>,
}

/// Where each clip stands and where the camera looks from, for one arrangement.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// World offset of each clip (cm), added to its positions and to the keyframe's in its lane.
    pub offsets: Vec<[f64; 3]>,
    /// Corners of every lane's bounding box (offset), for fitting the camera.
    pub corners: Vec<[f64; 3]>,
    /// The camera's aim and angles; its distance is fitted to each picture's aspect ([`Camera::fit`]).
    pub camera: Camera,
    /// Height of the ground grid (the lowest joint), cm.
    pub ground: f64,
    /// The grid's extent: `[x0, z0, x1, z1]`, on multiples of [`GRID_CM`].
    pub grid: [f64; 4],
}

/// Side of a ground-grid square, cm.
pub const GRID_CM: f64 = 50.0;

/// A perspective camera orbiting `target`: it looks at it from `distance` cm, turned `yaw` about the up axis
/// (0: from +Z) and raised `pitch` above the horizon.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// The point looked at (cm).
    pub target: [f64; 3],
    /// Turn about +Y, radians.
    pub yaw: f64,
    /// Elevation, radians.
    pub pitch: f64,
    /// From the eye to the target, cm.
    pub distance: f64,
    /// Vertical field of view, radians.
    pub fov_y: f64,
}

/// Points nearer the eye than this (cm) are not drawn; lines are cut there.
pub const NEAR_CM: f64 = 5.0;

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

impl Camera {
    /// Unit vectors: from the target towards the eye, then the view's forward, right and up.
    pub fn basis(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let (cp, sp, cy, sy) = (self.pitch.cos(), self.pitch.sin(), self.yaw.cos(), self.yaw.sin());
        let forward = [-cp * sy, -sp, -cp * cy];
        // forward x +Y, normalised; never degenerate since |pitch| < 90 degrees.
        let right = [cy, 0.0, -sy];
        let up = [
            right[1] * forward[2] - right[2] * forward[1],
            right[2] * forward[0] - right[0] * forward[2],
            right[0] * forward[1] - right[1] * forward[0],
        ];
        (forward, right, up)
    }

    /// Where the eye is.
    pub fn eye(&self) -> [f64; 3] {
        let (f, _, _) = self.basis();
        sub(self.target, f.map(|c| c * self.distance))
    }

    /// `p` in camera coordinates: right, up, depth (cm).
    pub fn to_camera(&self, p: [f64; 3]) -> [f64; 3] {
        let (f, r, u) = self.basis();
        let d = sub(p, self.eye());
        [dot(d, r), dot(d, u), dot(d, f)]
    }

    /// Camera coordinates to pixels of a `width x height` picture (y down), or `None` behind the near plane.
    pub fn camera_to_px(&self, c: [f64; 3], width: f64, height: f64) -> Option<(f64, f64)> {
        if c[2].is_nan() || c[2] < NEAR_CM {
            return None;
        }
        let focal = (height / 2.0) / (self.fov_y / 2.0).tan();
        Some((width / 2.0 + focal * c[0] / c[2], height / 2.0 - focal * c[1] / c[2]))
    }

    /// A world point's pixel in a `width x height` picture, or `None` behind the near plane.
    pub fn project(&self, p: [f64; 3], width: f64, height: f64) -> Option<(f64, f64)> {
        self.camera_to_px(self.to_camera(p), width, height)
    }

    /// This camera moved back just far enough that every point of `corners` is inside a picture of aspect
    /// `width / height`, a margin left. Closed form: a point at right/up `(x, y)` and depth `z0` from the target
    /// is inside at distance `d` when `|x| <= tx (d + z0)` and `|y| <= ty (d + z0)`. `viewer.js` does the same.
    pub fn fit(mut self, corners: &[[f64; 3]], aspect: f64) -> Camera {
        let ty = (self.fov_y / 2.0).tan() * FIT_MARGIN;
        let tx = ty * aspect.max(0.1);
        let (f, r, u) = self.basis();
        let mut d: f64 = 100.0;
        for &c in corners {
            let v = sub(c, self.target);
            let need = (dot(v, r).abs() / tx).max(dot(v, u).abs() / ty) - dot(v, f);
            if need.is_finite() {
                d = d.max(need);
            }
        }
        self.distance = d;
        self
    }
}

/// Mean distance (cm) between two poses over the joints `shown`; `None` when they differ in joint count.
fn pose_distance(a: &[[f64; 3]], b: &[[f64; 3]], shown: &[usize]) -> Option<f64> {
    if a.len() != b.len() || shown.is_empty() {
        return None;
    }
    let sum: f64 = shown.iter().map(|&j| dot(sub(a[j], b[j]), sub(a[j], b[j])).sqrt()).sum();
    Some(sum / shown.len() as f64)
}

fn bbox(points: impl Iterator<Item = [f64; 3]>) -> Option<([f64; 3], [f64; 3])> {
    let mut lo = [f64::MAX; 3];
    let mut hi = [f64::MIN; 3];
    let mut any = false;
    for p in points.filter(|p| finite(*p)) {
        any = true;
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    any.then_some((lo, hi))
}

/// The arrangements a scene can be shown in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arrangement {
    /// Each clip in its own lane across the picture.
    SideBySide,
    /// All clips at their own places.
    Overlaid,
}

impl Scene {
    /// Frames on the timeline: the longest clip's (shorter ones hold their last pose).
    pub fn frame_count(&self) -> usize {
        self.clips.iter().map(ViewClip::frames).max().unwrap_or(0)
    }

    /// Distance of clip `i`'s last frame to the keyframe (mean over joints, cm), if there is a keyframe of the
    /// same skeleton.
    pub fn keyframe_distance_cm(&self, i: usize) -> Option<f64> {
        let (c, k) = (self.clips.get(i)?, self.keyframe.as_ref()?);
        if let Some(d) = c.keyframe_distance_cm {
            return Some(d);
        }
        let last = c.pose(c.frames().checked_sub(1)?);
        pose_distance(last, k.pose(0), &c.shown_joints())
    }

    /// What part of the transition frame `f` is in: "context", "generated" or "" (no context given).
    pub fn segment(&self, f: usize) -> &'static str {
        match (self.context, f < self.context) {
            (0, _) => "",
            (_, true) => "context",
            (_, false) => "generated",
        }
    }

    /// Lanes, ground and default camera of one arrangement.
    pub fn layout(&self, arrangement: Arrangement) -> Layout {
        let all = || {
            self.clips
                .iter()
                .flat_map(|c| {
                    c.shown_joints().into_iter().flat_map(move |j| c.positions.iter().skip(j).step_by(c.joints()))
                })
                .copied()
        };
        // Facing the motion: the direction the first clip's joints travel overall (+Z when it stays put).
        let travel = self
            .clips
            .first()
            .filter(|c| c.frames() > 0)
            .map(|c| {
                let mean = |f: usize| {
                    let js = c.shown_joints();
                    let p = c.pose(f);
                    let n = js.len().max(1) as f64;
                    js.iter().fold([0.0; 3], |s, &j| add(s, p[j])).map(|v| v / n)
                };
                sub(mean(c.frames() - 1), mean(0))
            })
            .map(|d| [d[0], 0.0, d[2]])
            .filter(|d| dot(*d, *d) > 100.0)
            .map(|d| d.map(|c| c / dot(d, d).sqrt()))
            .unwrap_or([0.0, 0.0, 1.0]);
        // The eye stands in front of the motion, turned a three-quarter angle off its axis.
        let (s, cos) = (THREE_QUARTER.sin(), THREE_QUARTER.cos());
        let toward_eye = [travel[0] * cos + travel[2] * s, 0.0, -travel[0] * s + travel[2] * cos];
        let yaw = toward_eye[0].atan2(toward_eye[2]);
        let mut camera = Camera { target: [0.0; 3], yaw, pitch: DEFAULT_PITCH, distance: 500.0, fov_y: FOV_Y };
        let (_, right, _) = camera.basis();

        // Each lane's extent across the picture; side by side, lanes are laid left to right with a gap.
        let lane_points = |i: usize| -> Vec<[f64; 3]> {
            let c = &self.clips[i];
            let mut v: Vec<[f64; 3]> = c
                .shown_joints()
                .into_iter()
                .flat_map(|j| c.positions.iter().skip(j).step_by(c.joints()).copied())
                .collect();
            if let Some(k) = &self.keyframe {
                v.extend(k.shown_joints().into_iter().map(|j| k.positions[j]));
            }
            v
        };
        let mut offsets = vec![[0.0; 3]; self.clips.len()];
        if arrangement == Arrangement::SideBySide && self.clips.len() > 1 {
            let mut cursor = 0.0;
            let mut placed = Vec::new();
            for i in 0..self.clips.len() {
                let across: Vec<f64> = lane_points(i).iter().map(|p| dot(*p, right)).collect();
                let (lo, hi) = across.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &x| (lo.min(x), hi.max(x)));
                let (lo, hi) = if lo <= hi { (lo, hi) } else { (0.0, 0.0) };
                let shift = if i == 0 { 0.0 } else { cursor - lo };
                cursor = hi + shift + LANE_GAP_CM;
                placed.push(shift);
            }
            let mid = (placed[0] + placed[placed.len() - 1]) / 2.0;
            for (o, s) in offsets.iter_mut().zip(&placed) {
                *o = right.map(|c| c * (s - mid));
            }
        }
        let mut corners = Vec::new();
        for (i, o) in offsets.iter().enumerate() {
            if let Some((lo, hi)) = bbox(lane_points(i).into_iter()) {
                let hi = [hi[0], hi[1] + LABEL_ROOM_CM, hi[2]];
                for k in 0..8 {
                    let p = [
                        if k & 1 == 0 { lo[0] } else { hi[0] },
                        if k & 2 == 0 { lo[1] } else { hi[1] },
                        if k & 4 == 0 { lo[2] } else { hi[2] },
                    ];
                    corners.push(add(p, *o));
                }
            }
        }
        let (lo, hi) = bbox(corners.iter().copied()).unwrap_or(([-50.0, 0.0, -50.0], [50.0, 180.0, 50.0]));
        camera.target = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0, (lo[2] + hi[2]) / 2.0];
        let ground = bbox(all()).map_or(0.0, |(lo, _)| lo[1]);
        let margin = 2.0 * GRID_CM;
        let grid = [
            ((lo[0] - margin) / GRID_CM).floor() * GRID_CM,
            ((lo[2] - margin) / GRID_CM).floor() * GRID_CM,
            ((hi[0] + margin) / GRID_CM).ceil() * GRID_CM,
            ((hi[2] + margin) / GRID_CM).ceil() * GRID_CM,
        ];
        Layout { offsets, corners, camera, ground, grid }
    }

    /// The scene as the page's JSON: per clip its colour, the bones and joints drawn, and its positions as whole
    /// millimetres (0.1 cm, flat, frame-major); the keyframe likewise; both layouts' offsets, corners and camera.
    pub fn to_json(&self) -> Value {
        let mm = |p: &[f64; 3]| p.map(|c| if c.is_finite() { (c * 10.0).round() as i64 } else { 0 });
        let clip_json = |c: &ViewClip, color: Option<Color>, distance: Option<f64>| {
            let pos: Vec<i64> = c.positions.iter().flat_map(mm).collect();
            let bones: Vec<[usize; 2]> = c.bones().into_iter().map(|(p, j)| [p, j]).collect();
            json!({
                "label": c.label,
                "color": color.map(hex),
                "joints": c.joints(),
                "frames": c.frames(),
                "bones": bones,
                "shown": c.shown_joints(),
                "pos": pos,
                "keyframeDistanceCm": distance.map(|d| (d * 10.0).round() / 10.0),
            })
        };
        let layout_json = |a: Arrangement| {
            let l = self.layout(a);
            let round = |p: [f64; 3]| p.map(|c| (c * 10.0).round() / 10.0);
            json!({
                "offsets": l.offsets.iter().map(|o| round(*o)).collect::<Vec<_>>(),
                "corners": l.corners.iter().map(|o| round(*o)).collect::<Vec<_>>(),
                "camera": {
                    "target": round(l.camera.target),
                    "yaw": l.camera.yaw,
                    "pitch": l.camera.pitch,
                    "fovY": l.camera.fov_y,
                },
                "ground": (l.ground * 10.0).round() / 10.0,
                "grid": l.grid,
                "gridStep": GRID_CM,
            })
        };
        let frames = self.frame_count();
        let mut segments = Vec::new();
        if self.context > 0 {
            segments.push(json!({ "name": "context", "start": 0, "end": self.context.min(frames) }));
            if frames > self.context {
                segments.push(json!({ "name": "generated", "start": self.context, "end": frames }));
            }
        }
        json!({
            "title": self.title,
            "fps": if self.fps.is_finite() && self.fps > 0.0 { self.fps } else { 30.0 },
            "frames": frames,
            "context": self.context,
            "segments": segments,
            "clips": self
                .clips
                .iter()
                .enumerate()
                .map(|(i, c)| clip_json(c, Some(palette(i)), self.keyframe_distance_cm(i)))
                .collect::<Vec<_>>(),
            "keyframe": self.keyframe.as_ref().map(|k| {
                let mut v = clip_json(k, None, None);
                v["frame"] = json!(frames.saturating_sub(1));
                v["color"] = json!(hex(GHOST));
                v["alpha"] = json!(GHOST_ALPHA);
                v
            }),
            "layouts": {
                "side": layout_json(Arrangement::SideBySide),
                "overlay": layout_json(Arrangement::Overlaid),
            },
        })
    }

    /// The self-contained page: markup, style, script and the scene, in one HTML file that loads nothing.
    pub fn to_html(&self) -> String {
        // `<` only occurs inside JSON strings, where `\u003c` means the same; so no `</script>` can end the
        // data early, whatever a label says.
        let data = self.to_json().to_string().replace('<', "\\u003c");
        // The script goes in first: the data, put in last, is never searched for a placeholder.
        PAGE_TEMPLATE.replacen(SCRIPT_PLACEHOLDER, PAGE_SCRIPT, 1).replacen(SCENE_PLACEHOLDER, &data, 1)
    }
}

fn hex(c: Color) -> String {
    format!("#{:02x}{:02x}{:02x}", c.r, c.g, c.b)
}

/// Size and pacing of the animated GIF.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GifOptions {
    /// Picture width, pixels.
    pub width: u32,
    /// Picture height, pixels.
    pub height: u32,
    /// Draw every `step`-th frame (1: all); the last frame is always drawn.
    pub step: usize,
    /// How long the last frame stays, seconds (so the landing on the keyframe can be seen).
    pub hold_last_s: f64,
}

impl Default for GifOptions {
    fn default() -> Self {
        GifOptions { width: 560, height: 315, step: 1, hold_last_s: 1.0 }
    }
}

/// Grid lines in the GIF (the page uses the same grey).
const GRID_COLOR: Color = Color::rgb(214, 214, 214);

impl Scene {
    /// Frame `f` of the scene drawn side by side, as the page draws it, with the camera fitted to the picture.
    pub fn render_frame(&self, f: usize, width: u32, height: u32) -> Canvas {
        self.render_with(&self.layout(Arrangement::SideBySide), f, width, height)
    }

    fn render_with(&self, layout: &Layout, f: usize, width: u32, height: u32) -> Canvas {
        let cam = layout.camera.fit(&layout.corners, width as f64 / height as f64);
        let (w, h) = (width as f64, height as f64);
        let mut canvas = Canvas::new(width, height, Color::WHITE);
        let line = |canvas: &mut Canvas, a: [f64; 3], b: [f64; 3], width: f32, color: Color| {
            if let Some((p, q)) = clip_to_near(cam.to_camera(a), cam.to_camera(b)) {
                if let (Some(p), Some(q)) = (cam.camera_to_px(p, w, h), cam.camera_to_px(q, w, h)) {
                    canvas.line(p.0 as f32, p.1 as f32, q.0 as f32, q.1 as f32, width, color);
                }
            }
        };
        // The ground grid.
        let [x0, z0, x1, z1] = layout.grid;
        let y = layout.ground;
        let mut x = x0;
        while x <= x1 + 1e-9 {
            line(&mut canvas, [x, y, z0], [x, y, z1], 1.0, GRID_COLOR);
            x += GRID_CM;
        }
        let mut z = z0;
        while z <= z1 + 1e-9 {
            line(&mut canvas, [x0, y, z], [x1, y, z], 1.0, GRID_COLOR);
            z += GRID_CM;
        }
        // Far lanes first, so nearer figures cover them.
        let mut order: Vec<usize> = (0..self.clips.len()).collect();
        let depth = |i: usize| cam.to_camera(add(centroid(self.clips[i].pose(f)), layout.offsets[i]))[2];
        order.sort_by(|&a, &b| depth(b).total_cmp(&depth(a)));
        let ghost = GHOST.mix(Color::WHITE, 1.0 - GHOST_ALPHA);
        for &i in &order {
            let c = &self.clips[i];
            let o = layout.offsets[i];
            if let Some(k) = &self.keyframe {
                for (p, j) in k.bones() {
                    line(&mut canvas, add(k.positions[p], o), add(k.positions[j], o), 3.0, ghost);
                }
            }
            let color = palette(i);
            let pose = c.pose(f);
            for (p, j) in c.bones() {
                line(&mut canvas, add(pose[p], o), add(pose[j], o), 2.5, color);
            }
            for j in c.shown_joints() {
                if let Some((x, y)) = cam.project(add(pose[j], o), w, h) {
                    canvas.fill_circle(x as f32, y as f32, 2.5, color);
                }
            }
            // The label above the highest joint.
            if let Some(top) =
                c.shown_joints().into_iter().map(|j| add(pose[j], o)).max_by(|a, b| a[1].total_cmp(&b[1]))
            {
                if let Some((x, y)) = cam.project(top, w, h) {
                    canvas.text(x as f32, y as f32 - 8.0, &c.label, 1, color, Align::Center, VAlign::Bottom);
                }
            }
        }
        // The caption: frame number and segment; at the last frame each clip's distance to the keyframe.
        let frames = self.frame_count();
        let seg = self.segment(f);
        let caption = format!("frame {f}/{}{}", frames.saturating_sub(1), if seg.is_empty() { "" } else { " " });
        canvas.text(8.0, 8.0, &caption, 1, Color::DARK_GRAY, Align::Left, VAlign::Top);
        let seg_color = if seg == "context" { Color::GRAY } else { Color::BLACK };
        canvas.text(8.0 + Canvas::text_width(&caption, 1), 8.0, seg, 1, seg_color, Align::Left, VAlign::Top);
        if self.keyframe.is_some() && f + 1 == frames {
            for i in 0..self.clips.len() {
                if let Some(d) = self.keyframe_distance_cm(i) {
                    let t = format!("{}: {d:.1} cm from the keyframe", self.clips[i].label);
                    canvas.text(8.0, 22.0 + 12.0 * i as f32, &t, 1, palette(i), Align::Left, VAlign::Top);
                }
            }
        }
        canvas
    }

    /// The colours the GIF may use: white, greys, and each clip's colour and the ghost's mixed with white and
    /// with the grid's grey at several strengths (what anti-aliased edges blend to). At most 256.
    pub fn gif_palette(&self) -> Vec<Color> {
        let mut v = Vec::new();
        for k in 0..=16 {
            v.push(Color::WHITE.mix(Color::BLACK, k as f32 / 16.0));
        }
        v.push(GRID_COLOR);
        let mut inks: Vec<Color> = (0..self.clips.len().min(8)).map(palette).collect();
        inks.push(GHOST.mix(Color::WHITE, 1.0 - GHOST_ALPHA));
        for c in inks {
            for k in 1..=8 {
                v.push(Color::WHITE.mix(c, k as f32 / 8.0));
            }
            for k in 1..=3 {
                v.push(GRID_COLOR.mix(c, k as f32 / 4.0));
            }
        }
        v.dedup();
        v.truncate(256);
        v
    }

    /// The animated GIF: every `step`-th frame side by side in a three-quarter view, at the scene's frame
    /// rate, looping; each frame after the first stores only the rectangle that changed.
    pub fn to_gif(&self, opts: &GifOptions) -> Vec<u8> {
        let (w, h) = (opts.width.clamp(16, 4096), opts.height.clamp(16, 4096));
        let colors = self.gif_palette();
        let flat: Vec<u8> = colors.iter().flat_map(|c| [c.r, c.g, c.b]).collect();
        let mut nearest = std::collections::HashMap::<[u8; 3], u8>::new();
        let mut index_of = |px: [u8; 3]| -> u8 {
            *nearest.entry(px).or_insert_with(|| {
                let d = |c: &Color| {
                    let (r, g, b) = (c.r as i32 - px[0] as i32, c.g as i32 - px[1] as i32, c.b as i32 - px[2] as i32);
                    r * r + g * g + b * b
                };
                (0..colors.len()).min_by_key(|&i| d(&colors[i])).unwrap_or(0) as u8
            })
        };
        let frames = self.frame_count().max(1);
        let step = opts.step.max(1);
        let mut shown: Vec<usize> = (0..frames).step_by(step).collect();
        if shown.last() != Some(&(frames - 1)) {
            shown.push(frames - 1);
        }
        let fps = if self.fps.is_finite() && self.fps > 0.0 { self.fps } else { 30.0 };
        // GIF delays are in hundredths of a second; keep the running total on the clock so rounding does not drift.
        let mut clock = 0.0;
        let mut shown_cs = 0u32;
        let mut out = Vec::new();
        {
            let mut enc = gif::Encoder::new(&mut out, w as u16, h as u16, &flat).expect("gif: a valid palette");
            enc.set_repeat(gif::Repeat::Infinite).expect("gif: writing to memory");
            let layout = self.layout(Arrangement::SideBySide);
            let mut prev: Option<Vec<u8>> = None;
            for (n, &f) in shown.iter().enumerate() {
                let rgb = self.render_with(&layout, f, w, h);
                let idx: Vec<u8> = rgb.rgb_bytes().chunks_exact(3).map(|p| index_of([p[0], p[1], p[2]])).collect();
                let last = n + 1 == shown.len();
                clock += step.min(frames - f).max(1) as f64 / fps;
                if last {
                    clock += opts.hold_last_s.max(0.0);
                }
                let until = (clock * 100.0).round() as u32;
                let delay = until.saturating_sub(shown_cs).max(2);
                shown_cs += delay;
                let (x0, y0, x1, y1) = match &prev {
                    Some(p) => changed_rect(p, &idx, w as usize, h as usize).unwrap_or((0, 0, 1, 1)),
                    None => (0, 0, w as usize, h as usize),
                };
                let mut sub = Vec::with_capacity((x1 - x0) * (y1 - y0));
                for row in y0..y1 {
                    sub.extend_from_slice(&idx[row * w as usize + x0..row * w as usize + x1]);
                }
                let mut frame = gif::Frame::from_indexed_pixels((x1 - x0) as u16, (y1 - y0) as u16, sub, None);
                frame.left = x0 as u16;
                frame.top = y0 as u16;
                frame.delay = delay.min(u16::MAX as u32) as u16;
                frame.dispose = gif::DisposalMethod::Keep;
                enc.write_frame(&frame).expect("gif: writing to memory");
                prev = Some(idx);
            }
        }
        out
    }
}

fn centroid(pose: &[[f64; 3]]) -> [f64; 3] {
    let n = pose.len().max(1) as f64;
    pose.iter().filter(|p| finite(**p)).fold([0.0; 3], |s, p| add(s, *p)).map(|c| c / n)
}

/// The part of a camera-space segment in front of the near plane.
fn clip_to_near(a: [f64; 3], b: [f64; 3]) -> Option<([f64; 3], [f64; 3])> {
    match (a[2] >= NEAR_CM, b[2] >= NEAR_CM) {
        (true, true) => Some((a, b)),
        (false, false) => None,
        (front_a, _) => {
            let t = (NEAR_CM - a[2]) / (b[2] - a[2]);
            let cut = [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, NEAR_CM];
            Some(if front_a { (a, cut) } else { (cut, b) })
        }
    }
}

/// The bounding rectangle `(x0, y0, x1, y1)` (end exclusive) of the pixels that differ, or `None`.
fn changed_rect(a: &[u8], b: &[u8], w: usize, h: usize) -> Option<(usize, usize, usize, usize)> {
    let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
    for y in 0..h {
        for x in 0..w {
            if a[y * w + x] != b[y * w + x] {
                x0 = x0.min(x);
                y0 = y0.min(y);
                x1 = x1.max(x + 1);
                y1 = y1.max(y + 1);
            }
        }
    }
    (x1 > x0).then_some((x0, y0, x1, y1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A two-bone figure walking 10 cm a frame along +X for `frames` frames.
    fn walker(label: &str, frames: usize, lift: f64) -> ViewClip {
        let mut positions = Vec::new();
        for f in 0..frames {
            let x = 10.0 * f as f64;
            positions.extend([[x, 0.0, 0.0], [x, 90.0 + lift * f as f64, 0.0], [x + 20.0, 160.0, 0.0]]);
        }
        ViewClip {
            label: label.into(),
            parents: vec![None, Some(0), Some(1)],
            hidden: Vec::new(),
            positions,
            keyframe_distance_cm: None,
        }
    }

    fn scene(clips: Vec<ViewClip>) -> Scene {
        let last = clips[0].pose(clips[0].frames() - 1).to_vec();
        let key = ViewClip { positions: last, ..clips[0].clone() };
        Scene { title: "t".into(), fps: 30.0, clips, context: 3, keyframe: Some(key) }
    }

    #[test]
    fn the_camera_projects_its_target_to_the_centre_and_fits_every_corner_inside() {
        let s = scene(vec![walker("a", 12, 0.0), walker("b", 12, 1.0)]);
        let l = s.layout(Arrangement::SideBySide);
        let cam = l.camera.fit(&l.corners, 16.0 / 9.0);
        let (x, y) = cam.project(cam.target, 1600.0, 900.0).unwrap();
        assert!((x - 800.0).abs() < 1e-6 && (y - 450.0).abs() < 1e-6, "{x} {y}");
        for c in &l.corners {
            let (x, y) = cam.project(*c, 1600.0, 900.0).unwrap();
            assert!((0.0..=1600.0).contains(&x) && (0.0..=900.0).contains(&y), "{c:?} at {x} {y}");
        }
        // Side by side, the lanes do not overlap across the picture; overlaid, they have no offset.
        let (_, right, _) = cam.basis();
        assert!(dot(sub(l.offsets[1], l.offsets[0]), right) > 20.0);
        assert!(s.layout(Arrangement::Overlaid).offsets.iter().all(|o| *o == [0.0; 3]));
    }

    #[test]
    fn a_z_up_file_in_metres_becomes_y_up_in_cm() {
        let w = WorldFrame { up: Axis::Z, units_per_cm: 0.01 };
        let p = w.to_view(&Vector3::new(0.1, 0.2, 1.7));
        assert!((p[0] - 10.0).abs() < 1e-9 && (p[1] - 170.0).abs() < 1e-9 && (p[2] + 20.0).abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn the_page_embeds_the_scene_and_loads_nothing() {
        let mut s = scene(vec![walker("a</script><b>", 5, 0.0)]);
        s.clips[0].positions[4] = [1.23, 4.56, -7.89];
        let html = s.to_html();
        assert!(!html.contains(SCENE_PLACEHOLDER) && !html.contains(SCRIPT_PLACEHOLDER));
        assert_eq!(html.matches("</script>").count(), 2, "the label cannot close a script");
        for far in ["http://", "https://", "src=", "href=", "@import", "url("] {
            assert!(!html.contains(far), "the page refers to {far}");
        }
        let json = s.to_json();
        assert_eq!(json["clips"][0]["pos"][12].as_i64(), Some(12), "0.1 cm rounding");
        assert_eq!(json["clips"][0]["pos"][14].as_i64(), Some(-79));
        assert_eq!(json["keyframe"]["frame"].as_u64(), Some(4));
        assert_eq!(json["clips"][0]["keyframeDistanceCm"].as_f64(), Some(0.0));
        assert_eq!(json["segments"].as_array().unwrap().len(), 2);
    }

    #[test]
    fn the_gif_has_a_frame_per_frame_shown_in_the_clips_colours_and_the_frames_differ() {
        let s = scene(vec![walker("a", 10, 0.0), walker("b", 10, 2.0)]);
        let opts = GifOptions { width: 200, height: 120, step: 3, hold_last_s: 0.5 };
        let bytes = s.to_gif(&opts);
        let mut d = gif::DecodeOptions::new();
        d.set_color_output(gif::ColorOutput::RGBA);
        let mut r = d.read_info(&bytes[..]).unwrap();
        assert_eq!((r.width(), r.height()), (200, 120));
        let mut n = 0;
        let mut seen = std::collections::HashSet::new();
        let mut delays = Vec::new();
        while let Some(f) = r.read_next_frame().unwrap() {
            n += 1;
            delays.push(f.delay);
            if n > 1 {
                assert!(f.width < 200 || f.height < 120 || f.buffer.len() > 0, "a frame after the first changes");
            }
            for p in f.buffer.chunks_exact(4) {
                seen.insert((p[0], p[1], p[2]));
            }
        }
        assert_eq!(n, 4, "frames 0, 3, 6 and the last, 9");
        for i in 0..2 {
            let c = palette(i);
            assert!(seen.contains(&(c.r, c.g, c.b)), "clip {i}'s colour is drawn");
        }
        assert!(delays[3] >= 50, "the last frame is held: {delays:?}");
        let (a, b) = (s.render_frame(0, 200, 120), s.render_frame(9, 200, 120));
        assert_ne!(a.rgb_bytes(), b.rgb_bytes());
    }
}
