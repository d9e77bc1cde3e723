//! Per-frame body-part phase labels, stored as named sections of the dataset cache.
//!
//! Written by `phasewise train phase ... --label` (or `--label-only --model DIR`) after the phase autoencoder
//! is trained: every frame of every sequence (originals and augmentations alike, so the later stages can
//! read labels wherever they read frames) gets, for each part and phase channel, the autoencoder's
//! (A, F, S, B) from the window centred on that frame (edge frames: reflected windows, see
//! `models::pae::Pae::label_sequence`).
//!
//! Sections for a scheme of `n` parts (`P = n` parts, `m` channels, `N` = all frames of all sequences, in the
//! order of the frame arrays, so frame `Sequence::offset + t` is frame t of that sequence):
//! * `phase.parts{n}.meta`  (bytes, JSON [`PhaseLabelsMeta`]: part names, m, fps, frame count, model digest)
//! * `phase.parts{n}.A`, `.F` (Hz, the autoencoder's spectral frequency), `.S` (cycles, (-1/2, 1/2]), `.B`:
//!   f32 `(N, P, m)`
//! * `phase.parts{n}.dS`: f32 `(N, P, m)`, the frequency the sampler learns (METHOD §4.1):
//!   `wrap(S_t - S_{t-1}) / dt` in Hz with `wrap` into [-1/2, 1/2); at a sequence's first frame the forward
//!   difference `S_1 - S_0` is used (so it is defined on every frame and never crosses a sequence boundary).
//!
//! Amplitudes are stored as the autoencoder outputs them. Every consumer (the BPMoE's gate, the sampler's
//! inputs, targets and phase update, the editing API) turns them into phase vectors with [`phase_vector`] and
//! scales amplitude targets by [`AMPLITUDE_SCALE`], so the convention lives in exactly one place.

use super::cache::{f32_bytes, Dtype};
use super::dataset::Dataset;

/// The meta section of one scheme's labels.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhaseLabelsMeta {
    pub parts: usize,
    pub part_names: Vec<String>,
    pub channels: usize,
    pub fps: f32,
    /// N: frames labelled (all frames of the dataset).
    pub frames: usize,
    /// Where the labels came from (the model directory and its training step), for provenance.
    pub model: String,
}

/// Labels of one scheme for every frame of a dataset.
#[derive(Clone, Debug, PartialEq)]
pub struct PhaseLabels {
    pub meta: PhaseLabelsMeta,
    /// `(N, P, m)` each.
    pub amp: Vec<f32>,
    pub freq: Vec<f32>,
    pub shift: Vec<f32>,
    pub offset: Vec<f32>,
    /// `(N, P, m)` wrapped phase difference / dt (Hz).
    pub dshift: Vec<f32>,
}

/// RSMT's amplitude scaling before building phase vectors (METHOD §4.1, "Using the labels downstream"):
/// raw autoencoder amplitudes are ~0.01-0.1, and x10 brings the gate's inputs to order 1.
pub const AMPLITUDE_SCALE: f32 = 10.0;

/// The phase vector of one frame from its labels `A`, `S` (`(P, m)`, label order): for each (part, channel)
/// `k`, `out[2k] = 10 A_k sin 2π S_k`, `out[2k+1] = 10 A_k cos 2π S_k` (paper eq. 1: sin, then cos).
///
/// This is the one convention of the whole pipeline: the BPMoE's gate is trained on it, the sampler reads,
/// predicts and rotates it (`models::sampler::phase_update` advances S in this (sin, cos) order), and the
/// sampler's amplitude target is `AMPLITUDE_SCALE * A`, the length of each pair.
pub fn phase_vector(amp: &[f32], shift: &[f32], out: &mut [f32]) {
    assert!(amp.len() == shift.len() && out.len() == 2 * amp.len(), "phase_vector: shapes");
    for k in 0..amp.len() {
        let (sn, cs) = (2.0 * std::f32::consts::PI * shift[k]).sin_cos();
        out[2 * k] = AMPLITUDE_SCALE * amp[k] * sn;
        out[2 * k + 1] = AMPLITUDE_SCALE * amp[k] * cs;
    }
}

/// `x` wrapped into [-1/2, 1/2).
pub fn wrap_half(x: f32) -> f32 {
    x - (x + 0.5).floor()
}

/// The sampler's frequency of one sequence from its `S (frames, width)`: `wrap(S_t - S_{t-1}) * fps`, with the
/// forward difference at frame 0.
pub fn wrapped_frequency(shift: &[f32], frames: usize, width: usize, fps: f32) -> Vec<f32> {
    assert_eq!(shift.len(), frames * width, "wrapped_frequency: S is not (frames={frames}, {width})");
    let mut out = vec![0.0; shift.len()];
    for t in 0..frames {
        let (later, earlier) = if t > 0 {
            (t, t - 1)
        } else if frames > 1 {
            (1, 0)
        } else {
            (0, 0)
        };
        for c in 0..width {
            out[t * width + c] = wrap_half(shift[later * width + c] - shift[earlier * width + c]) * fps;
        }
    }
    out
}

impl PhaseLabels {
    pub fn prefix(parts: usize) -> String {
        format!("phase.parts{parts}")
    }

    /// Values per frame (P * m).
    pub fn width(&self) -> usize {
        self.meta.parts * self.meta.channels
    }

    /// Add (or replace) the sections in `ds`; `Dataset::save` writes them.
    pub fn store(&self, ds: &mut Dataset) {
        let pre = Self::prefix(self.meta.parts);
        let meta = serde_json::to_vec(&self.meta).expect("labels meta serialises");
        ds.set_extra(&format!("{pre}.meta"), Dtype::Bytes, meta);
        for (name, v) in
            [("A", &self.amp), ("F", &self.freq), ("S", &self.shift), ("B", &self.offset), ("dS", &self.dshift)]
        {
            ds.set_extra(&format!("{pre}.{name}"), Dtype::F32, f32_bytes(v));
        }
    }

    /// The labels of the `parts` scheme stored in `ds`, `Ok(None)` if there are none. A section that does not
    /// match the dataset (another frame count, wrong length) is an error saying to relabel.
    pub fn load(ds: &Dataset, parts: usize) -> Result<Option<PhaseLabels>, String> {
        let pre = Self::prefix(parts);
        let Some(meta) = ds.extra(&format!("{pre}.meta")) else {
            return Ok(None);
        };
        let relabel = "relabel with `phasewise train phase --label-only --model <dir> --data <cache>`";
        let meta: PhaseLabelsMeta =
            serde_json::from_slice(&meta.data).map_err(|e| format!("{pre}.meta is malformed ({e}); {relabel}"))?;
        let total: usize = ds.sequences.iter().map(|s| s.frames).sum();
        if meta.frames != total {
            return Err(format!(
                "{pre} labels cover {} frames but the dataset has {total} (it was rebuilt); {relabel}",
                meta.frames
            ));
        }
        let n = meta.frames * meta.parts * meta.channels;
        let read = |name: &str| -> Result<Vec<f32>, String> {
            let s = ds
                .extra(&format!("{pre}.{name}"))
                .ok_or_else(|| format!("section {pre}.{name} is missing; {relabel}"))?;
            if s.dtype != Dtype::F32 || s.data.len() != 4 * n {
                return Err(format!("section {pre}.{name} has {} bytes, expected {} f32; {relabel}", s.data.len(), n));
            }
            Ok(s.data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
        };
        Ok(Some(PhaseLabels {
            amp: read("A")?,
            freq: read("F")?,
            shift: read("S")?,
            offset: read("B")?,
            dshift: read("dS")?,
            meta,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_and_wrapped_frequency() {
        assert_eq!(wrap_half(0.25), 0.25);
        assert_eq!(wrap_half(0.75), -0.25);
        assert_eq!(wrap_half(-0.5), -0.5);
        assert_eq!(wrap_half(0.5), -0.5);
        // A phase advancing 0.1 cycle per frame, wrapping at 1/2: the wrapped difference is 0.1 everywhere,
        // i.e. 3 Hz at 30 fps, including at frame 0 (forward difference) and across the wrap.
        let s: Vec<f32> = (0..12).map(|t| wrap_half(0.1 * t as f32)).collect();
        let f = wrapped_frequency(&s, 12, 1, 30.0);
        assert!(f.iter().all(|&v| (v - 3.0).abs() < 1e-4), "{f:?}");
    }
}
