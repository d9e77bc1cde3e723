//! `phasewise bench <what>`: measurements on this machine, never assertions: `gemm`, `infer` and `train`
//! sharing the output conventions here: an aligned table for people, or with `--json` one JSON
//! object per line with a `what` field.
//!
//! `bench infer` and `bench train` first probe the machine (FMA peak of the best path and read bandwidth at
//! the model's own working-set size, 1 and 2 threads), then validate each configuration before timing it
//! (`phasewise::bench`), and give every figure as a fraction of its roofline: time = max(bytes read /
//! bandwidth, FLOPs / FMA peak) for the same thread count, from the model's own weight bytes and FLOPs.
//! `bench train --gemm-profile` then runs one-thread steps of each stage under the kernels' GEMM tally
//! (`phasewise_kernels::gemm::profile`) and prints each product shape's share of the step and its GFLOP/s, and the
//! time outside the products (JSON rows `train_gemm_profile`).
//!
//! `bench gemm` first measures the machine itself (FMA peak per ISA and read bandwidth, 1 and 2 threads), then
//! for each ISA path, shape and thread count validates our SGEMM against the f64 definition and times it, side
//! by side with the `matrixmultiply` crate in the same run. matrixmultiply is built here without its
//! `threading` feature, so it is single-threaded: in the 2-thread rows it is run as two row halves on the
//! rayon pool by this tool (labelled `mm x2`), the same split our kernel may use.

use anyhow::{bail, Context, Result};
use phasewise_kernels::bench::{self as kb, Operands, Shape};
use phasewise_kernels::gemm::{params, sgemm_with, Blocking};
use phasewise_kernels::{Isa, Par};
use serde_json::json;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(clap::Subcommand)]
enum What {
    /// SGEMM GFLOP/s per ISA path at the models' shapes and large squares, 1 and 2 threads, next to
    /// matrixmultiply and as a fraction of this CPU's measured FMA peak (gemv: of its read bandwidth).
    Gemm(GemmArgs),
    /// Runtime frame latency at batch 1 (f32 and bf16, 1 and 2 threads, both expert-blend forms) and
    /// character-frames/s at batch 64, for the `small` and `paper` configs, against the roofline; then the
    /// API path as a user calls it on the shipped bundle (`small`), a `Transition` and a `BatchTransition`
    /// of 64, world-space frames out, beside the runtime it runs.
    Infer(ModelArgs),
    /// Seconds per training step of each stage (BPMoE over 25 frames, sampler over 40) at batch 32 and 64,
    /// 1 and 2 threads, for the `small` and `paper` configs, against the FMA-peak roofline.
    Train(TrainArgs),
}

#[derive(clap::Args)]
struct TrainArgs {
    #[command(flatten)]
    model: ModelArgs,
    /// Stages to measure, comma-separated (`bpmoe`, `sampler`; default both).
    #[arg(long, value_delimiter = ',')]
    stage: Vec<String>,
    /// Batch sizes to measure, comma-separated (default 32 and 64; 32 with --quick).
    #[arg(long, value_delimiter = ',')]
    batch: Vec<usize>,
    /// Also tally the GEMM calls of one-thread steps of each stage by shape, and print where the step's time
    /// goes: each shape's share and GFLOP/s, and the time outside the products.
    #[arg(long)]
    gemm_profile: bool,
}

#[derive(clap::Args)]
struct ModelArgs {
    /// One JSON object per line instead of a table.
    #[arg(long)]
    json: bool,
    /// Seconds instead of minutes: the `small` config only, shorter timings.
    #[arg(long)]
    quick: bool,
    /// Configs to measure, comma-separated (`small`, `paper`).
    #[arg(long, value_delimiter = ',')]
    config: Vec<String>,
    /// Measure everything this many times and keep the best of each (for a machine shared with other work).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
}

#[derive(clap::Args)]
struct GemmArgs {
    /// One JSON object per line instead of a table.
    #[arg(long)]
    json: bool,
    /// A few seconds: fewer shapes, shorter timings, no DRAM bandwidth probe.
    #[arg(long)]
    quick: bool,
    /// Paths to measure, comma-separated (default: every path the CPU has; scalar only on the small shapes).
    #[arg(long, value_delimiter = ',')]
    isa: Vec<String>,
    /// Measure every row this many times and keep the best (for a machine shared with other work).
    #[arg(long, default_value_t = 1)]
    repeat: usize,
    /// Only shapes whose name contains this text (e.g. `square`, `.fwd`).
    #[arg(long)]
    only: Option<String>,
    /// Instead of the table, sweep the cache blocking (KC x MC) of the best path on a few shapes.
    #[arg(long)]
    sweep: bool,
}

pub fn run(args: Args) -> Result<()> {
    match args.what {
        What::Gemm(a) => gemm(a),
        What::Infer(a) => infer(a),
        What::Train(a) => train(a),
    }
}

/// Products the scalar path is measured on are limited to this many flops (it runs at a few GFLOP/s).
const SCALAR_MAX_FLOPS: f64 = 3.0e8;

struct Out {
    json: bool,
}

impl Out {
    fn emit(&self, value: serde_json::Value, line: String) {
        if self.json {
            println!("{value}")
        } else {
            println!("{line}")
        }
    }
}

fn gemm(args: GemmArgs) -> Result<()> {
    let isas = parse_isas(&args.isa)?;
    let out = Out { json: args.json };
    let secs = if args.quick { 0.05 } else { 0.25 };
    let max_threads = rayon::current_num_threads().min(2);
    let thread_counts: Vec<usize> = (1..=max_threads).collect();

    let mut shapes: Vec<(Shape, Option<usize>)> = Vec::new();
    for b in if args.quick { vec![64] } else { vec![64, 256] } {
        shapes.extend(kb::training_shapes(b).into_iter().map(|s| (s, Some(b))));
        shapes.extend(kb::prepacked_training_shapes(b).into_iter().map(|s| (s, Some(b))));
    }
    shapes.push((kb::pae_conv_shape(), None));
    for n in if args.quick { vec![256, 1024] } else { vec![256, 512, 1024, 2048] } {
        shapes.push((kb::square(n), None));
    }
    shapes.extend(kb::gemv_shapes().into_iter().map(|s| (s, Some(1))));
    if let Some(f) = &args.only {
        shapes.retain(|(s, _)| s.name.contains(f.as_str()));
        if shapes.is_empty() {
            bail!("--only {f:?} matches no shape; names look like `square`, `lstm1024x4096.fwd`, `pae_conv`");
        }
    }

    if !out.json {
        println!(
            "# machine: {} cpus visible, rayon pool {}, best path {}{}",
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            rayon::current_num_threads(),
            phasewise_kernels::isa().name(),
            cpu_line()
        );
        println!("# FMA peak (register-only loop) and streaming read bandwidth, measured now:");
    }
    let mut peak = std::collections::HashMap::new();
    for &isa in &isas {
        for &t in &thread_counts {
            let g = kb::fma_peak_gflops(isa, t, secs * 2.0);
            peak.insert((isa, t), g);
            out.emit(
                json!({"what": "peak", "isa": isa.name(), "threads": t, "gflops": g}),
                format!("  peak   {:<7} {t} thread(s): {g:8.1} GFLOP/s", isa.name()),
            );
        }
    }
    let mut bw = std::collections::HashMap::new();
    let sizes: &[(usize, &str)] =
        if args.quick { &[(16 << 20, "16 MiB (L3)")] } else { &[(16 << 20, "16 MiB (L3)"), (1 << 30, "1 GiB (DRAM)")] };
    for &(bytes, label) in sizes {
        for &t in &thread_counts {
            let g = kb::read_bandwidth_gbps(bytes, t, secs * 2.0);
            bw.insert((bytes, t), g);
            out.emit(
                json!({"what": "bandwidth", "bytes": bytes, "threads": t, "gbps": g}),
                format!("  read   {label:<13} {t} thread(s): {g:8.1} GB/s"),
            );
        }
    }

    if args.sweep {
        return sweep(&out, isas[0], secs);
    }

    let mut rows: Vec<(Shape, Option<usize>, Isa, usize, f64, f64)> = Vec::new();
    for pass in 0..args.repeat.max(1) {
        for (idx, (s, batch)) in shapes.iter().enumerate() {
            let mut o = Operands::new(s);
            for &t in &thread_counts {
                validate_mm(s, &mut o, t)?;
            }
            for &isa in &isas {
                if isa == Isa::Scalar && s.flops() > SCALAR_MAX_FLOPS {
                    continue;
                }
                for &t in &thread_counts {
                    let par = if t == 1 { Par::Seq } else { Par::Rayon(t) };
                    let (g, mmg) = kb::measure_against(s, &mut o, isa, par, secs, |o| mm_sgemm(s, o, t))
                        .map_err(anyhow::Error::msg)
                        .context("validation failed before timing; the kernel is wrong for this shape")?;
                    // Row order is the same every pass: keep the best of each figure.
                    let key = rows.iter().position(|r| r.0.name == s.name && r.0.m == s.m && r.2 == isa && r.3 == t);
                    match key {
                        Some(i) => {
                            rows[i].4 = rows[i].4.max(g);
                            rows[i].5 = rows[i].5.max(mmg);
                        }
                        None => rows.push((s.clone(), *batch, isa, t, g, mmg)),
                    }
                    let _ = (pass, idx);
                }
            }
            // Re-probe the peak between shapes (briefly) and keep the best: on a shared machine a single probe
            // can land in a busy moment and make every fraction look better than it is.
            for &isa in &isas {
                for &t in &thread_counts {
                    let g = kb::fma_peak_gflops(isa, t, 0.02);
                    let p = peak.get_mut(&(isa, t)).expect("probed above");
                    *p = p.max(g);
                }
            }
        }
    }
    // The machine may be shared: probe the peak again after the run and keep the best figure of the two.
    for &isa in &isas {
        for &t in &thread_counts {
            let g = kb::fma_peak_gflops(isa, t, secs * 2.0);
            let p = peak.get_mut(&(isa, t)).expect("probed above");
            *p = p.max(g);
        }
    }
    for &isa in &isas {
        for &t in &thread_counts {
            if out.json {
                println!(
                    "{}",
                    json!({"what": "peak_best", "isa": isa.name(), "threads": t, "gflops": peak[&(isa, t)]})
                );
            }
        }
    }
    if !out.json {
        println!();
        println!(
            "{:<20} {:>5} {:>5} {:>5} {:>3} {:>5} {:<7} {:>3} {:>9} {:>9} {:>6} {:>6} {:>8} {:>5}",
            "shape", "m", "n", "k", "op", "batch", "isa", "thr", "GFLOP/s", "mm", "x mm", "%peak", "GB/s", "%bw"
        );
    }
    for (s, batch, isa, t, g, mmg) in rows {
        let pf = g / peak[&(isa, t)];
        let (gbps, bwf) = if s.m == 1 {
            let gbps = s.matrix_bytes() as f64 / (s.flops() / (g * 1e9)) / 1e9;
            (Some(gbps), Some(gbps / bw[&(16 << 20, t)]))
        } else {
            (None, None)
        };
        out.emit(
            json!({"what": "gemm", "shape": s.name, "m": s.m, "n": s.n, "k": s.k, "trans": s.trans(),
                "batch": batch, "threads": t, "isa": isa.name(), "gflops": g,
                "matrixmultiply_gflops": mmg, "prepacked": s.prepacked, "matrixmultiply_threads": if t == 1 { "1" } else { "2 (row halves)" },
                "peak_fraction": pf, "gbps": gbps, "bandwidth_fraction": bwf}),
            format!(
                "{:<20} {:>5} {:>5} {:>5} {:>3} {:>5} {:<7} {:>3} {:>9.1} {:>9.1} {:>6.2} {:>5.0}% {:>8} {:>5}",
                s.name,
                s.m,
                s.n,
                s.k,
                s.trans(),
                batch.map(|b| b.to_string()).unwrap_or("-".into()),
                isa.name(),
                t,
                g,
                mmg,
                g / mmg,
                pf * 100.0,
                gbps.map(|v| format!("{v:.1}")).unwrap_or("-".into()),
                bwf.map(|v| format!("{:.0}%", v * 100.0)).unwrap_or("-".into())
            ),
        );
    }
    if !out.json {
        println!("# peak probes, best of all (re-probed between shapes):");
        for &isa in &isas {
            for &t in &thread_counts {
                println!("#   {:<7} {t} thread(s): {:8.1} GFLOP/s", isa.name(), peak[&(isa, t)]);
            }
        }
        println!("# %peak: of that best FMA-peak probe; mm = matrixmultiply, timed in");
        println!("# alternation with ours; validated against the f64 definition before timing.");
    }
    Ok(())
}

fn parse_isas(names: &[String]) -> Result<Vec<Isa>> {
    if names.is_empty() {
        return Ok(Isa::ALL.into_iter().filter(|i| i.available()).collect());
    }
    let mut v = Vec::new();
    for n in names {
        let Some(isa) = Isa::parse(n) else { bail!("--isa {n:?}: expected scalar, avx2 or avx512") };
        if !isa.available() {
            bail!("--isa {n}: this CPU cannot run the {n} path (see `lscpu` flags); leave it out");
        }
        v.push(isa);
    }
    Ok(v)
}

/// matrixmultiply must agree with the f64 definition too before it is timed.
fn validate_mm(s: &Shape, o: &mut Operands, threads: usize) -> Result<()> {
    o.c.fill(f32::NAN);
    mm_sgemm(s, o, threads);
    kb::validate(s, o, &o.c).map_err(anyhow::Error::msg).context("matrixmultiply disagrees with the f64 reference")
}

fn mm_sgemm(s: &Shape, o: &mut Operands, threads: usize) {
    let (a, b, c) = (o.a.as_ptr() as usize, o.b.as_ptr() as usize, o.c.as_mut_ptr() as usize);
    let ld = [o.lda, o.ldb, o.ldc];
    // Rows [r0, r1) of C; the halves are disjoint.
    let part = |rows: std::ops::Range<usize>| unsafe {
        kb::strided_sgemm_rows(matrixmultiply::sgemm, s, a as *const f32, b as *const f32, c as *mut f32, ld, rows)
    };
    if threads == 1 || s.m < 2 {
        part(0..s.m);
    } else {
        let mid = s.m / 2;
        rayon::join(|| part(0..mid), || part(mid..s.m));
    }
}

/// Blocking sweep on the given path (one thread): GFLOP/s for KC x MC on a square and two training shapes.
fn sweep(out: &Out, isa: Isa, secs: f64) -> Result<()> {
    let (mr, _) = params::tile(isa);
    let def = params::blocking(isa);
    let shapes = [kb::square(1024), kb::training_shapes(256).remove(1), kb::training_shapes(64).remove(2)];
    for s in &shapes {
        let mut o = Operands::new(s);
        for kc in [128, 192, 256, 384] {
            for mc in [35 * mr, 70 * mr, 105 * mr] {
                let blk = Blocking { mc, kc, nc: def.nc };
                let run = |o: &mut Operands| {
                    sgemm_with(
                        isa,
                        blk,
                        Par::Seq,
                        s.ta,
                        s.tb,
                        s.m,
                        s.n,
                        s.k,
                        1.0,
                        &o.a,
                        o.lda,
                        &o.b,
                        o.ldb,
                        0.0,
                        &mut o.c,
                        o.ldc,
                    )
                };
                o.c.fill(f32::NAN);
                run(&mut o);
                kb::validate(s, &o, &o.c).map_err(anyhow::Error::msg)?;
                let g = s.flops() / kb::time_best(secs, || run(&mut o)) / 1e9;
                out.emit(json!({"what": "sweep", "isa": isa.name(), "shape": s.name, "m": s.m, "n": s.n, "k": s.k, "kc": kc, "mc": mc, "gflops": g}),
                    format!("sweep {:<7} {:<20} {}x{}x{} kc {kc:>3} mc {mc:>4}{}: {g:7.1} GFLOP/s", isa.name(), s.name, s.m, s.n, s.k,
                        if blk.kc == def.kc && blk.mc == def.mc { " (default)" } else { "" }));
            }
        }
    }
    Ok(())
}

// ------------------------------------------------------------------ bench infer / bench train

use phasewise::bench::{self as rb, InferInputs, Model, MoeTrainStep, SamplerTrainStep};
use phasewise::params::Params;
use phasewise::runtime::{ExpertBlend, Precision, RuntimeOptions};

fn model_configs(a: &ModelArgs) -> Result<Vec<String>> {
    let v: Vec<String> = if !a.config.is_empty() {
        a.config.clone()
    } else if a.quick {
        vec!["small".into()]
    } else {
        vec!["small".into(), "paper".into()]
    };
    for c in &v {
        if c != "small" && c != "paper" {
            bail!("--config {c:?}: expected small or paper");
        }
    }
    Ok(v)
}

/// `, AuthenticAMD, AVX-512 broadcasts separate, B-panel prefetch spread, L1d 48 KiB, L2 1024 KiB (cpuid)`: the
/// CPU vendor, the AVX-512 kernel's broadcast form (`phasewise_kernels::gemm::broadcast_form`), the prepacked
/// product's B-panel prefetch (`prepacked::panel_prefetch`) and the caches the blocking is sized from, so a
/// table says which kernel schedule and blocking it timed.
fn cpu_line() -> String {
    #[cfg(target_arch = "x86_64")]
    {
        use phasewise_kernels::gemm::{broadcast_form, cpu_vendor};
        let form = if phasewise_kernels::Isa::Avx512.available() {
            format!(", AVX-512 broadcasts {}", broadcast_form().name())
        } else {
            String::new()
        };
        let pf = phasewise_kernels::gemm::prepacked::panel_prefetch().name();
        let c = phasewise_kernels::gemm::params::caches();
        let src = if c.detected { "cpuid" } else { "not reported: tuned defaults" };
        format!(
            ", {}{form}, B-panel prefetch {pf}, L1d {} KiB, L2 {} KiB ({src})",
            cpu_vendor(),
            c.l1d >> 10,
            c.l2 >> 10
        )
    }
    #[cfg(not(target_arch = "x86_64"))]
    String::new()
}

/// The machine's FMA peak (best path) for 1 and 2 threads, GFLOP/s, best of a few probes.
fn probe_peak(out: &Out, secs: f64) -> [f64; 2] {
    let isa = phasewise_kernels::isa();
    let mut peak = [0.0; 2];
    for t in 1..=2 {
        peak[t - 1] = kb::fma_peak_gflops(isa, t, secs);
        out.emit(
            json!({"what": "peak", "isa": isa.name(), "threads": t, "gflops": peak[t - 1]}),
            format!("  FMA peak {:<7} {t} thread(s): {:8.1} GFLOP/s", isa.name(), peak[t - 1]),
        );
    }
    peak
}

/// Read bandwidth (GB/s) over a buffer of `bytes` (at least 1 MiB), 1 and 2 threads.
fn probe_bw(out: &Out, bytes: usize, label: &str, secs: f64) -> [f64; 2] {
    let bytes = bytes.max(1 << 20).div_ceil(1 << 20) << 20;
    let mut bw = [0.0; 2];
    for t in 1..=2 {
        bw[t - 1] = kb::read_bandwidth_gbps(bytes, t, secs);
        out.emit(
            json!({"what": "bandwidth", "bytes": bytes, "threads": t, "gbps": bw[t - 1], "for": label}),
            format!("  read {:>4} MiB ({label}) {t} thread(s): {:6.1} GB/s", bytes >> 20, bw[t - 1]),
        );
    }
    bw
}

fn opts(threads: usize, precision: Precision, blend: ExpertBlend) -> RuntimeOptions {
    RuntimeOptions { par: rb::par_of(threads), precision, blend }
}

fn infer(a: ModelArgs) -> Result<()> {
    let out = Out { json: a.json };
    let secs = if a.quick { 0.1 } else { 0.4 };
    let configs = model_configs(&a)?;
    if !out.json {
        println!(
            "# machine: {} cpus visible, best path {}{}; peaks measured now:",
            std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            phasewise_kernels::isa().name(),
            cpu_line()
        );
    }
    let mut peak = probe_peak(&out, 4.0 * secs);
    let tokens = rb::STYLE_FRAMES - phasewise::models::style::STYLE_FRAMES_LOST;
    // (config, batch, threads, dtype, blend, best seconds per frame, bytes, flops, validation difference)
    let mut rows: Vec<(String, usize, usize, Precision, ExpertBlend, f64, f64, f64, f32)> = Vec::new();
    for config in &configs {
        let m = Model::new(config, 1).expect("config checked");
        let bytes32 = m.runtime(RuntimeOptions::default()).frame_bytes(1, tokens);
        let bytes16 = m.runtime(opts(1, Precision::Bf16, ExpertBlend::Outputs)).frame_bytes(1, tokens);
        let bw32 = probe_bw(&out, bytes32 as usize, &format!("{config} f32 weights"), 2.0 * secs);
        let bw16 = probe_bw(&out, bytes16 as usize, &format!("{config} bf16 weights"), 2.0 * secs);
        let bytes64 = m.runtime(RuntimeOptions::default()).frame_bytes(64, tokens);
        let bw64 = probe_bw(&out, bytes64 as usize, &format!("{config} batch-64 working set"), 2.0 * secs);
        let mut cases = Vec::new();
        for threads in [1, 2] {
            cases.push((1, threads, Precision::F32, ExpertBlend::Outputs));
            cases.push((1, threads, Precision::F32, ExpertBlend::Weights));
            cases.push((1, threads, Precision::Bf16, ExpertBlend::Outputs));
            cases.push((64, threads, Precision::F32, ExpertBlend::Outputs));
        }
        for &(batch, threads, precision, blend) in &cases {
            let o = opts(threads, precision, blend);
            let diff = rb::validate_infer(&m, o, batch)
                .map_err(anyhow::Error::msg)
                .context("validation failed before timing")?;
            let rt = m.runtime(o);
            let inp = InferInputs::new(&m, batch, 60, 5);
            let mut st = inp.start(&rt);
            let mut best = f64::INFINITY;
            for _ in 0..a.repeat.max(1) {
                best = best.min(rb::time_frames(&mut st, secs));
            }
            let bytes = rt.frame_bytes(batch, tokens);
            let flops = rt.frame_flops(batch, tokens);
            rows.push((config.clone(), batch, threads, precision, blend, best, bytes, flops, diff));
        }
        // Probe again at the end (a busy moment early on would make every fraction look better than it is).
        let p2 = probe_peak(&Out { json: true }, 2.0 * secs);
        peak = [peak[0].max(p2[0]), peak[1].max(p2[1])];
        for r in rows.iter_mut().filter(|r| &r.0 == config) {
            let (batch, threads, precision) = (r.1, r.2, r.3);
            let bw = match (batch, precision) {
                (1, Precision::Bf16) => bw16,
                (1, _) => bw32,
                _ => bw64,
            }[threads - 1];
            let t_bw = r.6 / (bw * 1e9);
            let t_fl = r.7 / (peak[threads - 1] * 1e9);
            let roof = t_bw.max(t_fl);
            let bound = if t_bw >= t_fl { "bandwidth" } else { "compute" };
            let frac = roof / r.5;
            let (figure_name, figure) =
                if batch == 1 { ("ms_per_frame", r.5 * 1e3) } else { ("char_frames_per_s", batch as f64 / r.5) };
            out.emit(
                json!({"what": "infer", "config": config, "batch": batch, "threads": threads, "dtype": precision.name(),
                    "expert_blend": format!("{:?}", r.4).to_lowercase(), figure_name: figure, "ms_per_frame": r.5 * 1e3,
                    "roofline_ms": roof * 1e3, "roofline_fraction": frac, "bound": bound,
                    "bytes_per_frame": r.6, "flops_per_frame": r.7, "gbps_measured_bw": bw, "gflops_peak": peak[threads - 1],
                    "validation_rel_diff": r.8, "parameters": m.parameter_count()}),
                format!(
                    "infer {config:<5} B={batch:<3} thr {threads} {:<4} blend {:<7} {:>9.3} ms/frame {:>10}  roofline {:>7.3} ms ({bound}) = {:>5.1}%",
                    precision.name(),
                    format!("{:?}", r.4).to_lowercase(),
                    r.5 * 1e3,
                    if batch == 1 { String::new() } else { format!("{:.0} ch-fr/s", batch as f64 / r.5) },
                    roof * 1e3,
                    frac * 100.0
                ),
            );
        }
    }
    if configs.iter().any(|c| c == "small") {
        api_rows(&out, &a)?;
    }
    Ok(())
}

/// The shipped bundle's transition of the API rows: the demo's walk into a run, the style of another walk.
const API_FROM: (&str, usize) = ("dataset-2_walk_normal_013.bvh", 100);
const API_TO: (&str, usize) = ("dataset-2_run_normal_001.bvh", 60);
const API_STYLE: &str = "dataset-1_walk_normal_001.bvh";
/// Frames of each timed transition (as the runtime rows' transitions).
const API_FRAMES: usize = 60;

/// The API path as a user calls it (`Transition`, and `BatchTransition` of 64, world-space frames out) on the
/// shipped bundle, beside the bundle's own runtime stepped the same number of frames: both one thread, as the
/// API runs (`api::engine`). Skipped, with a note, when the bundle or the clips are missing.
fn api_rows(out: &Out, a: &ModelArgs) -> Result<()> {
    use phasewise::api::{Model as ApiModel, Request};
    let assets = super::common::assets();
    let dir = assets.join("models").join(super::common::DEFAULT_BUNDLE);
    let clips = assets.join("clips");
    let paths = [clips.join(API_FROM.0), clips.join(API_TO.0), clips.join(API_STYLE)];
    if !dir.join(phasewise::api::bundle::MANIFEST_FILE).is_file() || paths.iter().any(|p| !p.is_file()) {
        if !out.json {
            println!("# api rows skipped: the shipped bundle or sample clips are missing under {}", assets.display());
        }
        return Ok(());
    }
    let model = ApiModel::load(&dir)?;
    let load = |p: &std::path::Path| phasewise::motion::bvh::load(p).with_context(|| p.display().to_string());
    let (from, to, style) = (load(&paths[0])?, load(&paths[1])?, load(&paths[2])?);
    let request = Request::new(from.slice(0, API_FROM.1 + 1), API_FROM.1, to, API_TO.1, API_FRAMES, style);
    let repeat = a.repeat.max(1);
    for batch in [1usize, 64] {
        // One transition of 60 frames is ~20 ms at batch 1 and ~1 s at batch 64: keep each row to seconds.
        let reps =
            if batch == 1 { (if a.quick { 5 } else { 20 }) * repeat } else { (if a.quick { 1 } else { 3 }) * repeat };
        let (rt, api) = rb::time_api(&model, &request, batch, reps)?;
        let ratio = api.frame / rt.frame;
        let name = if batch == 1 { "Transition" } else { "BatchTransition" };
        out.emit(
            json!({"what": "infer_api", "bundle": super::common::DEFAULT_BUNDLE, "config": "small", "batch": batch,
                "threads": 1, "path": name, "frames": API_FRAMES, "runtime_ms_per_frame": rt.frame * 1e3,
                "api_ms_per_frame": api.frame * 1e3, "api_over_runtime": ratio,
                "runtime_ms_per_char_frame": rt.frame * 1e3 / batch as f64,
                "api_ms_per_char_frame": api.frame * 1e3 / batch as f64,
                "runtime_start_ms": rt.start * 1e3, "api_start_ms": api.start * 1e3}),
            format!(
                "api   small B={batch:<3} thr 1 {name:<15} {:>9.3} ms/frame ({:>7.4} ms/ch-fr)  runtime {:>9.3} ms/frame  = {ratio:.2}x; start {:.1} ms (runtime {:.1} ms)",
                api.frame * 1e3,
                api.frame * 1e3 / batch as f64,
                rt.frame * 1e3,
                api.start * 1e3,
                rt.start * 1e3
            ),
        );
    }
    Ok(())
}

/// The training step of a `bench train` stage.
enum Step {
    Moe(MoeTrainStep),
    Sampler(SamplerTrainStep),
}

impl Step {
    /// `stage`: "bpmoe" or "sampler"; `how`: the sampler's split, `batch` (the training loop's),
    /// `batch-per-step-dw` (the same without deferred weight gradients) or `columns` (one worker, split GEMMs).
    fn new(stage: &str, m: &Model, batch: usize, frames: usize, threads: usize, how: &str) -> Step {
        if stage == "bpmoe" {
            Step::Moe(MoeTrainStep::new(m, batch, frames, threads, 3))
        } else {
            let step = SamplerTrainStep::with_split(m, batch, frames, threads, 3, how == "columns");
            Step::Sampler(if how == "batch-per-step-dw" { step.with_per_step_weight_grads(m) } else { step })
        }
    }

    /// The parameters it trains.
    fn params<'m>(&self, m: &'m Model) -> &'m Params {
        match self {
            Step::Moe(_) => &m.moe_params,
            Step::Sampler(_) => &m.params,
        }
    }

    fn run(&mut self, m: &Model, params: &mut Params, update: bool) -> f64 {
        match self {
            Step::Moe(s) => s.run(m, params, update),
            Step::Sampler(s) => s.run(m, params, update),
        }
    }

    fn grad_norm(&self) -> f64 {
        match self {
            Step::Moe(s) => s.grad_norm(),
            Step::Sampler(s) => s.grad_norm(),
        }
    }

    fn flops(&self, m: &Model) -> f64 {
        match self {
            Step::Moe(s) => s.flops(m),
            Step::Sampler(s) => s.flops(m),
        }
    }
}

fn train(t: TrainArgs) -> Result<()> {
    let a = &t.model;
    let out = Out { json: a.json };
    let secs = if a.quick { 0.0 } else { 1.0 };
    let configs = model_configs(a)?;
    let batches: Vec<usize> = match (&t.batch[..], a.quick) {
        ([], true) => vec![32],
        ([], false) => vec![32, 64],
        (given, _) => given.to_vec(),
    };
    if batches.contains(&0) {
        bail!("--batch sizes must be at least 1");
    }
    let stages: Vec<&str> =
        ["bpmoe", "sampler"].into_iter().filter(|s| t.stage.is_empty() || t.stage.iter().any(|g| g == s)).collect();
    if let Some(bad) = t.stage.iter().find(|g| !["bpmoe", "sampler"].contains(&g.as_str())) {
        bail!("unknown --stage {bad:?}; use bpmoe, sampler or both");
    }
    let mut peak = probe_peak(&out, if a.quick { 0.3 } else { 1.5 });
    let mut rows = Vec::new();
    let mut profiles = Vec::new();
    for config in &configs {
        let m = Model::new(config, 1).expect("config checked");
        for &b in &batches {
            for &stage in &stages {
                let frames = if stage == "bpmoe" { 25 } else { 40 };
                // One-thread reference on the same batch, then the split step: validate, then time (with updates).
                let (mut p1, mut p2) = if stage == "bpmoe" {
                    (m.moe_params.clone(), m.moe_params.clone())
                } else {
                    (m.params.clone(), m.params.clone())
                };
                let splits: &[(usize, &str)] = if stage == "sampler" {
                    &[(1, "batch"), (2, "batch"), (2, "batch-per-step-dw"), (2, "columns")]
                } else {
                    &[(1, "batch"), (2, "batch")]
                };
                for &(threads, how) in splits {
                    let what = format!("{stage} {config} batch {b} threads {threads} ({how} split)");
                    let mut one = Step::new(stage, &m, b, frames, 1, "batch");
                    let mut split = Step::new(stage, &m, b, frames, threads, how);
                    let l1 = one.run(&m, &mut p1, false);
                    let l2 = split.run(&m, &mut p2, false);
                    rb::validate_train(&what, (l1, one.grad_norm()), (l2, split.grad_norm()))
                        .map_err(anyhow::Error::msg)
                        .context("validation failed before timing")?;
                    let mut pt = split.params(&m).clone();
                    let (mut best, mut cpu) = (f64::INFINITY, None);
                    for _ in 0..a.repeat.max(1) {
                        let r =
                            rb::time_steps_cpu(2, secs, || split.run(&m, &mut pt, true)).map_err(anyhow::Error::msg)?;
                        if r.0 < best {
                            (best, cpu) = r;
                        }
                    }
                    let flops = split.flops(&m);
                    rows.push((config.clone(), stage, b, threads, how, frames, best, cpu, flops));
                    if !out.json {
                        eprintln!("  measured {what}: {best:.3} s");
                    }
                }
                if t.gemm_profile {
                    let mut pt = p1.clone();
                    profiles.push((config.clone(), stage, b, gemm_profile(&m, stage, b, frames, &mut pt)));
                }
            }
        }
    }
    let p2 = probe_peak(&Out { json: true }, if a.quick { 0.3 } else { 1.5 });
    peak = [peak[0].max(p2[0]), peak[1].max(p2[1])];
    for (config, stage, b, threads, how, frames, best, cpu, flops) in rows {
        let roof = flops / (peak[threads - 1] * 1e9);
        let frac = roof / best;
        out.emit(
            json!({"what": "train", "stage": stage, "config": config, "batch": b, "threads": threads, "split": how, "dtype": "f32",
                "frames": frames, "s_per_step": best, "flops_per_step": flops, "roofline_s": roof,
                "roofline_fraction": frac, "gflops": flops / best / 1e9, "gflops_peak": peak[threads - 1],
                "cpu_s_per_step": cpu}),
            format!(
                "train {stage:<7} {config:<5} B={b:<3} thr {threads} {how:<7} {frames} frames: {best:8.3} s/step ({:6.2} CPU s)  {:7.1} GFLOP/s  roofline {roof:.3} s = {:5.1}% of peak",
                cpu.unwrap_or(f64::NAN),
                flops / best / 1e9,
                frac * 100.0
            ),
        );
    }
    for (config, stage, b, prof) in profiles {
        print_gemm_profile(&out, &config, stage, b, &prof, peak[0]);
    }
    Ok(())
}

/// The GEMM tally of one-thread training steps ([`phasewise_kernels::gemm::profile`]): seconds per step, and each
/// shape's calls and seconds per step.
struct GemmProfile {
    step_s: f64,
    shapes: Vec<(phasewise_kernels::gemm::profile::GemmShape, f64, f64)>,
}

/// Runs one-thread steps (batch split, with updates) under the GEMM tally, after one untallied step.
fn gemm_profile(m: &Model, stage: &str, batch: usize, frames: usize, params: &mut Params) -> GemmProfile {
    use phasewise_kernels::gemm::profile;
    let mut step = Step::new(stage, m, batch, frames, 1, "batch");
    step.run(m, params, true);
    let steps = 3;
    let _ = profile::take();
    profile::set_enabled(true);
    let t0 = std::time::Instant::now();
    for _ in 0..steps {
        step.run(m, params, true);
    }
    let step_s = t0.elapsed().as_secs_f64() / steps as f64;
    profile::set_enabled(false);
    let n = steps as f64;
    let shapes = profile::take().into_iter().map(|(s, t)| (s, t.calls as f64 / n, t.seconds / n)).collect();
    GemmProfile { step_s, shapes }
}

/// The profile's table: the shapes holding the most time (the rest summed), then the products' total and
/// the time outside them; GFLOP/s against the one-thread FMA peak.
fn print_gemm_profile(out: &Out, config: &str, stage: &str, batch: usize, p: &GemmProfile, peak1: f64) {
    let tr = |t: phasewise_kernels::Trans| if t == phasewise_kernels::Trans::N { "N" } else { "T" };
    let (gemm_s, gemm_flops) =
        p.shapes.iter().fold((0.0, 0.0), |(s, f), (sh, calls, secs)| (s + secs, f + sh.flops() * calls));
    if !out.json {
        println!(
            "gemm profile: train {stage} {config} B={batch} thr 1: {:.3} s/step, of which the products {:.3} s ({:.0}%, {:.1} GFLOP/s = {:.0}% of peak) and the rest {:.3} s",
            p.step_s,
            gemm_s,
            100.0 * gemm_s / p.step_s,
            gemm_flops / gemm_s / 1e9,
            100.0 * gemm_flops / gemm_s / 1e9 / peak1,
            p.step_s - gemm_s
        );
    }
    let shown = 14;
    for (i, (sh, calls, secs)) in p.shapes.iter().enumerate() {
        if !out.json && i >= shown {
            break;
        }
        let gf = sh.flops() * calls / secs / 1e9;
        out.emit(
            json!({"what": "train_gemm_profile", "stage": stage, "config": config, "batch": batch, "threads": 1,
                "kind": sh.kind.name(), "ta": tr(sh.ta), "tb": tr(sh.tb), "m": sh.m, "n": sh.n, "k": sh.k,
                "calls_per_step": calls, "s_per_step": secs, "share_of_step": secs / p.step_s, "gflops": gf,
                "peak_fraction": gf / peak1, "step_s": p.step_s}),
            format!(
                    "  {:<9} {}{} {:>5} x {:>5} x {:>5}  {:>7.1} calls  {:7.2} ms/step {:5.1}%  {:6.1} GFLOP/s {:4.0}% of peak",
                    sh.kind.name(),
                    tr(sh.ta),
                    tr(sh.tb),
                    sh.m,
                    sh.n,
                    sh.k,
                    calls,
                    secs * 1e3,
                    100.0 * secs / p.step_s,
                    gf,
                100.0 * gf / peak1
            ),
        );
    }
    if !out.json && p.shapes.len() > shown {
        let rest: f64 = p.shapes[shown..].iter().map(|e| e.2).sum();
        println!("  {} more shapes: {:.2} ms/step {:.1}%", p.shapes.len() - shown, rest * 1e3, 100.0 * rest / p.step_s);
    }
}
