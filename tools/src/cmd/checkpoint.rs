//! `phasewise checkpoint diff A B [--json]`: how far apart two checkpoints (or two bundles, or two run
//! directories) are, slot by slot: the largest absolute and relative difference of each weight slot, and over
//! all slots. For checking that two runs that should agree (the same seed on 1 and on N processes, a run and
//! its resumed twin) do.
//!
//! `phasewise checkpoint relocate FILE... --from PREFIX --to PREFIX`: rewrite the paths a checkpoint's config
//! names (the data, the BPMoE, the estimator a run was trained with) after the run directory moved, or before a
//! model is shared, so that its provenance does not carry one machine's folders. The weights are untouched.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use phasewise::io::checkpoint::{Checkpoint, CHECKPOINT_FILE, MODEL_FILE, OPTIM_PREFIX};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Sub,
}

#[derive(clap::Subcommand)]
enum Sub {
    /// The per-slot largest absolute and relative difference of two checkpoints, run directories or bundles.
    Diff(DiffArgs),
    /// Rewrite a path prefix in the config of .safetensors checkpoints (the weights are untouched). Run it on
    /// a run's files before `phasewise bundle`: a bundle's model.toml records each file's digest.
    Relocate(RelocateArgs),
}

#[derive(clap::Args)]
pub struct RelocateArgs {
    /// The .safetensors files to rewrite in place (atomically).
    #[arg(required = true)]
    files: Vec<PathBuf>,
    /// The prefix to replace, e.g. `/home/me/runs/`.
    #[arg(long)]
    from: String,
    /// What it becomes, e.g. `runs/`.
    #[arg(long)]
    to: String,
}

#[derive(clap::Args)]
pub struct DiffArgs {
    /// A .safetensors checkpoint, a training run's directory (its model.safetensors, else its
    /// checkpoint.safetensors) or a model bundle's directory (every .safetensors in it).
    a: PathBuf,
    /// The same for the other side.
    b: PathBuf,
    /// One JSON object per line: `{"slot", "max_abs", "max_rel"}` per slot, then `{"max_abs", "max_rel"}` over
    /// all slots.
    #[arg(long)]
    json: bool,
    /// Compare the optimizer's moments too (the `optim.*` tensors of a training checkpoint; a run directory
    /// then means its checkpoint.safetensors).
    #[arg(long)]
    optim: bool,
}

/// The tensors of a side, as `(slot, shape, values)` sorted by slot; a bundle's slots are `<file>:<slot>`.
fn tensors(path: &Path, optim: bool) -> anyhow::Result<Vec<(String, Vec<usize>, Vec<f32>)>> {
    let open = |p: &Path| Checkpoint::open(p).with_context(|| format!("cannot read the checkpoint {}", p.display()));
    let keep = |t: &(String, Vec<usize>, Vec<f32>)| optim || !t.0.starts_with(OPTIM_PREFIX);
    if path.is_file() {
        return Ok(open(path)?.tensors().into_iter().filter(keep).collect());
    }
    if !path.is_dir() {
        bail!("{}: no such file or directory; pass a .safetensors file, a run directory or a bundle", path.display());
    }
    // The moments are in the training checkpoint only; the weights are the final model's where there is one.
    let order = if optim { [CHECKPOINT_FILE, MODEL_FILE] } else { [MODEL_FILE, CHECKPOINT_FILE] };
    for f in order {
        if path.join(f).is_file() && !path.join("model.toml").is_file() {
            return Ok(open(&path.join(f))?.tensors().into_iter().filter(keep).collect());
        }
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .with_context(|| format!("cannot list {}", path.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "safetensors"))
        .collect();
    files.sort();
    if files.is_empty() {
        bail!(
            "{} holds no .safetensors file; pass a checkpoint, a run directory (with {MODEL_FILE} or {CHECKPOINT_FILE}) \
             or a bundle",
            path.display()
        );
    }
    let mut out = Vec::new();
    for f in files {
        let file = f.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        out.extend(open(&f)?.tensors().into_iter().filter(keep).map(|(n, s, v)| (format!("{file}:{n}"), s, v)));
    }
    Ok(out)
}

/// Largest `|a - b|` and largest `|a - b| / max(|a|, |b|)` (0 where both are 0), in f64.
fn slot_diff(a: &[f32], b: &[f32]) -> (f64, f64) {
    let (mut abs, mut rel) = (0.0f64, 0.0f64);
    for (&x, &y) in a.iter().zip(b) {
        let d = (x as f64 - y as f64).abs();
        let m = (x as f64).abs().max((y as f64).abs());
        abs = abs.max(d);
        if m > 0.0 {
            rel = rel.max(d / m);
        }
    }
    (abs, rel)
}

fn diff(a: DiffArgs) -> anyhow::Result<()> {
    let (ta, tb) = (tensors(&a.a, a.optim)?, tensors(&a.b, a.optim)?);
    let names = |t: &[(String, Vec<usize>, Vec<f32>)]| t.iter().map(|x| x.0.clone()).collect::<Vec<_>>();
    let (na, nb) = (names(&ta), names(&tb));
    if na != nb {
        let only = |x: &[String], y: &[String]| -> Vec<String> {
            x.iter().filter(|n| !y.contains(n)).take(4).cloned().collect()
        };
        bail!(
            "the two hold different slots ({} in {}, {} in {}; only in the first: {:?}, only in the second: {:?}); \
             compare checkpoints of the same model",
            na.len(),
            a.a.display(),
            nb.len(),
            a.b.display(),
            only(&na, &nb),
            only(&nb, &na)
        );
    }
    let (mut all_abs, mut all_rel) = (0.0f64, 0.0f64);
    let mut rows = Vec::with_capacity(ta.len());
    for ((name, sa, va), (_, sb, vb)) in ta.iter().zip(&tb) {
        if sa != sb {
            bail!(
                "slot {name} is {sa:?} in {} but {sb:?} in {}; compare checkpoints of the same model",
                a.a.display(),
                a.b.display()
            );
        }
        let (abs, rel) = slot_diff(va, vb);
        all_abs = all_abs.max(abs);
        all_rel = all_rel.max(rel);
        rows.push((name, abs, rel));
    }
    if a.json {
        // Written by hand to keep the documented key order (serde_json's objects sort their keys).
        let num = |v: f64| serde_json::Value::from(v).to_string();
        for (slot, abs, rel) in &rows {
            println!(
                r#"{{"slot":{},"max_abs":{},"max_rel":{}}}"#,
                serde_json::Value::from(slot.as_str()),
                num(*abs),
                num(*rel)
            );
        }
        println!(r#"{{"max_abs":{},"max_rel":{}}}"#, num(all_abs), num(all_rel));
    } else {
        let w = rows.iter().map(|r| r.0.len()).max().unwrap_or(4).max(4);
        println!("{:w$}  {:>12}  {:>12}", "slot", "max_abs", "max_rel");
        for (slot, abs, rel) in &rows {
            println!("{slot:w$}  {abs:>12.4e}  {rel:>12.4e}");
        }
        println!("{:w$}  {all_abs:>12.4e}  {all_rel:>12.4e}", format!("all {} slots", rows.len()));
    }
    Ok(())
}

/// Replace every `"PREFIX` at the start of a JSON string in `config` (also inside JSON nested as an escaped
/// string) by `"TO`; returns the new config and the count. A prefix is only matched where a string starts, so a
/// path that merely contains it elsewhere is left alone.
fn relocate_config(config: &str, from: &str, to: &str) -> (String, usize) {
    let mut out = String::with_capacity(config.len());
    let mut count = 0;
    let mut rest = config;
    while let Some(i) = rest.find(from) {
        let (head, tail) = rest.split_at(i);
        out.push_str(head);
        if head.ends_with('"') {
            out.push_str(to);
            count += 1;
        } else {
            out.push_str(from);
        }
        rest = &tail[from.len()..];
    }
    out.push_str(rest);
    (out, count)
}

fn relocate(a: RelocateArgs) -> anyhow::Result<()> {
    for (name, s) in [("--from", &a.from), ("--to", &a.to)] {
        if s.contains(['"', '\\']) || s.chars().any(char::is_control) {
            bail!("{name} {s:?} holds a quote, a backslash or a control character; pass a plain path prefix");
        }
    }
    if a.from.is_empty() {
        bail!("--from is empty; pass the prefix to replace, e.g. --from /home/me/runs/");
    }
    for f in &a.files {
        let ck = Checkpoint::open(f).with_context(|| format!("cannot read the checkpoint {}", f.display()))?;
        let (config, n) = relocate_config(ck.config(), &a.from, &a.to);
        if n == 0 {
            println!("{}: no path starts with {:?}; unchanged", f.display(), a.from);
            continue;
        }
        // A config that was JSON stays JSON (the prefixes hold no character that JSON escapes).
        if serde_json::from_str::<serde_json::Value>(ck.config()).is_ok() {
            serde_json::from_str::<serde_json::Value>(&config)
                .with_context(|| format!("{}: the rewritten config is not JSON; nothing was written", f.display()))?;
        }
        let bytes = ck.with_config(&config)?;
        phasewise::io::checkpoint::write_atomic(f, &bytes)?;
        println!("{}: {n} path(s) rewritten", f.display());
    }
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Sub::Diff(a) => diff(a),
        Sub::Relocate(a) => relocate(a),
    }
}

#[cfg(test)]
mod tests {
    use super::{relocate_config, slot_diff};

    #[test]
    fn relocation_rewrites_only_where_a_string_starts() {
        let c = r#"{"data":"/w/runs/a.cache","note":"see /w/runs/x","m":"{\"moe\":\"/w/runs/moe\"}"}"#;
        let (out, n) = relocate_config(c, "/w/runs/", "runs/");
        assert_eq!(n, 2);
        assert_eq!(out, r#"{"data":"runs/a.cache","note":"see /w/runs/x","m":"{\"moe\":\"runs/moe\"}"}"#);
        assert_eq!(relocate_config(c, "/elsewhere/", "x/"), (c.to_string(), 0));
    }

    #[test]
    fn relative_difference_is_over_the_larger_magnitude() {
        assert_eq!(slot_diff(&[1.0, 0.0, -2.0], &[1.0, 0.0, -2.0]), (0.0, 0.0));
        let (abs, rel) = slot_diff(&[1.0, 4.0], &[1.5, 4.0]);
        assert_eq!((abs, rel), (0.5, 0.5 / 1.5));
        // Both zero: no relative difference, not NaN.
        assert_eq!(slot_diff(&[0.0], &[0.0]).1, 0.0);
    }
}
