//! The commands that write the docs' tables still run and still print tables of the shape the docs show (not
//! their figures): `tools/scripts/eval-tables.sh` on the shipped clips with the shipped 2-part bundle (2
//! windows, one length), and `tools/scripts/bench-tables.sh` in its quick mode.

#[path = "support/cli.rs"]
mod cli;

use cli::{repo, temp_dir, text, BIN};
use std::process::Command;

/// The row labels of a report's method tables (those headed `| Method |`), in order, without repeats.
fn labels(md: &str) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    let mut in_table = false;
    for l in md.lines() {
        if l.starts_with("| Method |") {
            in_table = true;
        } else if !l.starts_with('|') {
            in_table = false;
        } else if in_table && !l.starts_with("|---") {
            let label = l.trim_start_matches("| ").split(" |").next().unwrap_or("").to_string();
            if !out.contains(&label) {
                out.push(label);
            }
        }
    }
    out
}

#[test]
fn the_eval_table_generator_writes_the_reports_the_evaluation_doc_links() {
    let out = temp_dir("eval-tables");
    let o = Command::new(repo().join("tools/scripts/eval-tables.sh"))
        .arg(repo().join("assets/clips"))
        .arg(&out)
        .current_dir(repo())
        .env("PHASEWISE", BIN)
        .env("MODEL", repo().join("assets/models"))
        .env("PARTS", "2 5")
        .env("SETS", "seen")
        .env("LENGTHS", "10")
        .env("MAX_WINDOWS", "2")
        .env("NO_COLOR", "1")
        .output()
        .expect("sh runs the script");
    assert!(o.status.success(), "eval-tables.sh failed:\n{}{}", text(&o.stdout), text(&o.stderr));
    // The 5-part bundle does not ship: skipped with a note, not an error.
    assert!(
        text(&o.stderr).contains("no bundle") && text(&o.stderr).contains("phasewise-5part"),
        "{}",
        text(&o.stderr)
    );
    assert!(!out.join("phasewise-5part.md").exists());
    let read = |f: &str| std::fs::read_to_string(out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
    let online = read("phasewise-2part.md");
    assert!(
        online.contains("| Method | NPSS 10 | L2P 10 | MPJPE-cm 10 | skating 10 |"),
        "the Table 1 layout:\n{online}"
    );
    let want = ["GT", "interpolation", "phasewise 2-part", "phasewise 2-part + land", "phasewise 2-part + track+land"];
    assert_eq!(labels(&online), want, "{online}");
    assert!(online.contains("Context phases: `online`"), "{online}");
    // The committed current report has the same rows (its figures are a full run's).
    let committed = std::fs::read_to_string(repo().join("docs/evaluation/phasewise-2part.md")).unwrap();
    assert_eq!(labels(&committed)[..want.len()], want, "docs/evaluation/phasewise-2part.md");
    let centred = read("phasewise-2part_centered.md");
    assert_eq!(labels(&centred), ["GT", "interpolation", "phasewise 2-part"], "{centred}");
    assert!(centred.contains("READS UP TO 30 FRAMES AFTER THE CONTEXT"), "the centred report says so:\n{centred}");
    // JSON rows: kind, parts and the corrections list.
    let rows: Vec<serde_json::Value> =
        read("phasewise-2part.jsonl").lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let lists: Vec<String> = rows.iter().map(|r| r["corrections"].to_string()).collect();
    assert_eq!(lists, ["[]", "[]", "[]", "[\"land\"]", "[\"track\",\"land\"]"], "{rows:?}");
    assert!(rows.iter().all(|r| r["windows"].as_u64() == Some(2) && r["length"] == 10), "{rows:?}");
    assert!(out.join("phasewise-2part_seen.png").is_file());
}

#[test]
fn the_bench_table_generator_prints_its_tables_in_quick_mode() {
    let out = temp_dir("bench-tables").join("tables");
    let o = Command::new(repo().join("tools/scripts/bench-tables.sh"))
        .arg(&out)
        .args(["gemm", "infer"])
        .env("PHASEWISE", BIN)
        .env("QUICK", "1")
        .env("NO_COLOR", "1")
        .output()
        .expect("sh runs the script");
    assert!(o.status.success(), "bench-tables.sh failed:\n{}{}", text(&o.stdout), text(&o.stderr));
    let gemm = std::fs::read_to_string(out.join("gemm.txt")).unwrap();
    let head = gemm.lines().find(|l| l.starts_with("shape")).unwrap_or_else(|| panic!("no table header:\n{gemm}"));
    for col in ["m", "n", "k", "op", "GFLOP/s", "x mm", "%peak"] {
        assert!(head.split_whitespace().any(|c| c == col) || head.contains(col), "column {col}: {head}");
    }
    assert!(gemm.lines().any(|l| l.starts_with("enc222x512.fwd")), "a model shape's row:\n{gemm}");
    let infer = std::fs::read_to_string(out.join("infer.txt")).unwrap();
    assert!(
        infer.lines().any(|l| l.starts_with("infer small B=1") && l.contains("ms/frame") && l.contains("roofline")),
        "a batch-1 row against its roofline:\n{infer}"
    );
    // An unknown benchmark is refused, naming the valid ones.
    let o = Command::new(repo().join("tools/scripts/bench-tables.sh")).arg(&out).arg("gemv").output().unwrap();
    assert!(!o.status.success() && text(&o.stderr).contains("gemm, infer, train"), "{}", text(&o.stderr));
}
