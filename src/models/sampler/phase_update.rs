//! The phase update of the sampler (paper eq. 4, METHOD §4.3 "Phase update"), per phase channel.
//!
//! Each channel j is a pair `Θ_j = (A sin 2πS, A cos 2πS)` (paper eq. 1: odd entry sin, even entry cos; the
//! pair layout of the whole vector is part-major, channel by channel). Given the current phase `θ`, the
//! predicted phase `p̂`, amplitude `Â` and frequency `F̂` (cycles per second) and the frame time `dt`:
//!
//! ```text
//! n  = θ / |θ|                                   (|v| = sqrt(v·v + E), E = 1e-8, so 0 stays finite)
//! φ  = 2π F̂ dt;  r = R(φ) n  with  r_x = n_x cos φ + n_y sin φ,  r_y = n_y cos φ - n_x sin φ
//!                                                (advances S by F̂ dt: (sin(a+φ), cos(a+φ)))
//! t  = Â r                                       (Θ̃, the rotated phase)
//! a1 = |t|, u1 = t / a1;  a2 = |p̂|, u2 = p̂ / a2
//! m  = (u1 + u2) / 2,  w = m / |m|,  h = (a1 + a2) / 2
//! Θ' = h w                                       (slerp at 1/2 of the angles, lerp of the amplitudes)
//! ```
//!
//! Backward (`g = dL/dΘ'`), with the normalisation's adjoint `N(v, |v|, du) = du/|v| - v (v·du)/|v|³`:
//! `dw = h g`, `dh = g·w`; `dm = N(m, |m|, dw)`; `du1 = du2 = dm/2`; `da1 = da2 = dh/2`;
//! `dp̂ = N(p̂, a2, du2) + da2 p̂/a2`; `dt = N(t, a1, du1) + da1 t/a1`; `dÂ = dt·r`, `dr = Â dt`;
//! `dn_x = dr_x cos φ - dr_y sin φ`, `dn_y = dr_x sin φ + dr_y cos φ`;
//! `dφ = -sin φ (dr_x n_x + dr_y n_y) + cos φ (dr_x n_y - dr_y n_x)`, `dF̂ = 2π dt dφ`; `dθ = N(θ, |θ|, dn)`.

const E: f32 = 1e-8;

#[inline]
fn norm2(x: f32, y: f32) -> f32 {
    (x * x + y * y + E).sqrt()
}

/// Adjoint of `u = v / |v|`: adds `du/|v| - v (v·du)/|v|³` to `dv`.
#[inline]
fn norm_adjoint(vx: f32, vy: f32, r: f32, dux: f32, duy: f32, dv: &mut [f32; 2]) {
    let dot = vx * dux + vy * duy;
    let r3 = r * r * r;
    dv[0] += dux / r - vx * dot / r3;
    dv[1] += duy / r - vy * dot / r3;
}

/// The forward's intermediates of one channel (backward recomputes them rather than caching 20 floats).
struct Pair {
    t: [f32; 2],
    r0: f32,
    n: [f32; 2],
    sc: (f32, f32),
    r: [f32; 2],
    q: [f32; 2],
    a1: f32,
    p: [f32; 2],
    a2: f32,
    m: [f32; 2],
    rm: f32,
    h: f32,
}

impl Pair {
    fn new(theta: [f32; 2], phat: [f32; 2], amp: f32, freq: f32, dt: f32) -> Self {
        let r0 = norm2(theta[0], theta[1]);
        let n = [theta[0] / r0, theta[1] / r0];
        let (s, c) = (2.0 * std::f32::consts::PI * dt * freq).sin_cos();
        let r = [n[0] * c + n[1] * s, n[1] * c - n[0] * s];
        let q = [amp * r[0], amp * r[1]];
        let a1 = norm2(q[0], q[1]);
        let a2 = norm2(phat[0], phat[1]);
        let m = [(q[0] / a1 + phat[0] / a2) * 0.5, (q[1] / a1 + phat[1] / a2) * 0.5];
        let rm = norm2(m[0], m[1]);
        Pair { t: theta, r0, n, sc: (s, c), r, q, a1, p: phat, a2, m, rm, h: 0.5 * (a1 + a2) }
    }

    fn out(&self) -> [f32; 2] {
        [self.h * self.m[0] / self.rm, self.h * self.m[1] / self.rm]
    }
}

/// `theta, phat, out (R, 2P)`, `amp, freq (R, P)`: `out = update(theta, phat, amp, freq)` per channel.
pub fn phase_update_forward(theta: &[f32], phat: &[f32], amp: &[f32], freq: &[f32], dt: f32, out: &mut [f32]) {
    let ch = amp.len();
    assert!(
        theta.len() == 2 * ch && phat.len() == 2 * ch && freq.len() == ch && out.len() == 2 * ch,
        "phase update: shapes"
    );
    for j in 0..ch {
        let pr = Pair::new([theta[2 * j], theta[2 * j + 1]], [phat[2 * j], phat[2 * j + 1]], amp[j], freq[j], dt);
        out[2 * j..2 * j + 2].copy_from_slice(&pr.out());
    }
}

/// Accumulates `dtheta, dphat (R, 2P)`, `damp, dfreq (R, P)` from `dout (R, 2P)` (recomputes the forward).
#[allow(clippy::too_many_arguments)]
pub fn phase_update_backward(
    theta: &[f32], phat: &[f32], amp: &[f32], freq: &[f32], dt: f32, dout: &[f32], dtheta: &mut [f32],
    dphat: &mut [f32], damp: &mut [f32], dfreq: &mut [f32],
) {
    let ch = amp.len();
    assert!(
        dout.len() == 2 * ch
            && dtheta.len() == 2 * ch
            && dphat.len() == 2 * ch
            && damp.len() == ch
            && dfreq.len() == ch,
        "phase update backward: shapes"
    );
    let two_pi_dt = 2.0 * std::f32::consts::PI * dt;
    for j in 0..ch {
        let pr = Pair::new([theta[2 * j], theta[2 * j + 1]], [phat[2 * j], phat[2 * j + 1]], amp[j], freq[j], dt);
        let ([nx, ny], (s, c), [rx, ry], [qx, qy], [px, py], [mx, my]) = (pr.n, pr.sc, pr.r, pr.q, pr.p, pr.m);
        let w = [mx / pr.rm, my / pr.rm];
        let (gx, gy) = (dout[2 * j], dout[2 * j + 1]);
        let dh = gx * w[0] + gy * w[1];
        let mut dm = [0.0f32; 2];
        norm_adjoint(mx, my, pr.rm, pr.h * gx, pr.h * gy, &mut dm);
        let (du_x, du_y) = (0.5 * dm[0], 0.5 * dm[1]);
        let da = 0.5 * dh;
        let mut dp = [da * px / pr.a2, da * py / pr.a2];
        norm_adjoint(px, py, pr.a2, du_x, du_y, &mut dp);
        dphat[2 * j] += dp[0];
        dphat[2 * j + 1] += dp[1];
        let mut dq = [da * qx / pr.a1, da * qy / pr.a1];
        norm_adjoint(qx, qy, pr.a1, du_x, du_y, &mut dq);
        damp[j] += dq[0] * rx + dq[1] * ry;
        let (drx, dry) = (amp[j] * dq[0], amp[j] * dq[1]);
        let dnx = drx * c - dry * s;
        let dny = drx * s + dry * c;
        let dphi = -s * (drx * nx + dry * ny) + c * (drx * ny - dry * nx);
        dfreq[j] += two_pi_dt * dphi;
        let mut dth = [0.0f32; 2];
        norm_adjoint(pr.t[0], pr.t[1], pr.r0, dnx, dny, &mut dth);
        dtheta[2 * j] += dth[0];
        dtheta[2 * j + 1] += dth[1];
    }
}

/// A frequency edit (paper §4.4) of one channel: the update rotates `θ` by the edited `F̂` but then blends
/// half-way with the network's `p̂`, which was predicted for the unedited speed; alone that would advance the
/// phase by only about `(1 + scale) / 2` of the unedited rate (measured on the shipped model: 1.87 / 1.99 /
/// 2.03 leg cycles at ×0.5 / ×1 / ×2). So `p̂` is advanced by the extra angle as well,
/// `ψ = 2π dt (F̂_edited - F̂_raw)`, and both halves of the blend move at the edited rate. `p = (sin a, cos a)`
/// goes to `(sin(a + ψ), cos(a + ψ))`, amplitude kept. ψ = 0 (no edit, and every training step) is the
/// identity, so the training backward needs no term for it.
#[inline]
pub fn advance_predicted_phase(p: &mut [f32], freq_raw: f32, freq_edited: f32, dt: f32) {
    if freq_edited == freq_raw {
        return;
    }
    let (s, c) = (2.0 * std::f32::consts::PI * dt * (freq_edited - freq_raw)).sin_cos();
    let (x, y) = (p[0], p[1]);
    p[0] = x * c + y * s;
    p[1] = y * c - x * s;
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A unit phase at S = 0 is (sin 0, cos 0) = (0, 1). With F̂ dt = 1/4 the rotation reaches S = 1/4,
    /// (1, 0); with Â = 2 and p̂ = Θ̃ (the same point) the blend is that point: (2, 0).
    #[test]
    fn quarter_turn_by_hand() {
        let mut out = [0.0f32; 2];
        phase_update_forward(&[0.0, 3.0], &[2.0, 0.0], &[2.0], &[7.5], 1.0 / 30.0, &mut out);
        assert!((out[0] - 2.0).abs() < 1e-5 && out[1].abs() < 1e-5, "{out:?}");
        // p̂ at S = 0 with amplitude 1 (angle a quarter turn away from Θ̃): the blend lies half-way, S = 1/8,
        // amplitude (2 + 1)/2 = 1.5, so (1.5 sin(π/4), 1.5 cos(π/4)).
        phase_update_forward(&[0.0, 3.0], &[0.0, 1.0], &[2.0], &[7.5], 1.0 / 30.0, &mut out);
        let want = 1.5 * std::f32::consts::FRAC_1_SQRT_2;
        assert!((out[0] - want).abs() < 1e-5 && (out[1] - want).abs() < 1e-5, "{out:?}");
    }

    /// Advancing p̂ by the extra angle of a frequency edit moves its label phase by `(F_e - F) dt`.
    #[test]
    fn frequency_edit_advances_the_predicted_phase() {
        use crate::data::phase_labels::phase_vector;
        let (dt, a, s) = (1.0 / 30.0, 0.05f32, 0.2f32);
        let (mut p, mut want) = ([0.0f32; 2], [0.0f32; 2]);
        phase_vector(&[a], &[s], &mut p);
        advance_predicted_phase(&mut p, 1.5, 3.0, dt);
        phase_vector(&[a], &[s + 1.5 * dt], &mut want);
        assert!((p[0] - want[0]).abs() < 1e-6 && (p[1] - want[1]).abs() < 1e-6, "{p:?} vs {want:?}");
        let before = p;
        advance_predicted_phase(&mut p, 2.0, 2.0, dt);
        assert_eq!(p, before, "no edit, no change");
    }

    /// The update agrees with the labels' convention: rotating `phase_vector(A, S)` by a frequency F over dt
    /// (with p̂ the label one frame on, Â its amplitude) gives `phase_vector(A, S + F dt)`, for S on both
    /// sides of the wrap. A sign or order mismatch between the two (the sampler running its phases backwards
    /// through the gate) fails here.
    #[test]
    fn rotation_advances_label_phase() {
        use crate::data::phase_labels::phase_vector;
        let (dt, freq) = (1.0 / 30.0, 1.7f32);
        for &(a, s) in &[(0.05f32, 0.1f32), (0.02, 0.48), (0.08, -0.3)] {
            let (mut now, mut next, mut out) = ([0.0f32; 2], [0.0f32; 2], [0.0f32; 2]);
            phase_vector(&[a], &[s], &mut now);
            phase_vector(&[a], &[s + freq * dt], &mut next);
            let amp = (next[0] * next[0] + next[1] * next[1]).sqrt();
            phase_update_forward(&now, &next, &[amp], &[freq], dt, &mut out);
            assert!((out[0] - next[0]).abs() < 1e-5 && (out[1] - next[1]).abs() < 1e-5, "{out:?} vs {next:?}");
        }
    }
}
