//! Model benchmarks with their own harness (`cargo bench --bench models`): the runtime's frame at batch 1 (f32
//! and bf16, 1 and 2 threads) and batch 64, and one training step of each stage at batch 32, for the `small`
//! config (`-- --paper` adds `paper`). Each configuration is validated before it is timed
//! (`phasewise::bench`); figures are printed with the FMA peak this binary measures. The full table
//! with rooflines and JSON is `phasewise bench infer` / `phasewise bench train`; this harness is the minimal
//! view of the same measurements.
//!
//! `-- --only infer|infer-batch|train` restricts it, `-- --batch N` sets the inference batch of the throughput row, and
//! `-- --seconds S` times each row for S seconds (long runs are what `perf record` wants).

use phasewise::bench::{self as rb, InferInputs, Model, MoeTrainStep, SamplerTrainStep};
use phasewise::runtime::{ExpertBlend, Precision, RuntimeOptions};

fn arg_value(args: &[String], name: &str) -> Option<String> {
    args.iter().position(|a| a == name).and_then(|i| args.get(i + 1).cloned())
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let only = arg_value(&args, "--only");
    let secs: f64 = arg_value(&args, "--seconds").and_then(|v| v.parse().ok()).unwrap_or(0.3);
    let big_batch: usize = arg_value(&args, "--batch").and_then(|v| v.parse().ok()).unwrap_or(64);
    let mut configs = vec!["small"];
    if args.iter().any(|a| a == "--paper") {
        configs.push("paper");
    }
    let isa = phasewise::kernels::isa();
    let peak = [1, 2].map(|t| phasewise::kernels::bench::fma_peak_gflops(isa, t, 0.3));
    println!("# FMA peak ({}): {:.1} GFLOP/s 1 thread, {:.1} GFLOP/s 2 threads", isa.name(), peak[0], peak[1]);
    let tokens = rb::STYLE_FRAMES - phasewise::models::style::STYLE_FRAMES_LOST;
    for config in configs {
        let m = Model::new(config, 1).expect("known config");
        if only.as_deref().is_none_or(|o| o.starts_with("infer")) {
            for &(batch, threads, precision) in &[
                (1, 1, Precision::F32),
                (1, 2, Precision::F32),
                (1, 1, Precision::Bf16),
                (1, 2, Precision::Bf16),
                (big_batch, 1, Precision::F32),
                (big_batch, 2, Precision::F32),
            ] {
                // `--only infer-batch` keeps the throughput rows (for profiling them alone).
                if only.as_deref() == Some("infer-batch") && batch == 1 {
                    continue;
                }
                let o = RuntimeOptions { par: rb::par_of(threads), precision, blend: ExpertBlend::Outputs };
                if let Err(e) = rb::validate_infer(&m, o, batch) {
                    eprintln!("error: {e}");
                    std::process::exit(1);
                }
                let rt = m.runtime(o);
                let mut st = InferInputs::new(&m, batch, 60, 5).start(&rt);
                let t = rb::time_frames(&mut st, secs);
                let gflops = rt.frame_flops(batch, tokens) / t / 1e9;
                println!(
                    "infer {config} B={batch} threads={threads} {}: {:.3} ms/frame, {:.0} char-frames/s, {gflops:.1} GFLOP/s, {:.1} GB/s",
                    precision.name(),
                    t * 1e3,
                    batch as f64 / t,
                    rt.frame_bytes(batch, tokens) / t / 1e9
                );
            }
        }
        if only.as_deref().is_none_or(|o| o == "train") {
            for threads in [1, 2] {
                let mut p = m.moe_params.clone();
                let mut step = MoeTrainStep::new(&m, 32, 25, threads, 3);
                let (t, cpu) = rb::time_steps_cpu(2, secs, || step.run(&m, &mut p, true)).expect("finite loss");
                println!(
                    "train bpmoe {config} B=32 T=25 threads={threads}: {t:.3} s/step ({:.2} CPU s), {:.1} GFLOP/s",
                    cpu.unwrap_or(f64::NAN),
                    step.flops(&m) / t / 1e9
                );
                let mut p = m.params.clone();
                let mut step = SamplerTrainStep::new(&m, 32, 40, threads, 3);
                let (t, cpu) = rb::time_steps_cpu(2, secs, || step.run(&m, &mut p, true)).expect("finite loss");
                println!(
                    "train sampler {config} B=32 L=40 threads={threads}: {t:.3} s/step ({:.2} CPU s), {:.1} GFLOP/s",
                    cpu.unwrap_or(f64::NAN),
                    step.flops(&m) / t / 1e9
                );
            }
        }
    }
}
