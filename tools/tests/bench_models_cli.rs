//! `phasewise bench infer` end to end on the `small` config (`--quick`): every JSON line parses and each
//! measurement carries the fields the benchmarks report, with a positive, finite figure and roofline fraction. The
//! fraction is a ratio of two timings taken moments apart (the frame and the bandwidth/FMA probes), so it has
//! no upper bound here: on a loaded machine the probe can read a fifth of the idle bandwidth and the fraction
//! exceed 4 (measured in a CI run beside a training), and no test asserts a timing.
//! And a wrong `--config` is one `error:` line. (`bench train` runs for tens of seconds even with `--quick`; its
//! timings share this output code and are exercised by hand, see docs/BENCHMARKS.md. Its `--gemm-profile` is
//! tested on a small BPMoE batch, which takes seconds.)

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_phasewise");

#[test]
fn bench_infer_json_has_the_issue_fields() {
    let out = Command::new(BIN)
        .args(["bench", "infer", "--quick", "--json", "--config", "small"])
        .output()
        .expect("the phasewise binary runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "bench infer failed: {}", String::from_utf8_lossy(&out.stderr));
    let mut seen = std::collections::BTreeSet::new();
    for line in stdout.lines() {
        let v: serde_json::Value = serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"));
        if v["what"] != "infer" {
            continue;
        }
        for key in ["config", "batch", "threads", "dtype", "roofline_fraction"] {
            assert!(!v[key].is_null(), "{key} missing in {line}");
        }
        let batch = v["batch"].as_u64().unwrap();
        let figure = if batch == 1 { "ms_per_frame" } else { "char_frames_per_s" };
        let f = v[figure].as_f64().unwrap_or_else(|| panic!("{figure} missing in {line}"));
        assert!(f > 0.0 && f.is_finite(), "{line}");
        let r = v["roofline_fraction"].as_f64().unwrap();
        assert!(r > 0.0 && r.is_finite(), "roofline fraction {r} in {line}");
        seen.insert((batch, v["threads"].as_u64().unwrap(), v["dtype"].as_str().unwrap().to_string()));
    }
    for want in [(1, 1, "f32"), (1, 2, "f32"), (1, 1, "bf16"), (1, 2, "bf16"), (64, 1, "f32"), (64, 2, "f32")] {
        assert!(seen.contains(&(want.0, want.1, want.2.to_string())), "no measurement for {want:?}: {seen:?}");
    }
}

#[test]
fn bench_wrong_config_is_one_error_line() {
    for what in ["infer", "train"] {
        let out = Command::new(BIN).args(["bench", what, "--config", "huge"]).output().expect("runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success());
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.starts_with("error: ") && err.contains("small or paper"), "{err}");
    }
}

/// `bench train --gemm-profile` on the BPMoE at batch 8: one JSON row per GEMM shape of a one-thread step, whose
/// products add up to no more than the step that contains them; and the BPMoE's weight gradients come as one
/// product per weight over the whole rollout (depth = batch x 24 rollout steps), not one per frame of depth 8.
#[test]
fn bench_train_gemm_profile_tallies_the_bpmoe_step() {
    let out = Command::new(BIN)
        .args(["bench", "train", "--quick", "--json", "--stage", "bpmoe", "--batch", "8", "--gemm-profile"])
        .output()
        .expect("the phasewise binary runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "bench train failed: {}", String::from_utf8_lossy(&out.stderr));
    let rows: Vec<serde_json::Value> = stdout
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap_or_else(|e| panic!("not JSON ({e}): {l}")))
        .filter(|v| v["what"] == "train_gemm_profile")
        .collect();
    assert!(rows.len() >= 5, "too few shapes:\n{stdout}");
    let mut share = 0.0;
    for r in &rows {
        let calls = r["calls_per_step"].as_f64().unwrap();
        let s = r["s_per_step"].as_f64().unwrap();
        assert!(calls > 0.0 && s.is_finite() && s >= 0.0, "{r}");
        assert!(r["kind"] != "gemv", "the BPMoE at batch 8 has no matrix-vector product: {r}");
        share += r["share_of_step"].as_f64().unwrap();
    }
    assert!(share > 0.0 && share <= 1.0 + 1e-9, "the products take {share} of the step that contains them");
    let dw: Vec<_> = rows.iter().filter(|r| r["ta"] == "T" && r["tb"] == "N").collect();
    assert!(!dw.is_empty(), "no weight-gradient product (T x N):\n{stdout}");
    for r in dw {
        assert_eq!(r["k"].as_u64(), Some(8 * 24), "a weight gradient not stacked over the rollout: {r}");
        assert!(r["calls_per_step"].as_f64().unwrap() <= 2.0, "one product per weight: {r}");
    }
}
