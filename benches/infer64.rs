//! Batch-B inference frames with CPU time next to wall time, for a machine shared with other work:
//! `cargo run --release --example infer64 -- [CONFIGS] [BATCH] [REPEATS] [SECONDS]`, positional, defaults
//! `small,paper 64 5 1.5`.
//!
//! Per (config, threads) it validates the runtime against `SamplerState::step` (as `phasewise bench infer`
//! does) and then, `repeats` times, runs frames for about `seconds` and prints the wall and the process CPU
//! seconds per frame (all threads, from `/proc/self/task/*/schedstat`, Linux only; 0 elsewhere), and the load
//! average at that moment. CPU seconds per frame are the work; wall is what a caller sees. The repeats of the
//! two thread counts are interleaved so that a change in load hits both.

use phasewise::bench::{self as rb, InferInputs, Model};
use phasewise::models::sampler::PartEdits;
use phasewise::runtime::{ExpertBlend, Precision, RuntimeOptions};
use std::time::Instant;

/// CPU seconds of every thread of this process so far (0 when `/proc` is not there).
fn process_cpu_seconds() -> f64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else { return 0.0 };
    let mut ns = 0u64;
    for t in dir.flatten() {
        if let Ok(s) = std::fs::read_to_string(t.path().join("schedstat")) {
            ns += s.split_whitespace().next().and_then(|v| v.parse::<u64>().ok()).unwrap_or(0);
        }
    }
    ns as f64 * 1e-9
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().next().unwrap_or("?").to_string())
        .unwrap_or_default()
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let configs: Vec<String> =
        args.first().map_or("small,paper", |s| s.as_str()).split(',').map(String::from).collect();
    fn arg<T: std::str::FromStr>(args: &[String], i: usize, name: &str, default: T) -> T {
        match args.get(i) {
            None => default,
            Some(s) => s.parse().unwrap_or_else(|_| {
                eprintln!("{name} must be a number, not {s:?} (usage: infer64 [CONFIGS] [BATCH] [REPEATS] [SECONDS])");
                std::process::exit(2)
            }),
        }
    }
    let batch: usize = arg(&args, 1, "BATCH", 64);
    let repeats: usize = arg(&args, 2, "REPEATS", 5);
    let secs: f64 = arg(&args, 3, "SECONDS", 1.5);
    for config in &configs {
        let Some(m) = Model::new(config, 1) else {
            eprintln!("unknown config {config:?}: expected small or paper");
            std::process::exit(2);
        };
        let opts =
            |t: usize| RuntimeOptions { par: rb::par_of(t), precision: Precision::F32, blend: ExpertBlend::Outputs };
        for t in [1, 2] {
            let d = rb::validate_infer(&m, opts(t), batch).unwrap_or_else(|e| panic!("validation failed: {e}"));
            println!("{config} B={batch} threads {t}: validated, worst relative difference {d:.1e}");
        }
        let rts = [m.runtime(opts(1)), m.runtime(opts(2))];
        let inp = InferInputs::new(&m, batch, 60, 5);
        let mut states = [inp.start(&rts[0]), inp.start(&rts[1])];
        let mut pose = vec![0.0; states[0].state().len()];
        let none = PartEdits::none();
        for st in states.iter_mut() {
            for _ in 0..3 {
                st.step(&none, &mut pose);
            }
        }
        let mut rows: [Vec<(f64, f64)>; 2] = [Vec::new(), Vec::new()];
        for rep in 0..repeats {
            for (ti, st) in states.iter_mut().enumerate() {
                let (c0, w0) = (process_cpu_seconds(), Instant::now());
                let mut frames = 0usize;
                while frames < 3 || w0.elapsed().as_secs_f64() < secs {
                    st.step(&none, &mut pose);
                    frames += 1;
                }
                let wall = w0.elapsed().as_secs_f64() / frames as f64;
                let cpu = (process_cpu_seconds() - c0) / frames as f64;
                rows[ti].push((wall, cpu));
                println!(
                    "{config} B={batch} threads {} rep {rep}: {:8.3} ms/frame wall ({:6.0} char-frames/s), {:8.3} ms CPU/frame, load {}",
                    ti + 1,
                    wall * 1e3,
                    batch as f64 / wall,
                    cpu * 1e3,
                    load_average()
                );
            }
        }
        for (ti, r) in rows.iter().enumerate() {
            let mut w: Vec<f64> = r.iter().map(|x| x.0).collect();
            let mut c: Vec<f64> = r.iter().map(|x| x.1).collect();
            w.sort_by(f64::total_cmp);
            c.sort_by(f64::total_cmp);
            println!(
                "SUMMARY {config} B={batch} threads {}: wall best {:.3} ms ({:.0} char-frames/s), median {:.3} ms; CPU/frame best {:.3} ms, median {:.3} ms",
                ti + 1,
                w[0] * 1e3,
                batch as f64 / w[0],
                w[w.len() / 2] * 1e3,
                c[0] * 1e3,
                c[c.len() / 2] * 1e3
            );
        }
    }
}
