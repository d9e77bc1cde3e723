//! One parameter arena with named slots, and a gradient arena of the same layout.
//!
//! Every learnable float of a model lives in one `Vec<f32>` ([`Params`]); a [`Slot`] names a contiguous range of it
//! (`"moe.expert1.w"`, shape `[out, in]`). Layers keep [`ParamId`]s, never weights, so the optimizer is one flat
//! loop over the arena, checkpoints are "one tensor per slot", and adding a tensor is one `add` call (no
//! positional tables to keep in step). [`Grads`] has exactly the same offsets; `new_grads` makes one, zeroed.
//!
//! Initialisation follows PyTorch's defaults so results are comparable with the reference code:
//! `nn.Linear`/`nn.Conv1d` weights use `kaiming_uniform_(a = sqrt(5))`, whose bound works out to
//! `gain * sqrt(3 / fan_in)` with `gain = sqrt(2 / (1 + 5))`, i.e. exactly `1 / sqrt(fan_in)`
//! ([`Init::KaimingUniform`]), and their biases use `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` ([`Init::Uniform`]).

use std::collections::HashMap;

use phasewise_kernels::gemm::{sgemm, PackedB};
use phasewise_kernels::{Par, Trans};

use crate::rng::Rng;

/// Index of a slot in its [`Params`] (only meaningful for the arena that issued it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ParamId(pub usize);

/// A named, shaped, contiguous range of the arena.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Slot {
    pub name: String,
    pub shape: Vec<usize>,
    pub offset: usize,
    pub len: usize,
    /// Whether the optimizer applies weight decay to this slot (the paper: only the style encoder).
    pub weight_decay: bool,
    /// Whether the optimizer updates this slot. `false` for buffers that live in the arena only to be saved
    /// with it (batch-norm running statistics, [`Params::add_buffer`]) and for frozen layers
    /// ([`Params::set_trainable`]; stage 2 freezes the MoE decoder). The gradient check skips such slots.
    pub trainable: bool,
}

impl Slot {
    /// The arena range of this slot.
    pub fn range(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.len
    }
}

/// How a slot's values start.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Init {
    Zeros,
    Ones,
    Const(f32),
    /// `U(-b, b)`.
    Uniform(f32),
    /// PyTorch's default for linear and conv weights: `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` (see module docs).
    KaimingUniform {
        fan_in: usize,
    },
    /// `N(0, std^2)`.
    Normal(f32),
}

impl Init {
    /// PyTorch's default bias initialisation for a layer with this fan-in: `U(±1/sqrt(fan_in))`.
    pub fn bias_for(fan_in: usize) -> Init {
        Init::Uniform(1.0 / (fan_in.max(1) as f32).sqrt())
    }

    fn fill(self, v: &mut [f32], rng: &mut Rng) {
        match self {
            Init::Zeros => v.fill(0.0),
            Init::Ones => v.fill(1.0),
            Init::Const(c) => v.fill(c),
            Init::Uniform(b) => v.iter_mut().for_each(|x| *x = rng.range(-b, b)),
            Init::KaimingUniform { fan_in } => {
                let b = 1.0 / (fan_in.max(1) as f32).sqrt();
                v.iter_mut().for_each(|x| *x = rng.range(-b, b))
            }
            Init::Normal(std) => v.iter_mut().for_each(|x| *x = std * rng.normal()),
        }
    }
}

/// The parameter arena.
#[derive(Clone, Debug, Default)]
pub struct Params {
    values: Vec<f32>,
    slots: Vec<Slot>,
    by_name: HashMap<String, ParamId>,
    /// Prepacked GEMM operands of weight matrices, by slot ([`Params::prepack_matrix`]). Every mutable access
    /// to the values drops all of them, so a pack can never be older than its weights.
    packs: Vec<Option<Box<MatrixPacks>>>,
}

/// A weight matrix `W (rows, cols)` (row-major, PyTorch's `(out, in)`) packed once as both B operands the
/// layers multiply by: `Wᵀ` for `y = x Wᵀ` and `W` for `dx = dY W` (see `nn::matmul`). A training step
/// runs each product once per rollout step and worker: packing once per update instead of on every call
/// measured 1.2-1.35x on the sampler's 16-row products (`tune packed`).
#[derive(Clone, Debug)]
pub struct MatrixPacks {
    pub rows: usize,
    pub cols: usize,
    /// op(B) = Wᵀ, `cols x rows`.
    pub wt: PackedB,
    /// op(B) = W, `rows x cols`.
    pub w: PackedB,
}

impl Params {
    pub fn new() -> Self {
        Self::default()
    }

    /// Register a slot and initialise it. Panics on a duplicate name (two layers built with the same prefix is a
    /// programming error that would otherwise silently share or shadow weights).
    pub fn add(&mut self, name: &str, shape: &[usize], init: Init, rng: &mut Rng) -> ParamId {
        assert!(!self.by_name.contains_key(name), "Params::add: duplicate slot name {name:?}");
        let len: usize = shape.iter().product();
        let offset = self.values.len();
        self.values.resize(offset + len, 0.0);
        init.fill(&mut self.values[offset..], rng);
        let id = ParamId(self.slots.len());
        self.slots.push(Slot {
            name: name.to_string(),
            shape: shape.to_vec(),
            offset,
            len,
            weight_decay: false,
            trainable: true,
        });
        self.by_name.insert(name.to_string(), id);
        id
    }

    /// Register a non-trainable slot: saved and loaded with the weights, never touched by the optimizer, skipped
    /// by the gradient check (e.g. batch-norm running statistics).
    pub fn add_buffer(&mut self, name: &str, shape: &[usize], init: Init, rng: &mut Rng) -> ParamId {
        let id = self.add(name, shape, init, rng);
        self.slots[id.0].trainable = false;
        id
    }

    /// Freeze (`false`) or unfreeze one slot.
    pub fn set_trainable(&mut self, id: ParamId, on: bool) {
        self.slots[id.0].trainable = on;
    }

    /// Freeze or unfreeze every slot whose name starts with `prefix`; returns how many matched.
    pub fn set_trainable_prefix(&mut self, prefix: &str, on: bool) -> usize {
        self.for_prefix(prefix, |s| s.trainable = on)
    }

    /// Mark one slot for (or exempt it from) weight decay.
    pub fn set_weight_decay(&mut self, id: ParamId, on: bool) {
        self.slots[id.0].weight_decay = on;
    }

    /// Mark every slot whose name starts with `prefix` (e.g. `"style_encoder."`); returns how many matched.
    pub fn set_weight_decay_prefix(&mut self, prefix: &str, on: bool) -> usize {
        self.for_prefix(prefix, |s| s.weight_decay = on)
    }

    /// Apply `f` to every slot whose name starts with `prefix`; returns how many there were.
    fn for_prefix(&mut self, prefix: &str, mut f: impl FnMut(&mut Slot)) -> usize {
        let mut n = 0;
        for s in self.slots.iter_mut().filter(|s| s.name.starts_with(prefix)) {
            f(s);
            n += 1;
        }
        n
    }

    pub fn value(&self, id: ParamId) -> &[f32] {
        let s = &self.slots[id.0];
        &self.values[s.offset..s.offset + s.len]
    }

    pub fn value_mut(&mut self, id: ParamId) -> &mut [f32] {
        self.packs.clear();
        let s = &self.slots[id.0];
        &mut self.values[s.offset..s.offset + s.len]
    }

    pub fn slot(&self, id: ParamId) -> &Slot {
        &self.slots[id.0]
    }

    pub fn slots(&self) -> &[Slot] {
        &self.slots
    }

    /// `(id, slot)` for every slot, in registration order.
    pub fn iter(&self) -> impl Iterator<Item = (ParamId, &Slot)> {
        self.slots.iter().enumerate().map(|(i, s)| (ParamId(i), s))
    }

    pub fn id(&self, name: &str) -> Option<ParamId> {
        self.by_name.get(name).copied()
    }

    /// Total number of floats.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    pub fn as_slice(&self) -> &[f32] {
        &self.values
    }

    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        self.packs.clear();
        &mut self.values
    }

    /// Packs slot `id`, a `rows x cols` matrix, as both GEMM B operands ([`MatrixPacks`]) until the next
    /// mutable access to the values. Panics if the slot does not hold `rows * cols` floats.
    pub fn prepack_matrix(&mut self, id: ParamId, rows: usize, cols: usize) {
        let w = self.value(id);
        assert_eq!(w.len(), rows * cols, "prepack_matrix: slot {} is not {rows} x {cols}", self.slots[id.0].name);
        let packs = MatrixPacks {
            rows,
            cols,
            wt: PackedB::pack(Trans::T, cols, rows, w, cols),
            w: PackedB::pack(Trans::N, rows, cols, w, cols),
        };
        if self.packs.len() < self.slots.len() {
            self.packs.resize_with(self.slots.len(), || None);
        }
        self.packs[id.0] = Some(Box::new(packs));
    }

    /// The packs of slot `id` if it was prepacked since the last change of the values.
    pub fn packs(&self, id: ParamId) -> Option<&MatrixPacks> {
        self.packs.get(id.0).and_then(|p| p.as_deref())
    }

    /// Drops every pack (they are also dropped by any mutable access to the values).
    pub fn drop_packs(&mut self) {
        self.packs.clear();
    }

    /// A zeroed gradient arena with this layout.
    pub fn new_grads(&self) -> Grads {
        Grads {
            data: vec![0.0; self.values.len()],
            ranges: self.slots.iter().map(|s| (s.offset, s.len)).collect(),
            deferred: Vec::new(),
            deferring: false,
            pending: false,
        }
    }

    /// The slot and index-within-slot of an arena position (for error messages: "NaN in moe.expert1.w[42]").
    pub fn locate(&self, flat: usize) -> Option<(&Slot, usize)> {
        // Slots are contiguous and in offset order, so binary search on the offsets.
        let i = self.slots.partition_point(|s| s.offset + s.len <= flat);
        self.slots.get(i).filter(|s| s.range().contains(&flat)).map(|s| (s, flat - s.offset))
    }

    /// The first non-finite value in `data` (an arena-shaped slice: values or gradients), as `(slot, index)`.
    pub fn first_non_finite<'a>(&'a self, data: &[f32]) -> Option<(&'a Slot, usize)> {
        assert_eq!(data.len(), self.len(), "first_non_finite: slice is not arena-shaped");
        data.iter().position(|v| !v.is_finite()).and_then(|i| self.locate(i))
    }
}

/// The gradient arena: same offsets as the [`Params`] that made it.
///
/// It can also hold weight-gradient products back ([`Grads::defer_outer_products`]): a layer run once per
/// step of a rollout adds `dW += dYᵀ X` with only the batch's rows (K = 16 per training worker), which reads
/// and writes all of `dW` for a few flops per element. Deferred, the rows of every step are stacked and
/// [`Grads::flush_outer_products`] adds them in one GEMM per weight with K = steps x batch, at the kernel's
/// compute rate. Reading the arena while products are pending is a bug, and panics.
#[derive(Clone, Debug)]
pub struct Grads {
    data: Vec<f32>,
    ranges: Vec<(usize, usize)>,
    /// The stacked operands of deferred products (kept between rollouts so they allocate once).
    deferred: Vec<DeferredOuter>,
    /// Products are being deferred now.
    deferring: bool,
    /// Some deferred product has rows not yet added.
    pending: bool,
}

/// `dW += dYᵀ X` for one weight slot, its operands' rows stacked: `dy (k, rows)`, `x (k, cols)`.
#[derive(Clone, Debug)]
struct DeferredOuter {
    id: ParamId,
    rows: usize,
    cols: usize,
    k: usize,
    dy: Vec<f32>,
    x: Vec<f32>,
}

impl Grads {
    pub fn get(&self, id: ParamId) -> &[f32] {
        self.assert_complete("get");
        let (o, l) = self.ranges[id.0];
        &self.data[o..o + l]
    }

    fn assert_complete(&self, what: &str) {
        assert!(!self.pending, "Grads::{what} with deferred weight-gradient products pending: flush them first");
    }

    /// `dW += dYᵀ X` for the weight slot `id` stored `(rows, cols)`, `dy (k, rows)`, `x (k, cols)`: now, or
    /// at the next [`flush_outer_products`](Self::flush_outer_products) while deferring.
    #[allow(clippy::too_many_arguments)]
    pub fn add_outer(&mut self, par: Par, id: ParamId, rows: usize, cols: usize, k: usize, dy: &[f32], x: &[f32]) {
        assert!(dy.len() >= k * rows && x.len() >= k * cols, "Grads::add_outer: dy or x shorter than (k={k}, ..)");
        assert_eq!(self.ranges[id.0].1, rows * cols, "Grads::add_outer: the slot is not ({rows}, {cols})");
        if k == 0 {
            return;
        }
        if !self.deferring {
            let (o, l) = self.ranges[id.0];
            let dw = &mut self.data[o..o + l];
            sgemm(par, Trans::T, Trans::N, rows, cols, k, 1.0, dy, rows, x, cols, 1.0, dw, cols);
            return;
        }
        let at = match self.deferred.iter().position(|d| d.id == id) {
            Some(at) => at,
            None => {
                self.deferred.push(DeferredOuter { id, rows, cols, k: 0, dy: Vec::new(), x: Vec::new() });
                self.deferred.len() - 1
            }
        };
        let d = &mut self.deferred[at];
        assert!(
            d.rows == rows && d.cols == cols,
            "Grads::add_outer: the slot was deferred as ({}, {})",
            d.rows,
            d.cols
        );
        let k0 = d.k;
        d.k += k;
        // Grow to the largest rollout seen, then reuse: no allocation after the first rollout.
        if d.dy.len() < d.k * rows {
            d.dy.resize(d.k * rows, 0.0);
            d.x.resize(d.k * cols, 0.0);
        }
        d.dy[k0 * rows..d.k * rows].copy_from_slice(&dy[..k * rows]);
        d.x[k0 * cols..d.k * cols].copy_from_slice(&x[..k * cols]);
        self.pending = true;
    }

    /// Starts deferring [`add_outer`](Self::add_outer) products. Returns false if they already were (a caller
    /// further out flushes them), so a nested user flushes only what it started.
    pub fn defer_outer_products(&mut self) -> bool {
        !std::mem::replace(&mut self.deferring, true)
    }

    /// Adds every deferred product (one GEMM per weight, under `par`) and stops deferring.
    pub fn flush_outer_products(&mut self, par: Par) {
        for d in &mut self.deferred {
            if d.k > 0 {
                let (o, l) = self.ranges[d.id.0];
                let (r, c, k) = (d.rows, d.cols, d.k);
                let dw = &mut self.data[o..o + l];
                sgemm(par, Trans::T, Trans::N, r, c, k, 1.0, &d.dy, r, &d.x, c, 1.0, dw, c);
                d.k = 0;
            }
        }
        self.deferring = false;
        self.pending = false;
    }

    pub fn get_mut(&mut self, id: ParamId) -> &mut [f32] {
        let (o, l) = self.ranges[id.0];
        &mut self.data[o..o + l]
    }

    /// The one `zero_grad` (pending deferred products are dropped with the rest).
    pub fn zero(&mut self) {
        self.data.fill(0.0);
        for d in &mut self.deferred {
            d.k = 0;
        }
        self.pending = false;
    }

    pub fn len(&self) -> usize {
        self.data.len()
    }

    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    pub fn as_slice(&self) -> &[f32] {
        self.assert_complete("as_slice");
        &self.data
    }

    pub fn as_mut_slice(&mut self) -> &mut [f32] {
        self.assert_complete("as_mut_slice");
        &mut self.data
    }

    /// `self += other` (e.g. summing per-thread gradient arenas). Panics if the layouts differ.
    pub fn add_from(&mut self, other: &Grads) {
        assert_eq!(self.ranges, other.ranges, "Grads::add_from: arenas of different layouts");
        other.assert_complete("add_from");
        phasewise_kernels::vec::axpy(1.0, &other.data, &mut self.data);
    }

    /// Global L2 norm over every slot, accumulated in f64.
    pub fn norm(&self) -> f64 {
        self.assert_complete("norm");
        self.data.iter().map(|&g| (g as f64) * (g as f64)).sum::<f64>().sqrt()
    }

    /// Global gradient-norm clipping: if the norm exceeds `max`, scale everything by `max / norm`.
    /// Returns the norm before clipping (log it: a spike is the first sign of a diverging run).
    /// A non-finite norm is returned unchanged and nothing is scaled, so the caller's NaN check still sees it.
    pub fn clip_norm(&mut self, max: f64) -> f64 {
        let n = self.norm();
        if n.is_finite() && n > max && n > 0.0 {
            phasewise_kernels::vec::scale((max / n) as f32, &mut self.data);
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deferred outer products equal the immediate ones once flushed; `zero` drops pending ones too.
    #[test]
    fn deferred_outer_products_add_up_at_the_flush_and_zero_drops_them() {
        let mut p = Params::new();
        let w = p.add("w", &[2, 3], Init::Zeros, &mut Rng::new(1));
        let (dy, x) = ([1.0f32, 2.0, 3.0, 4.0], [1.0f32, 0.0, -1.0, 2.0, 1.0, 0.5]);
        let mut now = p.new_grads();
        now.add_outer(Par::Seq, w, 2, 3, 2, &dy, &x);
        // dW[o][i] = Σ_n dy[n][o] x[n][i]: row 0 = 1 (1, 0, -1) + 3 (2, 1, 0.5), row 1 = 2 (..) + 4 (..).
        assert_eq!(now.get(w), &[7.0, 3.0, 0.5, 10.0, 4.0, 0.0]);
        let mut later = p.new_grads();
        assert!(later.defer_outer_products());
        later.add_outer(Par::Seq, w, 2, 3, 1, &dy[..2], &x[..3]);
        later.add_outer(Par::Seq, w, 2, 3, 1, &dy[2..], &x[3..]);
        assert_eq!(later.get_mut(w), &[0.0; 6], "nothing is added before the flush");
        later.flush_outer_products(Par::Seq);
        assert_eq!(later.get(w), now.get(w));
        assert!(later.defer_outer_products());
        later.add_outer(Par::Seq, w, 2, 3, 2, &dy, &x);
        later.zero();
        later.flush_outer_products(Par::Seq);
        assert_eq!(later.get(w), &[0.0; 6], "zero should drop the pending products");
    }

    #[test]
    fn slots_are_named_contiguous_and_initialised() {
        let mut rng = Rng::new(1);
        let mut p = Params::new();
        let w = p.add("lin.w", &[3, 4], Init::KaimingUniform { fan_in: 4 }, &mut rng);
        let b = p.add("lin.b", &[3], Init::Const(0.25), &mut rng);
        assert_eq!(p.len(), 15);
        assert_eq!(p.slot(b).offset, 12);
        assert_eq!(p.id("lin.w"), Some(w));
        assert_eq!(p.id("nope"), None);
        assert!(p.value(w).iter().all(|v| v.abs() <= 0.5) && p.value(w).iter().any(|&v| v != 0.0));
        assert_eq!(p.value(b), &[0.25; 3]);
        assert_eq!(p.locate(13).map(|(s, i)| (s.name.as_str(), i)), Some(("lin.b", 1)));
        assert!(p.locate(15).is_none());
        let mut g = p.new_grads();
        g.get_mut(b)[2] = 3.0;
        g.get_mut(w)[0] = 4.0;
        assert_eq!(g.norm(), 5.0);
        assert_eq!(g.clip_norm(1.0), 5.0);
        assert!((g.norm() - 1.0).abs() < 1e-6);
        g.as_mut_slice()[14] = f32::NAN;
        assert_eq!(p.first_non_finite(g.as_slice()).map(|(s, i)| (s.name.as_str(), i)), Some(("lin.b", 2)));
    }

    #[test]
    fn buffers_and_frozen_slots_are_not_trainable() {
        let mut rng = Rng::new(1);
        let mut p = Params::new();
        let w = p.add("lin.w", &[3, 4], Init::Zeros, &mut rng);
        let b = p.add("lin.b", &[3], Init::Zeros, &mut rng);
        assert!(p.slot(w).trainable && !p.slot(w).weight_decay);
        let buf = p.add_buffer("bn.running_var", &[2], Init::Ones, &mut rng);
        assert!(!p.slot(buf).trainable);
        assert_eq!(p.value(buf), &[1.0, 1.0]);
        assert_eq!(p.set_trainable_prefix("lin.", false), 2);
        assert!(!p.slot(w).trainable && !p.slot(b).trainable);
        p.set_trainable(b, true);
        assert!(p.slot(b).trainable);
    }

    #[test]
    #[should_panic(expected = "duplicate slot name")]
    fn duplicate_name_panics() {
        let mut rng = Rng::new(1);
        let mut p = Params::new();
        p.add("a", &[1], Init::Zeros, &mut rng);
        p.add("a", &[1], Init::Zeros, &mut rng);
    }
}
