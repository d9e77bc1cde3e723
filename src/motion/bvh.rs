//! BVH in and out, without trusting the file.
//!
//! # How a file is read
//! 1. **Size cap** ([`MAX_BVH_BYTES`], 512 MiB: the largest file in the shared data is 5 MiB; the cap keeps a
//!    hostile file from making us allocate without bound; [`load`] also refuses devices and pipes). The file
//!    must be UTF-8 (a leading byte-order mark is allowed) and hold no NUL bytes.
//! 2. **The guard: our own strict parser** (`parse_strict`), which reads every line once, in f64, and checks
//!    everything `bvh_anim` 0.4 does not: balanced braces, nesting depth <= [`MAX_DEPTH`], joint count <=
//!    [`MAX_JOINTS`], exactly one OFFSET of 3 finite numbers per joint and End Site, `CHANNELS n` with n in
//!    0..=6 followed by exactly n known, distinct names, a whole-number `Frames:` equal to the number of motion
//!    rows the file actually holds, a frame time in [[`MIN_FRAME_TIME`], [`MAX_FRAME_TIME`]] s, and every row holding exactly the channel
//!    total of finite numbers. Nothing is allocated from a declared count: storage grows with the rows read.
//!    This parser is the one whose numbers we keep (f64, where `bvh_anim` stores f32).
//! 3. **`bvh_anim` as a cross-check.** `bvh_anim` 0.4 panics on malformed hierarchies (`panic!("Unexpected
//!    root")`, an unchecked `depth -= 1`), pre-allocates `Frames x channels` values before reading them (so
//!    `Frames: 99999999999` aborts the process: an abort cannot be caught), splits joint names at `:`, ignores
//!    a `{` on the same line as `JOINT`, only reads `Frame Time:` written exactly so, and hands number tokens to
//!    `lexical-core` 0.4, which has published soundness advisories (RUSTSEC-2023-0055). So it only ever sees
//!    bytes the guard has accepted, and only when the file is inside the subset it parses correctly
//!    ([`CrossCheck::Skipped`] says why otherwise); the call is wrapped in `catch_unwind` as a last line of
//!    defence. Its result (joint names, parents, offsets, channels, frame count, frame time and every motion
//!    value to f32 precision) is compared with ours and the verdict returned as a [`CrossCheck`]. On all 465
//!    files of the shared data the two agree (tested in `tests/bvh_shared_data.rs`).
//!
//! # Semantics
//! A joint's local translation is its OFFSET with the components that have position channels replaced by the
//! channel values (as Blender reads BVH). Its local rotation is the product of its rotation channels in the
//! order listed ([`super::rotation`]). Any joint may carry position channels.

use std::fmt::Write as _;
use std::io::Read;
use std::path::Path;

use nalgebra::{UnitQuaternion, Vector3};

use super::clip::Clip;
use super::rotation::{axis_rotation, quat_to_euler, EulerOrder};
use super::skeleton::{Channel, Joint, Skeleton};

/// Largest BVH file we read (bytes).
pub const MAX_BVH_BYTES: u64 = 512 << 20;
/// Deepest joint nesting we accept (real rigs are < 40 deep).
pub const MAX_DEPTH: usize = 256;
/// Most joints we accept (real rigs have < 300).
pub const MAX_JOINTS: usize = 4096;
/// The shortest frame time accepted, in seconds (10,000 fps): shorter ones are not a recording's, and a
/// time such as 1e-300 would turn every rate and duration derived from it into nonsense.
pub const MIN_FRAME_TIME: f64 = 1e-4;
/// The longest frame time accepted, in seconds (0.1 fps).
pub const MAX_FRAME_TIME: f64 = 10.0;
/// Largest magnitude of a motion value or offset (a position of 1e9 cm is 10,000 km; anything larger is garbage).
pub const MAX_ABS_VALUE: f64 = 1e9;

#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    #[error("{file}: cannot read the file: {error}; check the path and its permissions")]
    Read {
        file: String,
        /// Not marked `#[source]`: the message already includes it, and the CLI prints the chain.
        error: std::io::Error,
    },
    #[error(
        "{file}: the file is {size} bytes, over the {cap}-byte limit for a BVH file; split the clip into shorter files"
    )]
    TooLarge { file: String, size: u64, cap: u64 },
    #[error("{file}{}: {what}; {fix}", line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Invalid { file: String, line: Option<usize>, what: String, fix: String },
    #[error("{file}: cannot write: {error}; check that the folder exists and is writable")]
    Write {
        file: String,
        /// Not marked `#[source]`: the message already includes it, and the CLI prints the chain.
        error: std::io::Error,
    },
}

impl BvhError {
    /// The line the problem is on, where known (1-based).
    pub fn line(&self) -> Option<usize> {
        match self {
            BvhError::Invalid { line, .. } => *line,
            _ => None,
        }
    }
}

/// What `bvh_anim` made of a file the guard accepted.
#[derive(Clone, Debug, PartialEq)]
pub enum CrossCheck {
    /// `bvh_anim` parsed the file and agrees with the guard's parse on every joint, channel and value.
    Agreed,
    /// The file is valid but outside the subset `bvh_anim` parses correctly, so it was not asked.
    Skipped(String),
    /// `bvh_anim` rejected the file, panicked, or read it differently; the guard's parse is used.
    Disagreed(String),
}

/// Reads and validates a BVH file. The clip's name is the file stem.
pub fn load(path: &Path) -> Result<Clip, BvhError> {
    load_checked(path).map(|(c, _)| c)
}

/// [`load`], also returning what `bvh_anim` made of the file.
pub fn load_checked(path: &Path) -> Result<(Clip, CrossCheck), BvhError> {
    let file = path.display().to_string();
    let read_err = |error| BvhError::Read { file: file.clone(), error };
    let f = std::fs::File::open(path).map_err(read_err)?;
    let meta = f.metadata().map_err(read_err)?;
    if meta.is_dir() {
        return Err(BvhError::Invalid {
            file,
            line: None,
            what: "this is a folder, not a file".into(),
            fix: "pass the path of a .bvh file".into(),
        });
    }
    if !meta.is_file() {
        // Devices and pipes could stream without end (`/dev/zero`) or block forever.
        return Err(BvhError::Invalid {
            file,
            line: None,
            what: "this is not a regular file (a device or a pipe)".into(),
            fix: "save the motion to a .bvh file and pass its path".into(),
        });
    }
    if meta.len() > MAX_BVH_BYTES {
        return Err(BvhError::TooLarge { file, size: meta.len(), cap: MAX_BVH_BYTES });
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    // `take` bounds the read even if the file grows while we read it.
    f.take(MAX_BVH_BYTES + 1).read_to_end(&mut bytes).map_err(read_err)?;
    if bytes.len() as u64 > MAX_BVH_BYTES {
        return Err(BvhError::TooLarge { file, size: bytes.len() as u64, cap: MAX_BVH_BYTES });
    }
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    parse_named(&bytes, &stem, &file)
}

/// Parses BVH text from memory with the same guard as [`load`]; `name` labels the clip and the errors.
pub fn parse(text: &[u8], name: &str) -> Result<Clip, BvhError> {
    parse_checked(text, name).map(|(c, _)| c)
}

/// [`parse`], also returning what `bvh_anim` made of the text.
pub fn parse_checked(text: &[u8], name: &str) -> Result<(Clip, CrossCheck), BvhError> {
    parse_named(text, name, name)
}

fn parse_named(bytes: &[u8], name: &str, file: &str) -> Result<(Clip, CrossCheck), BvhError> {
    if bytes.len() as u64 > MAX_BVH_BYTES {
        return Err(BvhError::TooLarge { file: file.into(), size: bytes.len() as u64, cap: MAX_BVH_BYTES });
    }
    let parsed = parse_strict(bytes, file)?;
    let check = cross_check(bytes, &parsed);
    Ok((parsed.into_clip(name), check))
}

/// What the guard's parser reads: the skeleton and the raw channel values.
struct Parsed {
    skeleton: Skeleton,
    frame_time: f64,
    frames: usize,
    /// (frames, channel total) row-major, in file order.
    values: Vec<f64>,
    /// Whether every line of the file is in the form `bvh_anim` parses correctly, or why not.
    bvh_anim_subset: Result<(), String>,
}

impl Parsed {
    fn into_clip(self, name: &str) -> Clip {
        let skel = self.skeleton;
        let nj = skel.len();
        let nc = skel.channel_count();
        let mut rotations = Vec::with_capacity(self.frames * nj);
        let mut translations = Vec::with_capacity(self.frames * nj);
        for f in 0..self.frames {
            row_to_pose(&skel, &self.values[f * nc..(f + 1) * nc], &mut rotations, &mut translations);
        }
        Clip { skeleton: skel, frame_time: self.frame_time, rotations, translations, name: name.to_string() }
    }
}

/// Reads one motion row as the loader does: `row` holds one value per channel of `skel`, in file order
/// (rotations in degrees, positions in the file's unit). Each joint's local rotation, the product of its
/// rotation channels in the order listed, is pushed onto `rotations`; its local translation, its OFFSET with the
/// position channels' components replaced, onto `translations`. [`RowWriter`] is the inverse.
pub fn row_to_pose(
    skel: &Skeleton, row: &[f64], rotations: &mut Vec<UnitQuaternion<f64>>, translations: &mut Vec<Vector3<f64>>,
) {
    assert_eq!(row.len(), skel.channel_count(), "row_to_pose: a row has one value per channel");
    let mut k = 0;
    for joint in &skel.joints {
        let mut t = joint.offset;
        let mut q = UnitQuaternion::identity();
        for &ch in &joint.channels {
            let v = row[k];
            k += 1;
            if ch.is_rotation() {
                q *= axis_rotation(ch.axis(), v);
            } else {
                t[ch.axis()] = v;
            }
        }
        rotations.push(q);
        translations.push(t);
    }
}

/// Lines of the text with 1-based numbers, `\r` and surrounding whitespace removed.
struct Lines<'a> {
    rest: &'a str,
    number: usize,
}

impl<'a> Lines<'a> {
    fn next_line(&mut self) -> Option<(usize, &'a str)> {
        if self.rest.is_empty() {
            return None;
        }
        let (line, rest) = match self.rest.find('\n') {
            Some(i) => (&self.rest[..i], &self.rest[i + 1..]),
            None => (self.rest, ""),
        };
        self.rest = rest;
        self.number += 1;
        Some((self.number, line.trim()))
    }

    fn next_non_empty(&mut self) -> Option<(usize, &'a str)> {
        while let Some((n, l)) = self.next_line() {
            if !l.is_empty() {
                return Some((n, l));
            }
        }
        None
    }
}

/// One open `{ ... }` block of the hierarchy.
struct Block {
    /// Joint index, or `None` for an End Site.
    joint: Option<usize>,
    has_offset: bool,
    has_channels: bool,
    has_end_site: bool,
    has_children: bool,
}

const TOO_DEEP_FIX: &str = "this is not a character rig; check the file";

/// Opens a `{` block, refusing nesting deeper than [`MAX_DEPTH`] (the stack is explicit, so depth costs no
/// native stack, but a bound keeps hostile files cheap).
fn open_block(stack: &mut Vec<Block>, joint: Option<usize>) -> Result<(), String> {
    if stack.len() >= MAX_DEPTH {
        return Err(format!("joints are nested more than {MAX_DEPTH} deep"));
    }
    stack.push(Block { joint, has_offset: false, has_channels: false, has_end_site: false, has_children: false });
    Ok(())
}

fn parse_strict(bytes: &[u8], file: &str) -> Result<Parsed, BvhError> {
    let invalid = |line: Option<usize>, what: String, fix: &str| BvhError::Invalid {
        file: file.to_string(),
        line,
        what,
        fix: fix.to_string(),
    };
    if bytes.is_empty() {
        return Err(invalid(None, "the file is empty".into(), "pass a BVH file (it starts with HIERARCHY)"));
    }
    if let Some(pos) = bytes.iter().position(|&b| b == 0) {
        let line = bytes[..pos].iter().filter(|&&b| b == b'\n').count() + 1;
        return Err(invalid(
            Some(line),
            format!("NUL byte at offset {pos}: this is a binary file, not BVH text"),
            "export the motion as text BVH",
        ));
    }
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let pos = e.valid_up_to();
            let line = bytes[..pos].iter().filter(|&&b| b == b'\n').count() + 1;
            return Err(invalid(
                Some(line),
                format!("invalid UTF-8 at byte offset {pos}"),
                "BVH is a text format: re-export the file as UTF-8 or ASCII text",
            ));
        }
    };
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = Lines { rest: text, number: 0 };
    // bvh_anim splits names and keywords at ':' and reads one brace per line; note what it would misread.
    let mut subset: Result<(), String> = Ok(());
    let mut outside = |why: String| {
        if subset.is_ok() {
            subset = Err(why);
        }
    };

    // HIERARCHY
    match lines.next_non_empty() {
        Some((_, l)) if l.split_ascii_whitespace().next() == Some("HIERARCHY") => {
            if l != "HIERARCHY" {
                return Err(invalid(
                    Some(1),
                    format!("unexpected text after HIERARCHY: `{l}`"),
                    "put HIERARCHY alone on its line",
                ));
            }
        }
        Some((n, l)) => {
            return Err(invalid(
                Some(n),
                format!("expected HIERARCHY, found `{}`", truncate(l)),
                "a BVH file starts with the line HIERARCHY; check that this is a BVH file",
            ))
        }
        None => return Err(invalid(None, "the file holds only blank lines".into(), "pass a BVH file")),
    }

    let mut joints: Vec<Joint> = Vec::new();
    let mut names_seen: std::collections::HashSet<String> = std::collections::HashSet::new();
    let mut stack: Vec<Block> = Vec::new();
    // A ROOT/JOINT/End Site line waiting for its `{`: the joint index, or None for an End Site.
    let mut pending: Option<Option<usize>> = None;
    let mut root_closed = false;
    let mut last_line = 1;

    'header: while let Some((n, line)) = lines.next_line() {
        last_line = n;
        if line.is_empty() {
            continue;
        }
        let mut tokens: Vec<&str> = line.split_ascii_whitespace().collect();
        let keyword = tokens[0];
        let is_brace_line = tokens.iter().all(|t| *t == "{" || *t == "}");
        if pending.is_some() && !is_brace_line {
            return Err(invalid(
                Some(n),
                format!("expected `{{`, found `{}`", truncate(line)),
                "open every ROOT, JOINT and End Site with `{` on the next line",
            ));
        }
        if is_brace_line {
            if tokens.len() > 1 {
                outside(format!("line {n} holds several braces"));
            }
            for t in tokens {
                if t == "{" {
                    let Some(joint) = pending.take() else {
                        return Err(invalid(
                            Some(n),
                            "unexpected `{`".into(),
                            "a `{` must follow a ROOT, JOINT or End Site line",
                        ));
                    };
                    open_block(&mut stack, joint).map_err(|what| invalid(Some(n), what, TOO_DEEP_FIX))?;
                } else {
                    if pending.is_some() {
                        return Err(invalid(
                            Some(n),
                            "`}` where a `{` was expected".into(),
                            "open every ROOT, JOINT and End Site with `{`",
                        ));
                    }
                    let Some(block) = stack.pop() else {
                        return Err(invalid(
                            Some(n),
                            "unbalanced `}`: no block is open".into(),
                            "remove the extra `}`",
                        ));
                    };
                    let what = match block.joint {
                        Some(j) => format!("joint `{}`", joints[j].name),
                        None => "End Site".to_string(),
                    };
                    if !block.has_offset {
                        return Err(invalid(
                            Some(n),
                            format!("{what} has no OFFSET"),
                            "give every joint and End Site an `OFFSET x y z` line",
                        ));
                    }
                    if block.joint.is_some() && !block.has_channels {
                        return Err(invalid(
                            Some(n),
                            format!("{what} has no CHANNELS line"),
                            "give every joint a CHANNELS line (`CHANNELS 0` for none)",
                        ));
                    }
                    if block.joint.is_some() && !block.has_children && !block.has_end_site {
                        outside(format!("{what} is a leaf without End Site"));
                    }
                    if stack.is_empty() {
                        root_closed = true;
                        break 'header;
                    }
                }
            }
            continue;
        }
        // A trailing `{` on a ROOT/JOINT/End Site line opens the block. On any other line it is left in place
        // for that line's own check to refuse (an OFFSET with a fourth token, a CHANNELS list with a bad name).
        let opens = matches!(keyword, "ROOT" | "JOINT" | "End") && tokens.len() > 1 && tokens.last() == Some(&"{");
        if opens {
            tokens.pop();
            outside(format!("line {n} has `{{` on the same line as its keyword"));
        }
        match keyword {
            "ROOT" | "JOINT" => {
                if keyword == "ROOT" && !(joints.is_empty() && stack.is_empty()) {
                    let fix = if joints.is_empty() {
                        ""
                    } else {
                        "files with several ROOTs are not supported; export one skeleton per file"
                    };
                    return Err(invalid(
                        Some(n),
                        "ROOT inside another joint or a second ROOT".into(),
                        if fix.is_empty() { "put ROOT first" } else { fix },
                    ));
                }
                if keyword == "JOINT" {
                    match stack.last() {
                        Some(Block { joint: Some(_), has_offset: true, has_channels: true, .. }) => {}
                        Some(Block { joint: Some(p), has_offset, .. }) => {
                            let what = if *has_offset { "CHANNELS line" } else { "OFFSET" };
                            return Err(invalid(
                                Some(n),
                                format!("joint `{}` has no {what} before its first child", joints[*p].name),
                                "write OFFSET and CHANNELS first in every joint block",
                            ));
                        }
                        Some(Block { joint: None, .. }) => {
                            return Err(invalid(
                                Some(n),
                                "JOINT inside an End Site".into(),
                                "close the End Site with `}` first",
                            ))
                        }
                        None => {
                            return Err(invalid(
                                Some(n),
                                "JOINT outside the ROOT block".into(),
                                "the hierarchy has a single ROOT; check the braces",
                            ))
                        }
                    }
                }
                if tokens.len() < 2 {
                    return Err(invalid(Some(n), format!("{keyword} without a name"), "write `JOINT Name`"));
                }
                let name = tokens[1..].join(" ");
                if tokens.len() > 2 || name.contains(':') {
                    outside(format!("joint name `{}` has spaces or `:`", truncate(&name)));
                }
                if joints.len() >= MAX_JOINTS {
                    return Err(invalid(
                        Some(n),
                        format!("more than {MAX_JOINTS} joints"),
                        "this is not a character rig; check the file",
                    ));
                }
                if !names_seen.insert(name.clone()) {
                    return Err(invalid(
                        Some(n),
                        format!("joint name `{}` appears twice", truncate(&name)),
                        "give every joint a unique name",
                    ));
                }
                let parent = stack.last().and_then(|b| b.joint);
                if let Some(b) = stack.last_mut() {
                    b.has_children = true;
                }
                joints.push(Joint { name, parent, offset: Vector3::zeros(), channels: Vec::new(), end_site: None });
                pending = Some(Some(joints.len() - 1));
            }
            "End" => {
                if tokens.len() != 2 || !tokens[1].eq_ignore_ascii_case("Site") {
                    return Err(invalid(
                        Some(n),
                        format!("unknown keyword line `{}`", truncate(line)),
                        "write `End Site`",
                    ));
                }
                if tokens[1] != "Site" {
                    outside(format!("line {n}: `End {}` is not spelled `End Site`", tokens[1]));
                }
                match stack.last_mut() {
                    Some(b @ Block { joint: Some(_), .. }) => {
                        if b.has_end_site {
                            return Err(invalid(
                                Some(n),
                                "a second End Site in one joint".into(),
                                "give each joint at most one End Site",
                            ));
                        }
                        if !(b.has_offset && b.has_channels) {
                            return Err(invalid(
                                Some(n),
                                "End Site before its joint's OFFSET and CHANNELS".into(),
                                "write OFFSET and CHANNELS first in every joint block",
                            ));
                        }
                        b.has_end_site = true;
                    }
                    _ => {
                        return Err(invalid(
                            Some(n),
                            "End Site outside a joint".into(),
                            "put End Site inside the joint it ends",
                        ))
                    }
                }
                pending = Some(None);
            }
            "OFFSET" => {
                let Some(b) = stack.last_mut() else {
                    return Err(invalid(Some(n), "OFFSET outside any joint".into(), "put OFFSET inside a joint block"));
                };
                if b.has_offset {
                    return Err(invalid(Some(n), "a second OFFSET in one block".into(), "give each joint one OFFSET"));
                }
                if tokens.len() != 4 {
                    return Err(invalid(
                        Some(n),
                        format!("OFFSET has {} numbers, expected 3", tokens.len() - 1),
                        "write `OFFSET x y z`",
                    ));
                }
                let mut o = Vector3::zeros();
                for k in 0..3 {
                    o[k] = parse_number(tokens[k + 1]).map_err(|e| {
                        invalid(Some(n), format!("OFFSET value {e}"), "write three finite decimal numbers")
                    })?;
                    if tokens[k + 1].len() > 40 {
                        outside(format!("line {n}: a number is longer than 40 characters"));
                    }
                }
                b.has_offset = true;
                match b.joint {
                    Some(j) => joints[j].offset = o,
                    None => {
                        let j = stack.iter().rev().find_map(|b| b.joint).expect("End Site blocks sit inside a joint");
                        joints[j].end_site = Some(o);
                    }
                }
            }
            "CHANNELS" => {
                let b = match stack.last_mut() {
                    Some(b @ Block { joint: Some(_), .. }) => b,
                    _ => {
                        return Err(invalid(
                            Some(n),
                            "CHANNELS outside a joint".into(),
                            "put CHANNELS inside a joint block (End Sites have none)",
                        ))
                    }
                };
                if b.has_channels {
                    return Err(invalid(
                        Some(n),
                        "a second CHANNELS line in one joint".into(),
                        "give each joint one CHANNELS line",
                    ));
                }
                let count: usize = match tokens.get(1).filter(|t| t.len() <= 2 && t.bytes().all(|c| c.is_ascii_digit()))
                {
                    Some(t) => t.parse().expect("one or two digits"),
                    None => {
                        return Err(invalid(
                            Some(n),
                            format!(
                                "CHANNELS count `{}` is not a number from 0 to 6",
                                truncate(tokens.get(1).copied().unwrap_or(""))
                            ),
                            "write `CHANNELS n` with n <= 6, then the n channel names",
                        ))
                    }
                };
                if count > 6 {
                    return Err(invalid(
                        Some(n),
                        format!("CHANNELS count {count} is more than 6"),
                        "a joint has at most 3 position and 3 rotation channels",
                    ));
                }
                let names = &tokens[2..];
                if names.len() != count {
                    return Err(invalid(
                        Some(n),
                        format!("CHANNELS says {count} but {} channel names follow", names.len()),
                        "make the count match the names",
                    ));
                }
                let mut channels = Vec::with_capacity(count);
                for name in names {
                    let Some(ch) = Channel::from_name(name) else {
                        return Err(invalid(
                            Some(n),
                            format!("unknown channel name `{}`", truncate(name)),
                            "channels are Xposition Yposition Zposition Xrotation Yrotation Zrotation",
                        ));
                    };
                    if ch.name() != *name {
                        outside(format!("line {n}: channel `{name}` is not spelled `{}`", ch.name()));
                    }
                    if channels.contains(&ch) {
                        return Err(invalid(
                            Some(n),
                            format!("channel {} listed twice", ch.name()),
                            "list each channel once",
                        ));
                    }
                    channels.push(ch);
                }
                b.has_channels = true;
                let j = b.joint.expect("matched a joint block");
                joints[j].channels = channels;
            }
            "MOTION" => {
                return Err(invalid(
                    Some(n),
                    format!("MOTION before the hierarchy is closed ({} block(s) still open)", stack.len()),
                    "a `}` is missing in the hierarchy",
                ));
            }
            _ => {
                return Err(invalid(
                    Some(n),
                    format!("unknown keyword `{}` in the hierarchy", truncate(keyword)),
                    "the hierarchy holds only ROOT, JOINT, End Site, OFFSET, CHANNELS and braces",
                ));
            }
        }
        if opens {
            let joint = pending.take().expect("set just above");
            open_block(&mut stack, joint).map_err(|what| invalid(Some(n), what, TOO_DEEP_FIX))?;
        }
    }
    if !root_closed {
        let what = if joints.is_empty() {
            "the file ends before any ROOT joint".to_string()
        } else {
            format!(
                "the file ends inside the hierarchy ({} block(s) still open)",
                stack.len() + pending.is_some() as usize
            )
        };
        return Err(invalid(Some(last_line), what, "the file is truncated; re-export it"));
    }

    // MOTION
    match lines.next_non_empty() {
        Some((_, "MOTION")) => {}
        Some((n, l)) if l.starts_with("ROOT") => {
            return Err(invalid(
                Some(n),
                "a second ROOT".into(),
                "files with several ROOTs are not supported; export one skeleton per file",
            ))
        }
        Some((n, "}")) => {
            return Err(invalid(
                Some(n),
                "an extra `}`: the ROOT block already closed".into(),
                "remove the extra `}` or add the missing `{`",
            ))
        }
        Some((n, l)) => {
            return Err(invalid(
                Some(n),
                format!("expected MOTION after the hierarchy, found `{}`", truncate(l)),
                "check the braces of the hierarchy",
            ))
        }
        None => {
            return Err(invalid(
                None,
                "the file ends after the hierarchy: no MOTION section".into(),
                "the file is truncated; re-export it",
            ))
        }
    }
    let Some((n, l)) = lines.next_non_empty() else {
        return Err(invalid(
            None,
            "the file ends after MOTION: no `Frames:` line".into(),
            "the file is truncated; re-export it",
        ));
    };
    if !matches!(l.split_ascii_whitespace().next(), Some("Frames:" | "Frames")) {
        outside(format!("line {n}: `Frames:` is written `{}`", truncate(l)));
    }
    let frames_decl = match strip_keyword(l, &["Frames"]) {
        Some(v) if !v.is_empty() && v.len() <= 12 && v.bytes().all(|c| c.is_ascii_digit()) => {
            v.parse::<u64>().expect("<= 12 digits")
        }
        Some(v) => {
            return Err(invalid(
                Some(n),
                format!("`Frames:` is followed by `{}`, not a whole number", truncate(v)),
                "write `Frames: N` with N the number of motion rows",
            ))
        }
        None => {
            return Err(invalid(
                Some(n),
                format!("expected `Frames: N`, found `{}`", truncate(l)),
                "write `Frames: N` after MOTION",
            ))
        }
    };
    let Some((n, l)) = lines.next_non_empty() else {
        return Err(invalid(
            None,
            "the file ends after `Frames:`: no `Frame Time:` line".into(),
            "the file is truncated; re-export it",
        ));
    };
    let frame_time = match strip_keyword(l, &["Frame", "Time"]) {
        Some(v) => match parse_number(v) {
            Ok(t) if (MIN_FRAME_TIME..=MAX_FRAME_TIME).contains(&t) => t,
            Ok(t) => {
                return Err(invalid(
                    Some(n),
                    format!(
                        "frame time {} s is not in [{MIN_FRAME_TIME}, {MAX_FRAME_TIME}] (10000 to 0.1 fps)",
                        if t != 0.0 && !(1e-3..1e6).contains(&t.abs()) { format!("{t:e}") } else { format!("{t}") }
                    ),
                    "write the seconds per frame, e.g. `Frame Time: 0.0333333` for 30 fps",
                ))
            }
            Err(e) => {
                return Err(invalid(
                    Some(n),
                    format!("frame time {e}"),
                    "write the seconds per frame, e.g. `Frame Time: 0.0333333` for 30 fps",
                ))
            }
        },
        None => {
            return Err(invalid(
                Some(n),
                format!("expected `Frame Time: t`, found `{}`", truncate(l)),
                "write `Frame Time: t` after `Frames:`",
            ))
        }
    };
    if l.split_ascii_whitespace().take(2).collect::<Vec<_>>() != ["Frame", "Time:"] {
        outside(format!("line {n}: `Frame Time:` is written `{}`", truncate(l)));
    }

    let skeleton = Skeleton { joints };
    let nc = skeleton.channel_count();
    if nc == 0 {
        return Err(invalid(
            None,
            "no joint has any channel, so the file holds no motion".into(),
            "export the motion with its channels",
        ));
    }
    // Storage grows with the rows actually read, never from the declared count.
    let mut values: Vec<f64> = Vec::with_capacity((frames_decl as usize).min(lines.rest.len() / (2 * nc) + 1) * nc);
    let mut rows = 0usize;
    while let Some((n, l)) = lines.next_line() {
        if l.is_empty() {
            continue;
        }
        if rows as u64 == frames_decl {
            return Err(invalid(
                Some(n),
                format!("`Frames: {frames_decl}` but there are more motion rows"),
                "set `Frames:` to the number of rows, or remove the extra rows",
            ));
        }
        // One pass: parse the first `nc` tokens, count the rest (a long row is reported with its count).
        let mut got = 0usize;
        for tok in l.split_ascii_whitespace() {
            got += 1;
            if got > nc {
                continue;
            }
            let v = parse_number(tok).map_err(|e| {
                invalid(Some(n), format!("motion value {e}"), "every motion value must be a finite decimal number")
            })?;
            if tok.len() > 40 {
                outside(format!("line {n}: a number is longer than 40 characters"));
            }
            values.push(v);
        }
        if got != nc {
            return Err(invalid(
                Some(n),
                format!("motion row has {got} values but the hierarchy declares {nc} channels"),
                "the file is truncated or the CHANNELS lines do not match the data; re-export it",
            ));
        }
        rows += 1;
    }
    if (rows as u64) < frames_decl {
        return Err(invalid(
            None,
            format!("`Frames: {frames_decl}` but the file holds only {rows} motion rows"),
            "the file is truncated; re-export it, or set `Frames:` to the rows present",
        ));
    }
    if rows == 0 {
        return Err(invalid(
            None,
            "the clip has no frames (`Frames: 0`)".into(),
            "export at least one frame of motion",
        ));
    }
    Ok(Parsed { skeleton, frame_time, frames: rows, values, bvh_anim_subset: subset })
}

/// `Frames: 12` -> `12`, `Frame Time:0.03` -> `0.03` (keywords case-insensitive, the colon optional).
fn strip_keyword<'a>(line: &'a str, keywords: &[&str]) -> Option<&'a str> {
    let mut rest = line;
    for kw in keywords {
        rest = rest.trim_start();
        // `get` rather than indexing: the text may hold multi-byte characters.
        if !rest.get(..kw.len()).is_some_and(|head| head.eq_ignore_ascii_case(kw)) {
            return None;
        }
        rest = &rest[kw.len()..];
    }
    let rest = rest.trim_start();
    let rest = rest.strip_prefix(':').unwrap_or(rest);
    Some(rest.trim())
}

/// A finite decimal number in at most [`MAX_ABS_VALUE`]; the error says what the token is.
fn parse_number(tok: &str) -> Result<f64, String> {
    // std's parser also accepts `inf`, `nan` and `infinity`; those are refused below as non-finite.
    match tok.parse::<f64>() {
        Ok(v) if !v.is_finite() => Err(format!("`{}` is not finite", truncate(tok))),
        Ok(v) if v.abs() > MAX_ABS_VALUE => {
            Err(format!("`{}` is out of range (|v| > {MAX_ABS_VALUE:e})", truncate(tok)))
        }
        Ok(v) => Ok(v),
        Err(_) => Err(format!("`{}` is not a number", truncate(tok))),
    }
}

/// Shortens a token for an error message.
fn truncate(s: &str) -> String {
    const N: usize = 40;
    if s.chars().count() <= N {
        s.to_string()
    } else {
        format!("{}...", s.chars().take(N).collect::<String>())
    }
}

/// Runs `bvh_anim` on bytes the guard accepted and compares its reading with ours.
fn cross_check(bytes: &[u8], ours: &Parsed) -> CrossCheck {
    if let Err(why) = &ours.bvh_anim_subset {
        return CrossCheck::Skipped(why.clone());
    }
    // bvh_anim does not know the UTF-8 byte-order mark (it panics on `\u{feff}HIERARCHY`).
    let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(bytes);
    let result = std::panic::catch_unwind(|| bvh_anim::from_bytes(bytes));
    let theirs = match result {
        Ok(Ok(b)) => b,
        Ok(Err(e)) => return CrossCheck::Disagreed(format!("bvh_anim rejected the file: {e}")),
        Err(_) => return CrossCheck::Disagreed("bvh_anim panicked on the file".into()),
    };
    match compare(&theirs, ours) {
        Ok(()) => CrossCheck::Agreed,
        Err(why) => CrossCheck::Disagreed(why),
    }
}

fn compare(theirs: &bvh_anim::Bvh, ours: &Parsed) -> Result<(), String> {
    use bvh_anim::ChannelType as T;
    let close = |a: f64, b: f32| (a - b as f64).abs() <= 1e-6 * a.abs().max(1.0);
    let skel = &ours.skeleton;
    let their_joints: Vec<_> = theirs.joints().collect();
    if their_joints.len() != skel.len() {
        return Err(format!("bvh_anim reads {} joints, the guard {}", their_joints.len(), skel.len()));
    }
    let mut motion_index = Vec::new();
    for (j, (tj, oj)) in their_joints.iter().zip(&skel.joints).enumerate() {
        let d = tj.data();
        if d.name() != oj.name.as_str() {
            return Err(format!("joint {j}: bvh_anim reads name `{}`, the guard `{}`", d.name(), oj.name));
        }
        let their_parent = if j == 0 { None } else { d.parent_index() };
        if their_parent != oj.parent {
            return Err(format!(
                "joint `{}`: bvh_anim reads parent {:?}, the guard {:?}",
                oj.name, their_parent, oj.parent
            ));
        }
        let o = d.offset();
        if !(close(oj.offset.x, o.x) && close(oj.offset.y, o.y) && close(oj.offset.z, o.z)) {
            return Err(format!("joint `{}`: offsets differ", oj.name));
        }
        let chans = d.channels();
        if chans.len() != oj.channels.len() {
            return Err(format!(
                "joint `{}`: bvh_anim reads {} channels, the guard {}",
                oj.name,
                chans.len(),
                oj.channels.len()
            ));
        }
        for (tc, oc) in chans.iter().zip(&oj.channels) {
            let same = matches!(
                (tc.channel_type(), oc),
                (T::PositionX, Channel::Xposition)
                    | (T::PositionY, Channel::Yposition)
                    | (T::PositionZ, Channel::Zposition)
                    | (T::RotationX, Channel::Xrotation)
                    | (T::RotationY, Channel::Yrotation)
                    | (T::RotationZ, Channel::Zrotation)
            );
            if !same {
                return Err(format!("joint `{}`: channel types differ", oj.name));
            }
            motion_index.push(tc.motion_index());
        }
    }
    let nc = skel.channel_count();
    let frames: Vec<_> = theirs.frames().collect();
    if frames.len() != ours.frames {
        return Err(format!("bvh_anim reads {} frames, the guard {}", frames.len(), ours.frames));
    }
    let ft = theirs.frame_time().as_secs_f64();
    if (ft - ours.frame_time).abs() > 1e-9 {
        return Err(format!("bvh_anim reads frame time {ft}, the guard {}", ours.frame_time));
    }
    for (f, frame) in frames.iter().enumerate() {
        let row = frame.as_slice();
        for (k, &mi) in motion_index.iter().enumerate() {
            let Some(&v) = row.get(mi) else {
                return Err(format!("frame {f}: bvh_anim has no value for channel {k}"));
            };
            if !close(ours.values[f * nc + k], v) {
                return Err(format!(
                    "frame {f} channel {k}: bvh_anim reads {v}, the guard {}",
                    ours.values[f * nc + k]
                ));
            }
        }
    }
    Ok(())
}

/// Writes `clip` as BVH text on its own skeleton: the source offsets and channel order, rotations converted
/// back to each joint's Euler order, position channels from the clip's translations. Tabs; motion values
/// `%.6f`, offsets and the frame time in their shortest exact form.
pub fn to_string(clip: &Clip) -> String {
    clip.assert_consistent();
    let skel = &clip.skeleton;
    let mut s = String::with_capacity(64 * skel.len() + clip.frames() * skel.channel_count() * 12);
    s.push_str("HIERARCHY\n");
    // Preorder over the tree. File order is a preorder, so children in index order reproduce it.
    let children: Vec<Vec<usize>> = (0..skel.len()).map(|j| skel.children(j)).collect();
    for root in (0..skel.len()).filter(|&j| skel.joints[j].parent.is_none()) {
        write_joint(&mut s, skel, &children, root, 0);
    }
    s.push_str("MOTION\n");
    let _ = writeln!(s, "Frames: {}", clip.frames());
    let _ = writeln!(s, "Frame Time: {}", clip.frame_time);
    let nj = skel.len();
    let mut writer = RowWriter::new(skel);
    let mut row = vec![0.0; skel.channel_count()];
    for f in 0..clip.frames() {
        writer.write(skel, &clip.rotations[f * nj..(f + 1) * nj], &clip.translations[f * nj..(f + 1) * nj], &mut row);
        for (k, &v) in row.iter().enumerate() {
            if k > 0 {
                s.push(' ');
            }
            let _ = write!(s, "{:.6}", clean(v));
        }
        s.push('\n');
    }
    s
}

/// Avoids writing `-0.000000`.
fn clean(v: f64) -> f64 {
    if v.abs() < 5e-7 {
        0.0
    } else {
        v
    }
}

/// Writes poses as rows of channel values, the inverse of [`row_to_pose`]: each joint's rotation is decomposed
/// in its own channel order (rotations in degrees by channel, position channels from the translation), and the
/// angles stay continuous from row to row (see [`RowWriter::write`]). [`to_string`] writes its motion section
/// with one; the C API writes its pose rows with one, seeded with the caller's last row.
#[derive(Clone, Debug)]
pub struct RowWriter {
    joints: Vec<RotationWriter>,
}

impl RowWriter {
    /// A writer for `skel` with no previous row: the first row written takes each joint's principal Euler
    /// angles.
    pub fn new(skel: &Skeleton) -> RowWriter {
        RowWriter { joints: skel.joints.iter().map(RotationWriter::new).collect() }
    }

    /// Makes `row` (channel values of `skel`, as the caller wrote them) the previous row, so the next row
    /// written continues its numbers (even beyond one turn).
    pub fn seed(&mut self, skel: &Skeleton, row: &[f64]) {
        assert_eq!(row.len(), skel.channel_count(), "RowWriter::seed: a row has one value per channel");
        let mut k = 0;
        for (joint, w) in skel.joints.iter().zip(&mut self.joints) {
            let mut by_axis = [0.0; 3];
            for &ch in &joint.channels {
                if ch.is_rotation() {
                    by_axis[ch.axis()] = row[k];
                }
                k += 1;
            }
            w.seed(by_axis);
        }
    }

    /// One row of channel values for the pose (`rotations`, `translations`: one per joint) into `out`. Each
    /// angle is moved by a multiple of 360 degrees to the one nearest the previous row's, and for a joint with
    /// all three rotation channels the second solution `(α + 180, 180 - β, γ + 180)` (the same rotation) is
    /// written when it is nearer. Animation tools interpolate the written numbers, so a jump from 179 to -179
    /// would spin a joint.
    pub fn write(
        &mut self, skel: &Skeleton, rotations: &[UnitQuaternion<f64>], translations: &[Vector3<f64>], out: &mut [f64],
    ) {
        assert!(
            rotations.len() == skel.len() && translations.len() == skel.len(),
            "RowWriter::write: one pose per joint"
        );
        assert_eq!(out.len(), skel.channel_count(), "RowWriter::write: a row has one value per channel");
        let mut k = 0;
        for (j, (joint, w)) in skel.joints.iter().zip(&mut self.joints).enumerate() {
            let angles = w.angles(&rotations[j]);
            let t = translations[j];
            for ch in &joint.channels {
                out[k] = if ch.is_rotation() { angles[ch.axis()] } else { t[ch.axis()] };
                k += 1;
            }
        }
    }
}

/// Converts a rotation back to one joint's rotation channels (angles indexed by axis).
#[derive(Clone, Debug)]
struct RotationWriter {
    /// The full Euler order used for the decomposition: the joint's own order, or, for joints with fewer than
    /// three rotation channels, its listed axes followed by the missing ones (exact when the rotation only
    /// turns about the listed axes, which is all such a joint can express). `None`: no rotation channels.
    order: Option<EulerOrder>,
    /// All three rotation axes are channels, so the second Euler solution may be written.
    full: bool,
    /// The previous row's angles (decomposition order), to keep the written curves continuous.
    prev: Option<[f64; 3]>,
}

impl RotationWriter {
    fn new(joint: &Joint) -> RotationWriter {
        let mut axes: Vec<usize> = joint.channels.iter().filter(|c| c.is_rotation()).map(|c| c.axis()).collect();
        let full = axes.len() == 3;
        if axes.is_empty() {
            return RotationWriter { order: None, full, prev: None };
        }
        for a in 0..3 {
            if !axes.contains(&a) {
                axes.push(a);
            }
        }
        RotationWriter { order: EulerOrder::from_axes([axes[0], axes[1], axes[2]]), full, prev: None }
    }

    /// Angles by axis (X, Y, Z) for `q`, continuous with the previous call (see [`RowWriter::write`]).
    fn angles(&mut self, q: &UnitQuaternion<f64>) -> [f64; 3] {
        let Some(order) = self.order else {
            return [0.0; 3];
        };
        let e = quat_to_euler(order, q);
        let e = match self.prev {
            None => e,
            Some(prev) => {
                let near = |c: [f64; 3]| -> [f64; 3] {
                    std::array::from_fn(|k| c[k] - 360.0 * ((c[k] - prev[k]) / 360.0).round())
                };
                let dist = |c: &[f64; 3]| (0..3).map(|k| (c[k] - prev[k]).abs()).sum::<f64>();
                let a = near(e);
                if self.full {
                    let b = near([e[0] + 180.0, 180.0 - e[1], e[2] + 180.0]);
                    if dist(&b) < dist(&a) {
                        b
                    } else {
                        a
                    }
                } else {
                    a
                }
            }
        };
        self.prev = Some(e);
        let mut by_axis = [0.0; 3];
        for (k, a) in order.axes().into_iter().enumerate() {
            by_axis[a] = e[k];
        }
        by_axis
    }

    /// Takes the angles of a row the caller wrote (by axis) as the previous row.
    fn seed(&mut self, by_axis: [f64; 3]) {
        if let Some(order) = self.order {
            self.prev = Some(order.axes().map(|a| by_axis[a]));
        }
    }
}

fn write_joint(s: &mut String, skel: &Skeleton, children: &[Vec<usize>], j: usize, depth: usize) {
    let joint = &skel.joints[j];
    let ind = "\t".repeat(depth);
    let kw = if joint.parent.is_none() { "ROOT" } else { "JOINT" };
    let _ = writeln!(s, "{ind}{kw} {}", joint.name);
    let _ = writeln!(s, "{ind}{{");
    let o = joint.offset;
    // Offsets are written exactly (shortest round-trip form) so the skeleton survives a write/read.
    let _ = writeln!(s, "{ind}\tOFFSET {} {} {}", o.x, o.y, o.z);
    let names: Vec<&str> = joint.channels.iter().map(|c| c.name()).collect();
    if names.is_empty() {
        let _ = writeln!(s, "{ind}\tCHANNELS 0");
    } else {
        let _ = writeln!(s, "{ind}\tCHANNELS {} {}", names.len(), names.join(" "));
    }
    for &c in &children[j] {
        write_joint(s, skel, children, c, depth + 1);
    }
    if let Some(e) = joint.end_site {
        let _ = writeln!(s, "{ind}\tEnd Site\n{ind}\t{{\n{ind}\t\tOFFSET {} {} {}\n{ind}\t}}", e.x, e.y, e.z);
    }
    let _ = writeln!(s, "{ind}}}");
}

/// Writes `clip` to `path` atomically: a temporary file beside it, then a rename, so a failed write never
/// leaves a half-written file at `path`.
pub fn write(clip: &Clip, path: &Path) -> Result<(), BvhError> {
    let file = path.display().to_string();
    let text = to_string(clip);
    if path.file_name().is_none() {
        return Err(BvhError::Invalid {
            file: file.clone(),
            line: None,
            what: "the output path has no file name".into(),
            fix: "pass a file path such as out.bvh".into(),
        });
    }
    crate::io::atomic::write(path, text.as_bytes()).map_err(|error| BvhError::Write { file, error })?;
    Ok(())
}
