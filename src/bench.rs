//! Measurement support for `phasewise bench infer|train` and `benches/models.rs`: the two configurations with
//! random weights at their real shapes (RSMT's 23-joint skeleton, 10 phase channels in 2 parts, z 32, style
//! clips of 119 frames), validate-then-time of a runtime frame, one training step of each stage with the
//! training loop's batch split (per-thread gradients, reduced in thread order, then the optimizer), and the
//! FLOP counts the rooflines are computed from. Nothing here asserts a time. It sits above both `runtime` and
//! `train`, which it measures, so the inference runtime carries no training code.

use std::time::Instant;

use crate::kernels::Par;
use crate::models::moe::rollout::{contact_count, LossSettings, Rollout, RolloutData};
use crate::models::moe::{Moe, MoeConfig, MoeDecoder, MoeStepCache, PoseLayout};
use crate::models::sampler::moe_step::MoeStep;
use crate::models::sampler::{
    rollout_loss, LossWeights, PartEdits, Sampler, SamplerConfig, SamplerState, SeqCache, StepGrads,
};
use crate::optim::{Adam, AdamConfig};
use crate::params::{Grads, Params};
use crate::rng::Rng;
use crate::runtime::{InferState, Precision, Runtime, RuntimeOptions};
use crate::train::sampler::{scale_output_grads, SamplerBatch};

/// Style clip length of the benchmarks (N = 111 tokens, as RSMT's).
pub const STYLE_FRAMES: usize = 119;
/// Phase channels per part (2 parts).
pub const PART_CHANNELS: [usize; 2] = [5, 5];

/// RSMT's 23-joint skeleton (METHOD §3.1 parent table), feet 3, 4, 7, 8, bone offsets of 3-9 cm.
pub fn rsmt_pose() -> PoseLayout {
    let p: [i32; 23] = [-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 12, 13, 12, 15, 16, 17, 12, 19, 20, 21];
    let parents: Vec<Option<usize>> = p.iter().map(|&q| (q >= 0).then_some(q as usize)).collect();
    let offsets: Vec<f32> = (0..69).map(|i| 3.0 + (i % 7) as f32).collect();
    PoseLayout::new(&parents, 0, &[3, 4, 7, 8], &offsets).expect("the RSMT parent table is valid")
}

/// A sampler and a BPMoE of one configuration with random weights (and non-trivial normalisation buffers).
pub struct Model {
    pub config: String,
    pub pose: PoseLayout,
    pub moe_cfg: MoeConfig,
    pub moe: Moe,
    pub moe_params: Params,
    pub sampler: Sampler,
    pub params: Params,
}

impl Model {
    /// `config` is `small` or `paper`; `None` for another name.
    pub fn new(config: &str, seed: u64) -> Option<Model> {
        let pose = rsmt_pose();
        let pch: usize = PART_CHANNELS.iter().sum();
        let moe_cfg = MoeConfig::by_name(config, 2 * pch).filter(|_| config != "tiny")?;
        let mut rng = Rng::new(seed);
        let mut moe_params = Params::new();
        let moe = Moe::new(&mut moe_params, &pose, &moe_cfg, &mut rng);
        let s = pose.state_dim();
        let norm = moe.decoder.norm;
        let mean: Vec<f32> = (0..s).map(|_| 0.1 * rng.normal()).collect();
        let std: Vec<f32> = (0..s).map(|_| 0.5 + rng.uniform()).collect();
        let ostd: Vec<f32> = (0..pose.out_dim()).map(|_| 0.2 + 0.5 * rng.uniform()).collect();
        moe_params.value_mut(norm.mean).copy_from_slice(&mean);
        moe_params.value_mut(norm.std).copy_from_slice(&std);
        moe_params.value_mut(norm.out_std).copy_from_slice(&ostd);
        let cfg = match config {
            "paper" => SamplerConfig::paper(s, &PART_CHANNELS, moe_cfg.z_dim, 1.0 / 30.0),
            _ => SamplerConfig::small(s, &PART_CHANNELS, moe_cfg.z_dim, 1.0 / 30.0),
        };
        let mut params = Params::new();
        let sampler = Sampler::new(&mut params, cfg, &mut rng);
        // The sampler stage's frozen decoder, packed once as `SamplerWorker::new` does.
        moe.decoder.prepack(&mut moe_params);
        Some(Model { config: config.to_string(), pose, moe_cfg, moe, moe_params, sampler, params })
    }

    pub fn runtime(&self, options: RuntimeOptions) -> Runtime<'_> {
        Runtime::new(&self.sampler, &self.params, &self.moe.decoder, &self.moe_params, &self.pose, options)
    }

    /// Parameters of the sampler and of the BPMoE decoder.
    pub fn parameter_count(&self) -> usize {
        self.params.len()
            + self
                .moe_params
                .slots()
                .iter()
                .filter(|s| s.name.starts_with("moe.decoder."))
                .map(|s| s.len)
                .sum::<usize>()
    }
}

/// Random inputs of one transition: `(ctx, B, S)`, `(ctx, B, 2P)`, `(B, S)`, `(B, C, T)`, `(B, 2E)`.
pub struct InferInputs {
    pub batch: usize,
    pub len: usize,
    pub context: Vec<f32>,
    pub context_phases: Vec<f32>,
    pub target: Vec<f32>,
    pub style: Vec<f32>,
    pub noise: Vec<f32>,
}

impl InferInputs {
    pub fn new(m: &Model, batch: usize, len: usize, seed: u64) -> Self {
        InferInputs::for_sampler(&m.sampler, batch, len, seed)
    }

    /// Random inputs of `sampler`'s shapes (a runtime's time per frame does not depend on the values).
    pub fn for_sampler(sampler: &Sampler, batch: usize, len: usize, seed: u64) -> Self {
        let cfg = &sampler.config;
        let (s, ctx, p2) = (cfg.state_dim, cfg.context, 2 * cfg.phase_channels());
        let mut rng = Rng::new(seed);
        InferInputs {
            batch,
            len,
            context: (0..ctx * batch * s).map(|_| 0.3 * rng.normal()).collect(),
            context_phases: (0..ctx * batch * p2).map(|_| 0.5 * rng.normal()).collect(),
            target: (0..batch * s).map(|_| 0.3 * rng.normal()).collect(),
            style: (0..batch * cfg.style_channels * STYLE_FRAMES).map(|_| rng.normal()).collect(),
            noise: sampler.draw_noise(batch, &mut rng),
        }
    }

    pub fn start<'a>(&self, rt: &'a Runtime<'a>) -> InferState<'a> {
        rt.start(
            &self.context,
            &self.context_phases,
            &self.target,
            self.len,
            &self.style,
            STYLE_FRAMES,
            &self.noise,
            self.batch,
        )
    }
}

fn rel_diff(a: &[f32], b: &[f32]) -> f32 {
    let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-6);
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max) / scale
}

/// Before timing: three frames of the runtime against `SamplerState` (f32: within 1e-5 of the pose's largest
/// entry, the bound `tests/runtime_equivalence.rs` justifies) or against the f32 runtime (bf16: within 2e-2).
/// Returns the worst relative difference.
pub fn validate_infer(m: &Model, options: RuntimeOptions, batch: usize) -> Result<f32, String> {
    let inp = InferInputs::new(m, batch, 8, 99);
    let s = m.sampler.config.state_dim;
    let (mut want, mut got) = (vec![0.0; batch * s], vec![0.0; batch * s]);
    let rt = m.runtime(options);
    let mut st = inp.start(&rt);
    let (worst, tol) = if options.precision == Precision::F32 {
        let dec = MoeStep::new(&m.moe.decoder, &m.pose);
        let mut r = SamplerState::start(
            &m.sampler,
            &m.params,
            &dec,
            &m.moe_params,
            &inp.context,
            &inp.context_phases,
            &inp.target,
            inp.len,
            &inp.style,
            STYLE_FRAMES,
            &inp.noise,
            batch,
        );
        let mut worst = 0.0f32;
        for _ in 0..3 {
            r.step(&PartEdits::none(), &mut want);
            st.step(&PartEdits::none(), &mut got);
            worst = worst.max(rel_diff(&got, &want));
        }
        (worst, 1e-5)
    } else {
        let rt32 = m.runtime(RuntimeOptions { precision: Precision::F32, ..options });
        let mut r = inp.start(&rt32);
        let mut worst = 0.0f32;
        for _ in 0..3 {
            r.step(&PartEdits::none(), &mut want);
            st.step(&PartEdits::none(), &mut got);
            worst = worst.max(rel_diff(&got, &want));
        }
        (worst, 2e-2)
    };
    // Written as a negated `<=` so that NaN fails.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    if !(worst <= tol) {
        return Err(format!(
            "{} {} batch {batch}: the runtime differs from the reference by {worst:.2e} of the pose (bound {tol:.0e})",
            m.config,
            options.precision.name()
        ));
    }
    Ok(worst)
}

/// A transition path timed the way a user runs it: the start (per transition) and the mean step over all N
/// frames of the transition, each the best over the repeats.
#[derive(Clone, Copy, Debug)]
pub struct PathTime {
    pub start: f64,
    pub frame: f64,
}

impl PathTime {
    fn best(reps: usize, mut run: impl FnMut() -> (f64, f64)) -> PathTime {
        let mut best = PathTime { start: f64::INFINITY, frame: f64::INFINITY };
        for _ in 0..reps.max(1) {
            let (start, frame) = run();
            best = PathTime { start: best.start.min(start), frame: best.frame.min(frame) };
        }
        best
    }
}

/// The API path beside the runtime it runs, on one bundle, for `batch` copies of `request` (its length N):
/// `runtime` is the bundle's runtime stepped N frames from random inputs of its shapes (state-space frames
/// out), `api` is [`BatchTransition`](crate::api::BatchTransition) (a [`Transition`](crate::api::Transition) at
/// batch 1) stepped to its end (world-space frames out: the steps plus the bridge, limb IK and everything else
/// the request turns on). Best of `reps` transitions each.
pub fn time_api(
    model: &crate::api::Model, request: &crate::api::Request, batch: usize, reps: usize,
) -> Result<(PathTime, PathTime), crate::api::ApiError> {
    use crate::api::{BatchTransition, Transition};
    let n = request.length;
    let rt = &model.runtime;
    let inp = InferInputs::for_sampler(&rt.sampler, batch, n, 3);
    let mut st = InferState::new(rt);
    let mut pose = vec![0.0; batch * rt.sampler.config.state_dim];
    let none = PartEdits::none();
    let runtime = PathTime::best(reps, || {
        let t = Instant::now();
        st.restart(&inp.context, &inp.context_phases, &inp.target, n, &inp.style, STYLE_FRAMES, &inp.noise, batch);
        let start = t.elapsed().as_secs_f64();
        let t = Instant::now();
        for _ in 0..n {
            st.step(&none, &mut pose);
        }
        (start, t.elapsed().as_secs_f64() / n as f64)
    });
    // A request that does not fit the model fails here, before timing; the timed starts below repeat it.
    BatchTransition::start(model, vec![request.clone(); batch])?;
    let api = PathTime::best(reps, || {
        let t = Instant::now();
        let steps = if batch == 1 {
            let mut tr = Transition::start(model, request.clone()).expect("started above");
            let start = t.elapsed().as_secs_f64();
            let t = Instant::now();
            while let Some(f) = tr.step() {
                std::hint::black_box(f);
            }
            (start, t.elapsed().as_secs_f64())
        } else {
            let mut tr = BatchTransition::start(model, vec![request.clone(); batch]).expect("started above");
            let start = t.elapsed().as_secs_f64();
            let t = Instant::now();
            while let Some(f) = tr.step() {
                std::hint::black_box(f);
            }
            (start, t.elapsed().as_secs_f64())
        };
        (steps.0, steps.1 / n as f64)
    });
    Ok((runtime, api))
}

/// Best seconds per frame over batches of frames lasting `min_seconds` in total (after warm-up frames).
pub fn time_frames(st: &mut InferState, min_seconds: f64) -> f64 {
    let mut pose = vec![0.0; st.state().len()];
    let none = PartEdits::none();
    for _ in 0..3 {
        st.step(&none, &mut pose);
    }
    crate::kernels::bench::time_best(min_seconds, || st.step(&none, &mut pose))
}

// ------------------------------------------------------------------ training steps

/// Splits `0..n` into `parts` contiguous ranges (as the training loop does).
fn chunks(n: usize, parts: usize) -> Vec<std::ops::Range<usize>> {
    crate::train::common::split_ranges(n, parts)
}

/// One sampler training step at batch B over L generated frames through the frozen BPMoE decoder, with the
/// batch split over `threads` workers (each its own caches and gradient arena), the gradients reduced in worker
/// order with weights `B_k / B`, then one AMSGrad update. The workers' shares of the (random) batch are
/// gathered once, at construction: data loading is not what this measures.
pub struct SamplerTrainStep {
    pub batch: usize,
    pub len: usize,
    /// Copies of the sampler and the decoder this step runs instead of the model's: for the column split
    /// (one worker with the whole batch, every GEMM split by columns over the threads) and for the per-step
    /// weight gradients. `None`: the model's own, batch split.
    own: Option<Box<(Sampler, MoeDecoder)>>,
    workers: Vec<SamplerWorkerBufs>,
    total: Grads,
    adam: Adam,
}

/// One worker's share of the batch (time-major) and its caches.
struct SamplerWorkerBufs {
    rows: usize,
    batch: SamplerBatch,
    seq: SeqCache<MoeStepCache>,
    grads: Grads,
    moe_grads: Grads,
    dout: Vec<StepGrads>,
}

/// Time-major slice of frames `0..t` for samples `r` of a `(T, B, dim)` buffer.
fn take_rows(src: &[f32], t: usize, b: usize, dim: usize, r: &std::ops::Range<usize>) -> Vec<f32> {
    let mut v = Vec::with_capacity(t * r.len() * dim);
    for f in 0..t {
        v.extend_from_slice(&src[(f * b + r.start) * dim..(f * b + r.end) * dim]);
    }
    v
}

impl SamplerTrainStep {
    /// The step with the batch split over `threads` workers.
    pub fn new(m: &Model, batch: usize, len: usize, threads: usize, seed: u64) -> Self {
        Self::with_split(m, batch, len, threads, seed, false)
    }

    /// The same step with each rollout step adding its own weight gradients (K = its rows), as before they
    /// were deferred to one GEMM per rollout (`Sampler::defer_weight_grads`): the comparison `bench train`
    /// prints.
    pub fn with_per_step_weight_grads(mut self, m: &Model) -> Self {
        let (mut s, d) = match self.own.take() {
            Some(own) => *own,
            None => (m.sampler.clone(), m.moe.decoder.clone()),
        };
        s.defer_weight_grads = false;
        self.own = Some(Box::new((s, d)));
        self
    }

    /// `columns`: one worker, every GEMM split by columns over `threads` (the batch is drawn the same).
    pub fn with_split(m: &Model, batch: usize, len: usize, threads: usize, seed: u64, columns: bool) -> Self {
        let cols = (columns && threads > 1).then(|| {
            let (mut s, mut d) = (m.sampler.clone(), m.moe.decoder.clone());
            s.set_par(par_of(threads));
            d.set_par(par_of(threads));
            Box::new((s, d))
        });
        let threads = if cols.is_some() { 1 } else { threads };
        let cfg = &m.sampler.config;
        let (s, p, t, e2) = (cfg.state_dim, cfg.phase_channels(), cfg.context + len, 2 * cfg.enc_out);
        let mut rng = Rng::new(seed);
        let states: Vec<f32> = (0..t * batch * s).map(|_| 0.3 * rng.normal()).collect();
        let phases: Vec<f32> = (0..t * batch * 2 * p).map(|_| 0.5 * rng.normal()).collect();
        let amps: Vec<f32> = (0..t * batch * p).map(|_| rng.uniform()).collect();
        let freqs: Vec<f32> = (0..t * batch * p).map(|_| 2.0 * rng.uniform()).collect();
        let style_dim = cfg.style_channels * STYLE_FRAMES;
        let style: Vec<f32> = (0..batch * style_dim).map(|_| rng.normal()).collect();
        let noise = m.sampler.draw_noise(batch, &mut rng);
        let workers = chunks(batch, threads)
            .into_iter()
            .map(|r| SamplerWorkerBufs {
                rows: r.len(),
                batch: SamplerBatch {
                    states: take_rows(&states, t, batch, s, &r),
                    phases: take_rows(&phases, t, batch, 2 * p, &r),
                    amps: take_rows(&amps, t, batch, p, &r),
                    freqs: take_rows(&freqs, t, batch, p, &r),
                    style: style[r.start * style_dim..r.end * style_dim].to_vec(),
                    noise: noise[r.start * e2..r.end * e2].to_vec(),
                },
                seq: SeqCache::default(),
                grads: m.params.new_grads(),
                moe_grads: m.moe_params.new_grads(),
                dout: Vec::new(),
            })
            .collect();
        SamplerTrainStep {
            batch,
            len,
            own: cols,
            workers,
            total: m.params.new_grads(),
            adam: Adam::new(AdamConfig::paper(), &m.params),
        }
    }

    /// Forward, loss, backward of every worker's share, the reduction; returns the loss. `update` also runs
    /// the optimizer on `params` (pass a copy of the model's, so the benchmark does not drift its weights).
    pub fn run(&mut self, m: &Model, params: &mut Params, update: bool) -> f64 {
        let cfg = &m.sampler.config;
        let (b, len) = (self.batch, self.len);
        // As the training loop does after every update (`Model::prepare_params`): timed with the step.
        m.sampler.prepack(params);
        let p_ref: &Params = params;
        let (sampler, decoder) = match self.own.as_deref() {
            Some((s, d)) => (s, d),
            None => (&m.sampler, &m.moe.decoder),
        };
        let losses = on_threads(self.workers.iter_mut(), |w| {
            let tr = w.batch.transition(w.rows, len, STYLE_FRAMES);
            let dec = MoeStep::new(decoder, &m.pose);
            sampler.rollout_forward(p_ref, &dec, &m.moe_params, &tr, &mut w.seq);
            let gt = w.batch.targets();
            let lp = rollout_loss(cfg, &dec.layout, &LossWeights::default(), &tr, &gt, &w.seq, &mut w.dout);
            let scale = w.rows as f32 / b as f32;
            scale_output_grads(&mut w.dout, scale);
            w.grads.zero();
            sampler.rollout_backward(p_ref, &mut w.grads, &dec, &m.moe_params, &mut w.moe_grads, &mut w.seq, &w.dout);
            lp.total() * scale as f64
        });
        reduce_and_update(&mut self.total, self.workers.iter().map(|w| &w.grads), &mut self.adam, params, update);
        losses.iter().sum()
    }

    /// Norm of the last reduced gradient.
    pub fn grad_norm(&self) -> f64 {
        self.total.norm()
    }

    /// FLOPs of one step: 2 per multiply-add; forward of every rollout step (the warm-up steps run the recurrent
    /// part only), backward of the sampler twice its forward (input and weight gradients), backward of the frozen
    /// decoder once its forward (input gradients only).
    pub fn flops(&self, m: &Model) -> f64 {
        let rt = m.runtime(RuntimeOptions::default());
        let n = STYLE_FRAMES - crate::models::style::STYLE_FRAMES_LOST;
        let c = rt.frame_flops_parts(self.batch, n);
        let wu = m.sampler.config.warmup() as f64;
        let l = self.len as f64;
        let (_, once) = crate::models::sampler::macs(&m.sampler.config, STYLE_FRAMES);
        let sampler_fwd = wu * c.recurrent + l * (c.recurrent + c.decoder) + 2.0 * once as f64 * self.batch as f64;
        3.0 * sampler_fwd + 2.0 * l * c.moe
    }
}

/// `f` of each worker on a thread of its own, flushing subnormals as the training loop's workers do; the
/// results in worker order.
fn on_threads<W: Send>(workers: impl Iterator<Item = W>, f: impl Fn(W) -> f64 + Sync) -> Vec<f64> {
    let f = &f;
    std::thread::scope(|sc| {
        let handles: Vec<_> = workers
            .map(|w| {
                sc.spawn(move || {
                    let _flush = crate::kernels::fpenv::FlushDenormals::new();
                    f(w)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("a benchmark worker panicked")).collect()
    })
}

/// The end of a split step: `total` = the workers' gradients added in worker order, then (if `update`) one
/// AMSGrad update of `params`.
fn reduce_and_update<'g>(
    total: &mut Grads, workers: impl Iterator<Item = &'g Grads>, adam: &mut Adam, params: &mut Params, update: bool,
) {
    total.zero();
    for g in workers {
        crate::kernels::vec::axpy(1.0, g.as_slice(), total.as_mut_slice());
    }
    if update {
        adam.step(params, total, 1e-4);
    }
}

/// One BPMoE training step at batch B over T frames (encoder + decoder rollout, losses, backward), split over
/// `threads` workers as above (the losses divide by the full batch, so the workers' gradients add), then one
/// AMSGrad update.
pub struct MoeTrainStep {
    pub batch: usize,
    pub frames: usize,
    data: Vec<RolloutData>,
    workers: Vec<(Rollout, Grads)>,
    total: Grads,
    adam: Adam,
    settings: LossSettings,
}

impl MoeTrainStep {
    pub fn new(m: &Model, batch: usize, frames: usize, threads: usize, seed: u64) -> Self {
        let (pose, cfg) = (&m.pose, &m.moe_cfg);
        let (s, jn, pd, zd, f) = (pose.state_dim(), pose.joints, cfg.phase_dim, cfg.z_dim, pose.feet.len());
        let mut rng = Rng::new(seed);
        let full = RolloutData {
            frames,
            batch,
            gt_states: (0..frames * batch * s).map(|_| 0.3 * rng.normal()).collect(),
            gt_pos: (0..frames * batch * jn * 3).map(|_| 10.0 * rng.normal()).collect(),
            phases: (0..frames * batch * pd).map(|_| 0.5 * rng.normal()).collect(),
            contacts: (0..frames * batch * f).map(|_| rng.uniform().max(0.0)).collect(),
            offsets: (0..batch).flat_map(|_| pose.offsets_cm.clone()).collect(),
            eps: (0..(frames - 1) * batch * zd).map(|_| rng.normal()).collect(),
            hip: (0..frames * batch * 9).map(|_| 0.3 * rng.normal()).collect(),
            state0: Vec::new(),
            targets: Vec::new(),
        };
        let settings = LossSettings {
            total_batch: batch,
            contact_weight: cfg.contact_weight,
            contact_count: contact_count(&full.contacts, frames, batch, f),
            regularize: false,
        };
        let data = chunks(batch, threads)
            .into_iter()
            .map(|r| RolloutData {
                frames,
                batch: r.len(),
                gt_states: take_rows(&full.gt_states, frames, batch, s, &r),
                gt_pos: take_rows(&full.gt_pos, frames, batch, jn * 3, &r),
                phases: take_rows(&full.phases, frames, batch, pd, &r),
                contacts: take_rows(&full.contacts, frames, batch, f, &r),
                offsets: full.offsets[r.start * jn * 3..r.end * jn * 3].to_vec(),
                eps: take_rows(&full.eps, frames - 1, batch, zd, &r),
                hip: take_rows(&full.hip, frames, batch, 9, &r),
                state0: Vec::new(),
                targets: Vec::new(),
            })
            .collect();
        let workers = (0..threads).map(|_| (Rollout::default(), m.moe_params.new_grads())).collect();
        MoeTrainStep {
            batch,
            frames,
            data,
            workers,
            total: m.moe_params.new_grads(),
            adam: Adam::new(AdamConfig::paper(), &m.moe_params),
            settings,
        }
    }

    /// Returns the loss; `update` also runs the optimizer on `params` (a copy of the model's).
    pub fn run(&mut self, m: &Model, params: &mut Params, update: bool) -> f64 {
        let (data, ls) = (&self.data, self.settings);
        for l in &m.moe.encoder.mlp.layers {
            l.prepack(params);
        }
        m.moe.decoder.prepack(params);
        let p_ref: &Params = params;
        let losses = on_threads(self.workers.iter_mut().zip(data), |((roll, g), d)| {
            g.zero();
            roll.forward_backward(&m.moe, p_ref, g, &m.pose, &m.moe_cfg, d, &ls, None).exact
        });
        reduce_and_update(&mut self.total, self.workers.iter().map(|(_, g)| g), &mut self.adam, params, update);
        losses.iter().sum()
    }

    pub fn grad_norm(&self) -> f64 {
        self.total.norm()
    }

    /// FLOPs of one step: the T-1 steps' encoder and decoder forward (all K experts), times 3 for forward +
    /// backward (input and weight gradients).
    pub fn flops(&self, m: &Model) -> f64 {
        let (cfg, pose) = (&m.moe_cfg, &m.pose);
        let (h, eh, z, g, k) = (cfg.hidden, cfg.encoder_hidden, cfg.z_dim, cfg.gate_hidden, cfg.experts);
        let (c, o, core) = (pose.cond_dim(), pose.out_dim(), pose.core_dim());
        let enc = 2 * core * eh + 2 * eh * eh + eh * 2 * z;
        let gate = (cfg.phase_dim + z) * g + g * g + g * k;
        let experts = k * (h * (c + z) + h * (h + z) + o * h);
        let macs = ((self.frames - 1) * self.batch * (enc + gate + experts)) as f64;
        3.0 * 2.0 * macs
    }
}

/// Before timing a training step: the losses and gradient norms of the split step and of a one-thread step on
/// the same batch must be finite and agree (loss within 1e-4 relative, gradient norm within 1e-3: the split only
/// reorders sums).
pub fn validate_train(what: &str, one: (f64, f64), split: (f64, f64)) -> Result<(), String> {
    let ((la, na), (lb, nb)) = (one, split);
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    let bad = !(la.is_finite() && na.is_finite() && na > 0.0)
        || !((la - lb).abs() <= 1e-4 * la.abs().max(1e-12))
        || !((na - nb).abs() <= 1e-3 * na);
    if bad {
        return Err(format!("{what}: loss {lb} vs one-thread {la}, gradient norm {nb} vs {na}: they should agree"));
    }
    Ok(())
}

/// Best seconds of `step()` over at least `runs` calls and `min_seconds`.
pub fn time_steps(runs: usize, min_seconds: f64, step: impl FnMut() -> f64) -> Result<f64, String> {
    time_steps_cpu(runs, min_seconds, step).map(|(wall, _)| wall)
}

/// [`time_steps`], also returning the process CPU seconds (all threads, user + system) of the fastest step:
/// on a machine shared with other work the wall time includes waiting for a core, the CPU time does not
/// (10 ms resolution; `None` where `/proc/self/stat` cannot be read).
pub fn time_steps_cpu(
    runs: usize, min_seconds: f64, mut step: impl FnMut() -> f64,
) -> Result<(f64, Option<f64>), String> {
    let mut best = (f64::INFINITY, None);
    let start = Instant::now();
    let mut done = 0;
    while done < runs || start.elapsed().as_secs_f64() < min_seconds {
        let (t, c0) = (Instant::now(), process_cpu_seconds());
        let l = step();
        let (wall, c1) = (t.elapsed().as_secs_f64(), process_cpu_seconds());
        if wall < best.0 {
            best = (wall, c0.zip(c1).map(|(a, b)| b - a));
        }
        if !l.is_finite() {
            return Err(format!("the loss became {l} during timing"));
        }
        done += 1;
    }
    Ok(best)
}

/// User + system CPU seconds of this process so far (Linux `/proc/self/stat`, clock ticks of 10 ms).
pub fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15 (1-based).
    let rest = &stat[stat.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let (u, s): (f64, f64) = (f.get(11)?.parse().ok()?, f.get(12)?.parse().ok()?);
    Some((u + s) / 100.0)
}

pub use crate::runtime::FrameFlops;

/// `Par` for a thread count.
pub fn par_of(threads: usize) -> Par {
    if threads <= 1 {
        Par::Seq
    } else {
        Par::Rayon(threads)
    }
}
