//! The report with model rows, made with fake in-betweeners named as the phasewise models are (`MethodSpec`;
//! each the
//! interpolation baseline with its root pushed sideways by its own known offset, so the ranking is known):
//! parallel scoring over windows gives the same rows for any worker count, and the markdown has the paper's
//! Tables 1-3 with the model rows on the seen, unseen and part-modified sets.

use phasewise::api::Corrections;
use phasewise::data::window::WindowKind;
use phasewise::data::{Dataset, Split};
use phasewise::eval::method::{Inbetweener, Interpolation, Kind, MethodSpec, Query};
use phasewise::eval::pose::Pose;
use phasewise::eval::protocol::{self, L2pNorm, StylePool, TestSet};
use phasewise::eval::report::{self, ReportMeta};
use phasewise::eval::run::{self, Row, GROUND_TRUTH};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

mod fixture_support;

use fixture_support::write_three_styles;

/// Three styles from the real fixtures (as tests/eval_protocol.rs), every clip test data.
fn data() -> &'static Dataset {
    static DS: OnceLock<Dataset> = OnceLock::new();
    DS.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("phasewise-eval-report-{}", std::process::id())).join("dataset-1");
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        write_three_styles(&d);
        let (ds, _) = protocol::load_data(&d, "bandai", &|_, _| {}).unwrap_or_else(|e| panic!("{e}"));
        let _ = std::fs::remove_dir_all(d.parent().unwrap());
        ds
    })
}

/// `seen`, an `unseen` stand-in (the same windows under that name: the report only reads set names) and the
/// three part-modified sets.
fn sets(lengths: &[usize]) -> Vec<TestSet> {
    let ds = data();
    let mut pool = StylePool::new(ds, Some(Split::Test));
    let seen = protocol::build_set("seen", "test split", ds, Split::Test, lengths, &mut pool, 7, None);
    let unseen = TestSet { name: "unseen".into(), description: "held-out style".into(), ..seen.clone() };
    let mods = protocol::modified_sets(&seen, &mut pool, &ds.parts["5"], 7);
    assert_eq!(mods.len(), 3);
    let mut v = vec![seen, unseen];
    v.extend(mods);
    v
}

fn norm() -> L2pNorm {
    L2pNorm::fit(data(), WindowKind::Manifold, Split::Test, "fixtures").expect("manifold windows")
}

/// Interpolation with the root moved `offset_cm` (+ a per-sample part from the seed, so a wrong seed would
/// show) along X: the larger the offset, the larger the position errors. Counts its calls.
struct Fake {
    spec: MethodSpec,
    offset_cm: f64,
    calls: Arc<AtomicUsize>,
}

impl Inbetweener for Fake {
    fn spec(&self) -> MethodSpec {
        self.spec.clone()
    }

    fn infill(&mut self, q: &Query) -> Vec<Pose> {
        self.calls.fetch_add(1, Ordering::Relaxed);
        let dx = self.offset_cm + 0.01 * (q.seed % 5) as f64;
        Interpolation
            .infill(q)
            .into_iter()
            .map(|mut p| {
                p.root.x += dx;
                p
            })
            .collect()
    }
}

/// The fakes' labels (`MethodSpec::label`) and offsets: the 2-part model is the best, its landed and
/// tracked variant the worst.
const FAKES: [(&str, f64); 5] = [
    ("phasewise 1-part", 3.0),
    ("phasewise 2-part", 1.0),
    ("phasewise 5-part", 2.0),
    ("motion_style", 4.0),
    ("phasewise 2-part + track+land", 5.0),
];

/// The spec labelled `label` (one of [`FAKES`]).
fn spec_of(label: &str) -> MethodSpec {
    let (kind, rest) = label.split_once(' ').unwrap_or((label, ""));
    let (parts, list) = rest.split_once(" + ").unwrap_or((rest, "none"));
    let corrections = Corrections::parse(list).unwrap();
    let spec = match kind {
        "motion_style" => MethodSpec { kind: Kind::MotionStyle, parts: None, corrections },
        _ => MethodSpec::phasewise(parts.trim_end_matches("-part").parse().unwrap(), corrections),
    };
    assert_eq!(spec.label(), label);
    spec
}

fn fake(label: &str, offset_cm: f64) -> (Fake, Arc<AtomicUsize>) {
    let calls = Arc::new(AtomicUsize::new(0));
    (Fake { spec: spec_of(label), offset_cm, calls: Arc::clone(&calls) }, calls)
}

fn score(label: &str, offset: f64, workers: usize, sets: &[TestSet]) -> (Vec<Row>, Vec<usize>) {
    let (mut fakes, counters): (Vec<Fake>, Vec<_>) = (0..workers).map(|_| fake(label, offset)).unzip();
    let mut refs: Vec<&mut (dyn Inbetweener + Send)> =
        fakes.iter_mut().map(|f| f as &mut (dyn Inbetweener + Send)).collect();
    let rows = run::evaluate_workers(&mut refs, sets, &data().parts, &norm(), 11, &|| {});
    (rows, counters.iter().map(|c| c.load(Ordering::Relaxed)).collect())
}

#[test]
fn scoring_over_windows_in_parallel_gives_the_same_rows_for_any_worker_count() {
    let sets = sets(&[10, 20]);
    let total: usize = sets.iter().flat_map(|s| s.samples.values()).map(Vec::len).sum();
    assert!(total > 10, "{total} windows");
    let (one, calls1) = score("phasewise 2-part", 1.0, 1, &sets);
    let (three, calls3) = score("phasewise 2-part", 1.0, 3, &sets);
    assert_eq!(one, three, "rows depend on the worker count");
    assert_eq!(calls1, vec![total]);
    // Every window infilled exactly once, spread over all three instances.
    assert_eq!(calls3.iter().sum::<usize>(), total);
    assert!(calls3.iter().all(|&c| c > 0), "an instance got no window: {calls3:?}");
    assert!(one.iter().all(|r| (r.method.as_str(), r.parts, r.corrections.is_empty()) == ("phasewise", Some(2), true)
        && r.metrics.mpjpe_cm.unwrap() > 0.0));
    // The single-instance entry point is the same computation.
    let (mut f, _) = fake("phasewise 2-part", 1.0);
    assert_eq!(run::evaluate(Some(&mut f), &sets, &data().parts, &norm(), 11, &|| {}), one);
}

/// The lines of the report between the heading starting with `from` and the next `## ` heading.
fn section<'a>(md: &'a str, from: &str) -> Vec<&'a str> {
    let mut lines = md.lines().skip_while(|l| !l.starts_with(from));
    let head = lines.next().unwrap_or_else(|| panic!("no section {from:?} in\n{md}"));
    std::iter::once(head).chain(lines.take_while(|l| !l.starts_with("## "))).collect()
}

fn rows_of(lines: &[&str], method: &str) -> usize {
    lines.iter().filter(|l| l.starts_with(&format!("| {method} |"))).count()
}

#[test]
fn the_report_has_tables_1_to_3_with_the_model_rows() {
    let lengths = [10, 20];
    let sets = sets(&lengths);
    let mut rows = run::evaluate(None, &sets, &data().parts, &norm(), 11, &|| {});
    for (name, offset) in FAKES {
        rows.extend(score(name, offset, 2, &sets).0);
    }
    let mut names = vec![GROUND_TRUTH.to_string()];
    names.extend(FAKES.iter().map(|f| f.0.to_string()));
    let meta = ReportMeta {
        title: "models".into(),
        sets: sets
            .iter()
            .map(|s| (s.name.clone(), s.description.clone(), s.samples.iter().map(|(&l, v)| (l, v.len(), 0)).collect()))
            .collect(),
        ..ReportMeta::default()
    };
    let md = report::markdown(&meta, &rows, &names, &lengths);

    // Table 1 on seen and unseen: every model a row, the GT row too; the 2-part fake (smallest offset) is the
    // bold best MPJPE.
    for set in ["seen", "unseen"] {
        let t1 = section(&md, &format!("## Table 1 layout: set `{set}`"));
        for (name, _) in FAKES {
            assert_eq!(
                rows_of(&t1, name),
                4,
                "{name} in Table 1 `{set}` (plus its skating-raw, position-split and along/across rows)"
            );
        }
        assert_eq!(rows_of(&t1, "GT"), 4);
        assert!(
            t1.iter().any(|l| l.starts_with("| Method | root-along-cm 10 | root-along-cm 20 | root-across-cm 10 | root-across-cm 20 | root-ahead-cm 10 |")),
            "{t1:?}"
        );
        // The position split: the root's error and the root-relative MPJPE of each length.
        assert!(t1.iter().any(|l| l.starts_with("| Method | root-cm 10 | root-cm 20 | local-MPJPE-cm 10 |")), "{t1:?}");
        let r2 = rows.iter().find(|r| r.label() == "phasewise 2-part" && r.set == set && r.length == 20).unwrap();
        let split_line = t1.iter().filter(|l| l.starts_with("| phasewise 2-part |")).nth(2).unwrap();
        let root_cell = format!("{:.3}", r2.metrics.root_cm.unwrap());
        assert!(split_line.contains(&root_cell), "{split_line} lacks {root_cell}");
        let best = rows.iter().find(|r| r.label() == "phasewise 2-part" && r.set == set && r.length == 10).unwrap();
        let cell = format!("**{:.3}**", best.metrics.mpjpe_cm.unwrap());
        let line = t1.iter().find(|l| l.starts_with("| phasewise 2-part |")).unwrap();
        assert!(line.contains(&cell), "{line} lacks {cell}");
        let other = t1.iter().find(|l| l.starts_with("| phasewise 1-part |")).unwrap();
        assert!(!other.contains(&cell), "{other}");
    }
    // Table 2: one block per metric and length group, each with every model on the three modified sets.
    let t2 = section(&md, "## Table 2 layout");
    assert!(t2
        .iter()
        .any(|l| l
            .starts_with("| Method | arms 10 | arms 20 | left_arm 10 | left_arm 20 | right_leg 10 | right_leg 20 |")));
    for (name, _) in FAKES {
        assert_eq!(rows_of(&t2, name), 4, "{name}: one row per metric block (NPSS, L2P, MPJPE, skating)");
    }
    // Table 3: the motion-based encoder against the 2- and 5-part models (not the 1-part one, not GT), on
    // every set.
    let t3 = section(&md, "## Table 3 layout");
    for set in ["seen", "unseen", "mod_arms", "mod_left_arm", "mod_right_leg"] {
        assert!(t3.contains(&format!("Set `{set}`:").as_str()), "Table 3 lacks set {set}");
    }
    assert_eq!(rows_of(&t3, "motion_style"), 5);
    assert_eq!(rows_of(&t3, "phasewise 2-part"), 5);
    assert_eq!(rows_of(&t3, "phasewise 5-part"), 5);
    assert_eq!(
        rows_of(&t3, "phasewise 1-part") + rows_of(&t3, "GT") + rows_of(&t3, "phasewise 2-part + track+land"),
        0
    );
    let motion_first = t3.iter().position(|l| l.starts_with("| motion_style |")).unwrap();
    let two_first = t3.iter().position(|l| l.starts_with("| phasewise 2-part |")).unwrap();
    assert!(motion_first < two_first, "the ablation row comes first, as in the paper");

    // Without the ablation method there is no Table 3.
    let no_motion: Vec<String> = names.iter().filter(|n| *n != "motion_style").cloned().collect();
    let md = report::markdown(&meta, &rows, &no_motion, &lengths);
    assert!(!md.contains("## Table 3 layout"));
    assert!(md.contains("## Table 1 layout: set `unseen`"));

    // A JSON row names its method by kind, parts and the corrections' list, in the order they run.
    let json = report::json_lines(&rows);
    let tl: serde_json::Value = json
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|v| v["corrections"].as_array().is_some_and(|c| !c.is_empty()))
        .expect("the track+land row");
    assert_eq!((tl["method"].as_str(), tl["parts"].as_u64()), (Some("phasewise"), Some(2)), "{tl}");
    assert_eq!(tl["corrections"], serde_json::json!(["track", "land"]), "{tl}");
    let gt: serde_json::Value = serde_json::from_str(json.lines().next().unwrap()).unwrap();
    assert_eq!((gt["method"].as_str(), gt["parts"].is_null()), (Some(GROUND_TRUTH), true), "{gt}");
    assert_eq!(gt["corrections"], serde_json::json!([]), "{gt}");
}
