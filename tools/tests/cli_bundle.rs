//! `phasewise bundle` end to end: three training output directories in, a bundle that loads out; mistakes get
//! one `error: ` line and a non-zero exit code, and write no bundle.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use phasewise::api::{testing, Model};
use phasewise::motion::bvh;

const BIN: &str = env!("CARGO_BIN_EXE_phasewise");

fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).env("NO_COLOR", "1").output().expect("the phasewise binary runs")
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-bundle-{tag}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Training-style directories (`<dir>/{pae,moe,sampler}/model.safetensors`) holding a tiny bundle's networks.
fn training_dirs(dir: &Path, parts: usize) -> [PathBuf; 3] {
    let walk = bvh::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/clips/dataset-2_walk_normal_013.bvh"))
        .unwrap();
    let b = testing::tiny_bundle("bandai", &walk, parts, 4).unwrap();
    let out = [dir.join(format!("pae{parts}")), dir.join(format!("moe{parts}")), dir.join(format!("sampler{parts}"))];
    for (d, bytes) in out.iter().zip([&b.pae, &b.moe, &b.sampler]) {
        std::fs::create_dir_all(d).unwrap();
        std::fs::write(d.join("model.safetensors"), bytes).unwrap();
    }
    out
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn one_error_line(o: &Output, expect: &str) {
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "succeeded: {err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.starts_with("error: ") && err.contains(expect), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bundle_packs_three_training_dirs_and_refuses_mismatches() {
    let dir = temp_dir("pack");
    let [pae, moe, sampler] = training_dirs(&dir, 2);
    let out = dir.join("phasewise-2part");
    let o = run(&["bundle", "--pae", s(&pae), "--moe", s(&moe), "--sampler", s(&sampler), "-o", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(stdout.contains("wrote bundle phasewise-2part") && stdout.contains("arms, rest"), "{stdout}");
    let m = Model::load(&out).unwrap();
    assert_eq!(m.manifest().name, "phasewise-2part");
    // No path of this machine in the manifest: only the training directories' own names.
    let toml = std::fs::read_to_string(out.join("model.toml")).unwrap();
    assert!(!toml.contains(s(&dir)), "{toml}");
    assert!(toml.contains("from pae2/model.safetensors"), "{toml}");

    // A 1-part PAE with the 2-part BPMoE and sampler.
    let [pae1, _, _] = training_dirs(&dir, 1);
    let bad = dir.join("mixed");
    let o = run(&["bundle", "--pae", s(&pae1), "--moe", s(&moe), "--sampler", s(&sampler), "-o", s(&bad)]);
    one_error_line(&o, "do not fit together");
    assert!(!bad.exists(), "a failed bundle left {}", bad.display());
    // A missing directory, and a directory without a checkpoint.
    let o = run(&["bundle", "--pae", s(&dir.join("nope")), "--moe", s(&moe), "--sampler", s(&sampler), "-o", s(&bad)]);
    one_error_line(&o, "nope");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let o = run(&["bundle", "--pae", s(&pae), "--moe", s(&empty), "--sampler", s(&sampler), "-o", s(&bad)]);
    one_error_line(&o, "no model.safetensors or checkpoint.safetensors");
    // The PAE given as the sampler.
    let o = run(&["bundle", "--pae", s(&pae), "--moe", s(&moe), "--sampler", s(&pae), "-o", s(&bad)]);
    one_error_line(&o, "not a motion-sampler model");
    assert!(!bad.exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// A fine-tuned sampler's provenance says so: the manifest names the long curriculum, the extra losses, the
/// context phase estimator and the weights it started from (their folder and file only, never the training
/// machine's path).
#[test]
fn bundle_names_a_fine_tune_and_its_long_curriculum() {
    use phasewise::io::checkpoint::{self, Checkpoint};
    use phasewise::models::sampler::{Sampler, SamplerConfig};
    let dir = temp_dir("finetune");
    let [pae, moe, sampler] = training_dirs(&dir, 2);
    let file = sampler.join("model.safetensors");
    let ck = Checkpoint::open(&file).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(ck.config()).unwrap();
    let model = v.get_mut("model").unwrap_or_else(|| panic!("a shared-loop config: {}", ck.config()));
    let cfg: SamplerConfig = serde_json::from_value(model["config"].clone()).unwrap();
    model["max_len"] = 160.into();
    model["hip_turn_weight"] = 10.0.into();
    model["first_frame_weight"] = 4.0.into();
    model["last_root_weight"] = 8.0.into();
    model["detach_hip_rotation"] = true.into();
    model["context_phase"] = s(&dir.join("runs/cp")).into();
    model["init_from"] =
        serde_json::json!({ "file": s(&dir.join("runs/d16300/checkpoint.safetensors")), "step": 16300 });
    let mut p = phasewise::params::Params::new();
    let _ = Sampler::new(&mut p, cfg, &mut phasewise::rng::Rng::new(0));
    ck.load_into(&mut p, |_| Ok(())).unwrap();
    checkpoint::save(&file, &p, &v.to_string(), None).unwrap();

    let out = dir.join("phasewise-2part");
    let o = run(&["bundle", "--pae", s(&pae), "--moe", s(&moe), "--sampler", s(&sampler), "-o", s(&out)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let toml = std::fs::read_to_string(out.join("model.toml")).unwrap();
    let line = toml.lines().find(|l| l.starts_with("sampler = ")).unwrap();
    assert!(line.contains("--max-len 160"), "{line}");
    assert!(
        line.contains(
            "--hip-turn-weight 10 --first-frame-weight 4 --last-root-weight 8 --detach-hip-rotation --context-phase,"
        ),
        "{line}"
    );
    assert!(!line.contains("--root-weight"), "only the options the run set: {line}");
    assert!(line.contains("fine-tuned from d16300/checkpoint.safetensors (step 16300)"), "{line}");
    assert!(!toml.contains(s(&dir)), "{toml}");
    assert!(Model::load(&out).is_ok());
    let _ = std::fs::remove_dir_all(&dir);
}
