//! `tools/scripts/train-bundle.sh` end to end on the shipped clips with a few steps a stage: every stage
//! runs in order and the bundle it packs loads; run again, it trains nothing; with a stage's final weights
//! gone but its checkpoint kept, it resumes that stage alone and packs the same bundle bytes.

#[path = "support/cli.rs"]
mod cli;

use cli::{repo, run, temp_dir, text, BIN};
use phasewise::api::Model;
use std::path::Path;
use std::process::{Command, Output};

fn script(cache: &Path, out: &Path) -> Output {
    Command::new("sh")
        .arg(repo().join("tools/scripts/train-bundle.sh"))
        .arg(cache)
        .arg(out)
        .env("PHASEWISE", BIN)
        .env("NO_COLOR", "1")
        .env("PAE_STEPS", "20")
        .env("CP_STEPS", "20")
        .env("MOE_STEPS", "10")
        .env("BASE_STEPS", "4")
        .env("BASE_DECAY_FROM", "2")
        .env("LONG_STEPS", "4")
        .env("LONG_DECAY_FROM", "2")
        // The shipped clips hold no 16 stretches of 170 frames of one style.
        .env("LONG_MAX_LEN", "40")
        .output()
        .expect("sh runs the script")
}

fn stages_run(o: &Output) -> Vec<String> {
    text(&o.stderr).lines().filter_map(|l| l.strip_prefix("train-bundle: ")).map(str::to_string).collect()
}

#[test]
fn the_training_script_runs_every_stage_resumes_and_packs_a_bundle_that_loads() {
    let dir = temp_dir("train-bundle");
    let cache = dir.join("clips.cache");
    let clips = repo().join("assets/clips");
    let o = run(&["data", "build", "--profile", "bandai", clips.to_str().unwrap(), "-o", cache.to_str().unwrap()]);
    assert!(o.status.success(), "data build: {}", text(&o.stderr));
    let out = dir.join("run");

    let first = script(&cache, &out);
    assert!(first.status.success(), "the script failed:\n{}", text(&first.stderr));
    let stages = stages_run(&first);
    let want = ["phase autoencoder", "labelling", "context-phase", "BPMoE", "sampler (small)", "sampler fine-tune"];
    for w in want {
        assert!(stages.iter().any(|s| s.starts_with(w)), "no stage `{w}` in {stages:?}");
    }
    let bundle = out.join("phasewise-2part");
    assert_eq!(text(&first.stdout).trim(), bundle.to_str().unwrap(), "stdout names the bundle");
    let model = Model::load(&bundle).unwrap_or_else(|e| panic!("the packed bundle does not load: {e}"));
    assert_eq!(model.part_names().len(), 2);
    assert!(model.has_context_phase_estimator(), "the bundle carries the estimator it was trained with");
    let sampler = std::fs::read(bundle.join("sampler.safetensors")).unwrap();

    let again = script(&cache, &out);
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert_eq!(stages_run(&again), [format!("packing {}", bundle.display())], "a finished run trains nothing");

    std::fs::remove_file(out.join("sampler-long/model.safetensors")).unwrap();
    let resumed = script(&cache, &out);
    assert!(resumed.status.success(), "{}", text(&resumed.stderr));
    let stages = stages_run(&resumed);
    assert!(stages[0].starts_with("sampler fine-tune") && stages.len() == 2, "{stages:?}");
    assert_eq!(std::fs::read(bundle.join("sampler.safetensors")).unwrap(), sampler, "the resumed stage differs");
}

#[test]
fn the_training_script_names_a_missing_cache() {
    let dir = temp_dir("train-bundle-missing");
    let o = script(&dir.join("nothing.cache"), &dir.join("run"));
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("no dataset cache") && text(&o.stderr).contains("data build"),
        "{}",
        text(&o.stderr)
    );
    assert!(!dir.join("run").exists(), "a failed start made the output folder");
}
