//! The `phasewise` binary end to end, on every class of user mistake: missing files, folders and devices where
//! a file is expected, unwritable outputs, values of the wrong type, unknown profiles, dataset caches that are
//! old, truncated, damaged or random, BVH files that are not BVH, an output equal to the input.
//!
//! Each mistake must give exactly one line on stderr, starting `error: `, a non-zero exit code, no panic text,
//! and leave nothing behind: the output is not created (or, when it existed, is unchanged) and no temporary
//! file is left in its folder. `--help` and `--version` exit 0. Unwritable outputs are paths under a regular
//! FILE (`file/x.bvh`) or in `/proc`, because CI runs as root and root writes into read-only folders.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

#[path = "support/cli.rs"]
mod cli;
use cli::{mistake, repo, run, temp_dir, text};
use phasewise::data::cache::{CacheFile, Dtype};
use phasewise::motion::{bvh, kinematics};

fn real(name: &str) -> PathBuf {
    repo().join("tests/fixtures/bvh/real").join(name)
}

#[test]
fn help_and_version_exit_zero() {
    let lines: &[&[&str]] = &[
        &["--help"],
        &["--version"],
        &["help"],
        &["bench", "--help"],
        &["bench", "gemm", "--help"],
        &["gradcheck", "--help"],
        &["data", "--help"],
        &["data", "build", "--help"],
        &["data", "info", "--help"],
        &["inspect", "--help"],
        &["convert", "--help"],
        &["train", "--help"],
        &["train", "phase", "--help"],
        &["train", "moe", "--help"],
        &["train", "sampler", "--help"],
        &["phase", "--help"],
        &["eval", "--help"],
        &["demo", "--help"],
    ];
    for args in lines {
        let o = run(args);
        assert!(o.status.success(), "`phasewise {}` exits 0: {}", args.join(" "), text(&o.stderr));
        assert!(!o.stdout.is_empty() && o.stderr.is_empty(), "help goes to stdout: {:?}", args);
    }
    // Every subcommand listed by the top-level help has its own help.
    let top = text(&run(&["--help"]).stdout);
    for sub in ["demo", "bench", "gradcheck", "data", "inspect", "convert", "train", "phase", "eval"] {
        assert!(top.contains(sub), "top-level help lists {sub}");
    }
}

#[test]
fn usage_mistakes_are_one_line() {
    mistake(&[], "subcommand is missing", None, None);
    mistake(&["data"], "Usage: phasewise data", None, None);
    mistake(&["bench"], "Usage: phasewise bench", None, None);
    mistake(&["nosuch"], "unrecognized subcommand", None, None);
    mistake(&["demo", "--frames", "0"], "--frames", None, None);
    mistake(&["demo", "--frames", "abc"], "invalid value", None, None);
    mistake(&["inspect"], "required", None, None);
    mistake(&["inspect", "a.bvh", "--nosuch"], "unexpected argument", None, None);
    mistake(&["gradcheck", "--filter"], "value is required", None, None);
    mistake(&["gradcheck", "--filter", "no_such_case_anywhere"], "no gradient-check case matches", None, None);
    mistake(&["bench", "gemm", "--quick", "--isa", "nosuch"], "nosuch", None, None);
    mistake(&["bench", "gemm", "--only"], "value is required", None, None);
    // The context-phase mode names its choices.
    mistake(&["eval", "--data", "x.cache", "--context-phases", "sideways"], "centered", None, None);
    // Methods are a kind, parts and corrections; a wrong one is refused before any data is read, with the list.
    let line = mistake(&["eval", "--data", "x.cache", "--methods", "phasewise_2part"], "unknown method", None, None);
    assert!(line.contains("zero_velocity, interpolation, phasewise, motion_style"), "{line}");
    let line = mistake(
        &["eval", "--data", "x.cache", "--methods", "phasewise", "--corrections", "none,lnad"],
        "lnad",
        None,
        None,
    );
    assert!(line.contains("track, land, foot-lock"), "{line}");
    mistake(
        &["eval", "--data", "x.cache", "--methods", "interpolation", "--corrections", "land"],
        "baselines",
        None,
        None,
    );
    let line = mistake(
        &[
            "infill",
            "--from",
            "a.bvh:9",
            "--to",
            "b.bvh:0",
            "--frames",
            "5",
            "--style",
            "s.bvh",
            "-o",
            "o.bvh",
            "--corrections",
            "track+lnad",
        ],
        "--corrections",
        None,
        None,
    );
    assert!(line.contains("`lnad` is not a correction") && line.contains("foot-lock"), "{line}");
    mistake(
        &[
            "infill",
            "--from",
            "a.bvh:9",
            "--to",
            "b.bvh:0",
            "--frames",
            "5",
            "--style",
            "s.bvh",
            "-o",
            "o.bvh",
            "--steer-max-cm",
            "2",
        ],
        "needs steering",
        None,
        None,
    );
    // Stages without their arguments (today: not built yet; later: required arguments missing).
    for args in [&["train"][..], &["train", "phase"], &["train", "moe"], &["train", "sampler"], &["phase"], &["eval"]] {
        mistake(args, "", None, None);
    }
}

#[test]
fn inspect_refuses_bad_inputs() {
    let d = temp_dir("inspect");
    let missing = d.join("missing.bvh");
    let empty = d.join("empty.bvh");
    std::fs::write(&empty, b"").unwrap();
    let random = d.join("random.bvh");
    // Fixed pseudo-random bytes (xorshift), so a failure reproduces.
    let mut s = 0x9E37_79B9_7F4A_7C15u64;
    let bytes: Vec<u8> = (0..4096)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            s as u8
        })
        .collect();
    std::fs::write(&random, &bytes).unwrap();
    let p = |p: &Path| p.display().to_string();
    mistake(&["inspect", &p(&missing)], "cannot read", None, None);
    mistake(&["inspect", &p(&d)], "folder", None, None);
    mistake(&["inspect", "/dev/zero"], "not a regular file", None, None);
    mistake(&["inspect", &p(&real("README.md"))], "HIERARCHY", None, None);
    mistake(&["inspect", &p(&empty)], "empty", None, None);
    mistake(&["inspect", &p(&random)], "", None, None);
    let strut = p(&real("STRUTTING-2.bvh"));
    mistake(&["inspect", &strut, "--profile", "nosuch"], "unknown profile", None, None);
    mistake(&["inspect", &strut, "--profile", &p(&d)], "not a regular file", None, None);
    mistake(&["inspect", &strut, "--profile", "/dev/zero"], "not a regular file", None, None);
    mistake(&["inspect", &strut, "--profile", &strut], "profile", None, None);
    // Every broken fixture: the message carries what EXPECTED.tsv says it must.
    let bad = repo().join("tests/fixtures/bvh/bad");
    let table = std::fs::read_to_string(bad.join("EXPECTED.tsv")).unwrap();
    let mut n = 0;
    for line in table.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty()) {
        let (file, expect) = line.split_once('\t').expect("file<TAB>expected text");
        mistake(&["inspect", &p(&bad.join(file))], expect, None, None);
        n += 1;
    }
    assert!(n >= 40, "EXPECTED.tsv lists the bad fixtures ({n})");
    // And a good file is not an error (the contract is about mistakes only).
    let o = run(&["inspect", &strut]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn convert_refuses_bad_inputs_values_and_outputs() {
    let d = temp_dir("convert");
    let p = |p: &Path| p.display().to_string();
    let input = d.join("in.bvh");
    std::fs::copy(real("STRUTTING-2.bvh"), &input).unwrap();
    let out = d.join("out.bvh");
    let (i, o) = (p(&input), p(&out));
    let w = Some(d.as_path());
    let inp = Some(input.as_path());

    // Inputs.
    mistake(&["convert", &p(&d.join("missing.bvh")), "-o", &o], "cannot read", w, None);
    mistake(&["convert", &p(&d), "-o", &o], "folder", w, None);
    mistake(&["convert", "/dev/zero", "-o", &o], "not a regular file", w, None);
    mistake(&["convert", &p(&real("README.md")), "-o", &o], "HIERARCHY", w, None);
    // Values of the wrong type or out of range.
    for fps in ["abc", "nan", "NaN", "0", "inf", "1e6", "0x10", ""] {
        mistake(&["convert", &i, "-o", &o, "--fps", fps], "fps", w, inp);
    }
    mistake(&["convert", &i, "-o", &o, "--fps", "-3"], "-3", w, inp);
    mistake(&["convert", &i, "-o", &o, "--fps=-3"], "frame rate", w, inp);
    mistake(&["convert", &i, "-o", &o, "--fps=-inf"], "frame rate", w, inp);
    mistake(&["convert", &i, "-o", &o, "--mirror", "--profile", "nosuch"], "unknown profile", w, inp);
    mistake(&["convert", &i, "-o", &o, "--profile", "bandai"], "only used with --mirror", w, inp);
    let other_rig = d.join("other.bvh");
    std::fs::copy(real("depressed_18_000.bvh"), &other_rig).unwrap();
    mistake(&["convert", &p(&other_rig), "-o", &o, "--mirror"], "no built-in profile fits", w, None);
    // Outputs: the input itself (two spellings), a folder, under a regular file, in /proc, a missing folder.
    mistake(&["convert", &i, "-o", &i], "is the input file", w, inp);
    let other_spelling = format!("{}/../{}/in.bvh", d.display(), d.file_name().unwrap().to_string_lossy());
    mistake(&["convert", &i, "-o", &other_spelling, "--fps", "30"], "is the input file", w, inp);
    mistake(&["convert", &i, "-o", &p(&d)], "folder", w, inp);
    mistake(&["convert", &i, "-o", &p(&input.join("x.bvh"))], "cannot write", w, inp);
    mistake(&["convert", &i, "-o", "/proc/phasewise-cli-test.bvh"], "cannot write", w, inp);
    mistake(&["convert", &i, "-o", &p(&d.join("no/such/dir/x.bvh"))], "cannot write", w, inp);
    // An existing output is only replaced by a successful conversion.
    std::fs::write(&out, b"keep").unwrap();
    mistake(&["convert", &i, "-o", &o, "--fps", "abc"], "fps", w, Some(&out));
    mistake(&["convert", &p(&real("README.md")), "-o", &o], "HIERARCHY", w, Some(&out));
    let ok = run(&["convert", &i, "-o", &o, "--fps", "30"]);
    assert!(ok.status.success(), "{}", text(&ok.stderr));
    assert!(bvh::load(&out).is_ok());
    std::fs::remove_dir_all(&d).unwrap();
}

/// A folder of bandai-like clips long enough to build (the walk fixture slowed 3x and 4x, named as Bandai
/// names its files), and a good cache built from it by the binary. Built once for the tests that need it.
fn built() -> &'static (PathBuf, PathBuf, PathBuf) {
    static BUILT: OnceLock<(PathBuf, PathBuf, PathBuf)> = OnceLock::new();
    BUILT.get_or_init(|| {
        let root = temp_dir("built");
        let folder = root.join("dataset-1");
        std::fs::create_dir_all(&folder).unwrap();
        let walk = bvh::load(&real("dataset-1_walk_normal_002.bvh")).unwrap();
        for (k, slow) in [3.0, 4.0].into_iter().enumerate() {
            let mut c = kinematics::resample(&walk, 30.0 * slow);
            c.frame_time = 1.0 / 30.0;
            bvh::write(&c, &folder.join(format!("dataset-1_walk_normal_{:03}.bvh", k + 1))).unwrap();
        }
        let cache = root.join("good.pwdata");
        let args = ["data", "build", "--profile", "bandai", folder.to_str().unwrap(), "-o", cache.to_str().unwrap()];
        let o = run(&args);
        assert!(o.status.success(), "the good build works: {}", text(&o.stderr));
        (root, folder, cache)
    })
}

#[test]
fn data_build_refuses_bad_requests_and_unwritable_outputs() {
    let (_, folder, _) = built();
    let d = temp_dir("build");
    let p = |p: &Path| p.display().to_string();
    let f = p(folder);
    let out = d.join("c.pwdata");
    let o = p(&out);
    let w = Some(d.as_path());
    mistake(&["data", "build", "--profile", "bandai", &p(&d.join("missing")), "-o", &o], "not a folder", w, None);
    mistake(&["data", "build", "--profile", "bandai", &p(&real("STRUTTING-2.bvh")), "-o", &o], "not a folder", w, None);
    mistake(&["data", "build", "--profile", "nosuch", &f, "-o", &o], "unknown profile", w, None);
    mistake(&["data", "build", "--profile", "/dev/zero", &f, "-o", &o], "not a regular file", w, None);
    mistake(&["data", "build", "--profile", "bandai", &f], "--output", w, None);
    mistake(&["data", "build", "--profile", "bandai", "-o", &o], "FOLDERS", w, None);
    for (flag, value, expect) in [
        ("--pae-step", "0", "--pae-step"),
        ("--pae-step", "abc", "--pae-step"),
        ("--pae-step", "-1", "-1"),
        ("--seed", "abc", "--seed"),
        ("--seed", "1e3", "--seed"),
        ("--time-scale", "1000", "--time-scale"),
        ("--time-scale", "nan", "--time-scale"),
        ("--pae-input", "nosuch", "--pae-input"),
    ] {
        mistake(&["data", "build", "--profile", "bandai", &f, "-o", &o, flag, value], expect, w, None);
    }
    // A folder without BVH files, and one whose files cannot be used.
    mistake(&["data", "build", "--profile", "bandai", &p(&d), "-o", &o], "no .bvh files", w, None);
    mistake(&["data", "build", "--profile", "bandai", &p(&real("")), "-o", &o], "no usable clip", w, None);
    // The output is an input file, or another file that is not a cache: never overwritten.
    let input = folder.join("dataset-1_walk_normal_001.bvh");
    mistake(
        &["data", "build", "--profile", "bandai", &f, "-o", &p(&input)],
        "refusing to overwrite",
        None,
        Some(&input),
    );
    mistake(
        &["data", "build", "--profile", "bandai", &f, "-o", &p(&input), "--force"],
        "refusing to overwrite",
        None,
        Some(&input),
    );
    // The output is a stale cache (an older version) and the rebuild fails: one line, the old cache kept.
    let (_, _, good) = built();
    let stale = d.join("stale.pwdata");
    let mut old = std::fs::read(good).unwrap();
    old[8..12].copy_from_slice(&0u32.to_le_bytes());
    std::fs::write(&stale, &old).unwrap();
    mistake(
        &["data", "build", "--profile", "bandai", &p(&real("")), "-o", &p(&stale)],
        "no usable clip",
        w,
        Some(&stale),
    );
    // Unwritable outputs: a folder, under a regular file, in /proc, in a missing folder.
    mistake(&["data", "build", "--profile", "bandai", &f, "-o", &p(&d)], "", w, None);
    let blocker = d.join("file");
    std::fs::write(&blocker, b"x").unwrap();
    let w_after = Some(d.as_path());
    mistake(
        &["data", "build", "--profile", "bandai", &f, "-o", &p(&blocker.join("c.pwdata"))],
        "cannot",
        w_after,
        Some(&blocker),
    );
    mistake(
        &["data", "build", "--profile", "bandai", &f, "-o", "/proc/phasewise-cli-test.pwdata"],
        "cannot",
        None,
        None,
    );
    mistake(
        &["data", "build", "--profile", "bandai", &f, "-o", &p(&d.join("no/such/c.pwdata"))],
        "cannot write",
        w_after,
        None,
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn data_info_refuses_old_truncated_damaged_and_foreign_caches() {
    let (_, _, cache) = built();
    let d = temp_dir("info");
    let p = |p: &Path| p.display().to_string();
    let good = std::fs::read(cache).unwrap();
    let ok = run(&["data", "info", &p(cache)]);
    assert!(ok.status.success(), "{}", text(&ok.stderr));
    let ok = run(&["data", "info", &p(cache), "--json"]);
    assert!(ok.status.success() && serde_json::from_slice::<serde_json::Value>(&ok.stdout).is_ok());

    let write = |name: &str, bytes: &[u8]| {
        let path = d.join(name);
        std::fs::write(&path, bytes).unwrap();
        p(&path)
    };
    mistake(&["data", "info", &p(&d.join("missing.pwdata"))], "cannot read", None, None);
    mistake(&["data", "info", &p(&d)], "cannot read", None, None);
    mistake(&["data", "info", "/dev/zero"], "not a regular file", None, None);
    mistake(&["data", "info", &p(&real("STRUTTING-2.bvh"))], "not a phasewise dataset cache", None, None);
    mistake(&["data", "info", &write("empty.pwdata", b"")], "not a phasewise dataset cache", None, None);
    mistake(&["data", "info", &write("magic.pwdata", &good[..8])], "damaged", None, None);

    // An older format version (the header says 0): refused with the rebuild command.
    let mut old = good.clone();
    old[8..12].copy_from_slice(&0u32.to_le_bytes());
    let line = mistake(&["data", "info", &write("old.pwdata", &old)], "format version 0", None, None);
    assert!(line.contains("phasewise data build"), "says how to rebuild: {line}");
    // Truncated at several offsets, and one flipped byte in the header, the table and the payload.
    for cut in [12, 39, 40, 41, 100, good.len() / 2, good.len() - 9, good.len() - 1] {
        mistake(&["data", "info", &write("cut.pwdata", &good[..cut])], "damaged", None, None);
    }
    for at in [20, 44, good.len() / 2, good.len() - 3] {
        let mut b = good.clone();
        b[at] ^= 0x10;
        mistake(&["data", "info", &write("flip.pwdata", &b)], "damaged", None, None);
    }
    // Random bytes after a valid magic, and a well-formed container without the dataset's sections.
    let mut s = 0x2545_F491_4F6C_DD1Du64;
    let mut junk = b"PWDATA\r\n".to_vec();
    junk.extend((0..1000).map(|_| {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        s as u8
    }));
    mistake(&["data", "info", &write("junk.pwdata", &junk)], "", None, None);
    let mut c = CacheFile::default();
    c.set("meta", Dtype::Bytes, b"{}".to_vec());
    mistake(&["data", "info", &write("partial.pwdata", &c.to_bytes())], "meta", None, None);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn eval_refuses_another_rig_and_a_missing_report_folder_before_scoring() {
    // A 100STYLE-rig clip against the shipped bandai bundle: the model refuses the skeleton with a message
    // (this panicked inside the model before the eval asked each method about every sample's rig).
    let d = temp_dir("eval");
    let data = d.join("swim");
    std::fs::create_dir_all(&data).unwrap();
    std::fs::copy(real("Swimming_FR_first240.bvh"), data.join("Swimming_FR_first240.bvh")).unwrap();
    let p = |p: &Path| p.display().to_string();
    let models = p(&repo().join("assets/models"));
    let base = ["eval", "--profile", "100style", "--lengths", "10", "--model", &models];
    let mut args = base.to_vec();
    let data_s = p(&data);
    args.extend(["--data", &data_s, "--methods", "phasewise"]);
    let line = mistake(&args, "cannot run", Some(&d), None);
    assert!(line.contains("21 joints") && line.contains("23 joints"), "the message says what differs: {line}");
    // A report into a folder that does not exist fails at once, not after the scoring.
    let report = p(&d.join("nosuch/report.md"));
    let mut args = base.to_vec();
    args.extend(["--data", &data_s, "--methods", "interpolation", "--report", &report]);
    mistake(&args, "does not exist", Some(&d), None);
}

/// `train sampler`'s schedule, length and fine-tune options are checked before any data is read: each
/// mistake is one line naming the option, and no output folder appears.
#[test]
fn train_sampler_refuses_bad_rates_lengths_and_schedules() {
    let dir = temp_dir("train-sampler-options");
    let out = dir.join("run");
    let out_s = out.to_str().unwrap();
    let base = ["train", "sampler", "--data", "nosuch.cache", "--moe", "nosuch-moe", "-o", out_s];
    fn with<'a>(base: &[&'a str], extra: &[&'a str]) -> Vec<&'a str> {
        base.iter().chain(extra).copied().collect()
    }
    for (extra, expect) in [
        (&["--max-len", "10"][..], "--max-len"),
        (&["--max-len", "100000"], "--max-len"),
        (&["--max-len", "three"], "invalid value"),
        (&["--lr", "0"], "--lr"),
        (&["--lr", "NaN"], "--lr"),
        (&["--lr", "2"], "--lr"),
        (&["--lr", "1e-4", "--decay-from", "1", "--decay-until", "10", "--final-lr", "1e-3"], "--final-lr"),
        (&["--decay-from", "10", "--decay-until", "5"], "--decay-until"),
        (&["--final-lr", "1e-5"], "--decay-from"),
        (&["--long-share", "0.5"], "--max-len"),
        (&["--max-len", "40", "--long-share", "0.5"], "--long-share"),
        (&["--max-len", "160", "--long-share", "1.5"], "--long-share"),
    ] {
        mistake(&with(&base, extra), expect, Some(&dir), None);
        assert!(!out.exists(), "{extra:?} created the output folder");
    }
    // The same options, valid, get as far as the missing dataset.
    mistake(
        &with(&base, &["--max-len", "160", "--lr", "1e-4", "--decay-from", "0", "--decay-until", "9"]),
        "nosuch.cache",
        Some(&dir),
        None,
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// `checkpoint relocate` rewrites the paths a checkpoint's config names and leaves every weight as it was
/// (`checkpoint diff` reports 0); a prefix with a quote, or a file that is not a checkpoint, is refused with the
/// file untouched.
#[test]
fn checkpoint_relocate_rewrites_paths_and_keeps_the_weights() {
    let d = temp_dir("relocate");
    let shipped = repo().join("assets/models/phasewise-2part/sampler.safetensors");
    let moved = d.join("sampler.safetensors");
    std::fs::copy(&shipped, &moved).unwrap();
    let (p, m) = (shipped.to_str().unwrap(), moved.to_str().unwrap());
    let o = run(&["checkpoint", "relocate", m, "--from", "assets/models/", "--to", "models/"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stdout).contains("rewritten"), "{}", text(&o.stdout));
    let header = |f: &Path| {
        let b = std::fs::read(f).unwrap();
        let n = u64::from_le_bytes(b[..8].try_into().unwrap()) as usize;
        String::from_utf8_lossy(&b[8..8 + n]).into_owned()
    };
    let (before, after) = (header(&shipped), header(&moved));
    assert!(before.contains("assets/models/phasewise-2part/moe.safetensors"), "the fixture names its BPMoE");
    assert!(!after.contains("assets/models/") && after.contains("models/phasewise-2part/moe.safetensors"));
    let o = run(&["checkpoint", "diff", p, m, "--json"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let last = text(&o.stdout).lines().last().unwrap().to_string();
    assert_eq!(last, r#"{"max_abs":0.0,"max_rel":0.0}"#, "the weights changed");
    // Nothing left to rewrite: the file is left as it is.
    let again = std::fs::read(&moved).unwrap();
    let o = run(&["checkpoint", "relocate", m, "--from", "assets/models/", "--to", "models/"]);
    assert!(o.status.success() && text(&o.stdout).contains("unchanged"));
    assert_eq!(std::fs::read(&moved).unwrap(), again);
    mistake(&["checkpoint", "relocate", m, "--from", "a\"b", "--to", "x/"], "quote", Some(&d), Some(&moved));
    let readme = d.join("README.md");
    std::fs::copy(repo().join("README.md"), &readme).unwrap();
    let r = readme.to_str().unwrap();
    mistake(
        &["checkpoint", "relocate", r, "--from", "/", "--to", "x/"],
        "cannot read the checkpoint",
        Some(&d),
        Some(&readme),
    );
}
