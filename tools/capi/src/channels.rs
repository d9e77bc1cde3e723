//! Poses as C sees them: one row of a BVH motion section, the skeleton's channels in file order (rotations in
//! degrees, positions in the file's unit), and the conversion to and from the library's local rotations and
//! translations.
//!
//! Both directions are the BVH code's own (`motion::bvh`), not a copy of it. Reading a row is
//! [`row_to_pose`], what the BVH loader does with a motion line: a joint's local rotation is the product of its
//! rotation channels in the order listed, its local translation is its OFFSET with the position channels'
//! components replaced. Writing a row is [`RowWriter`], what the BVH writer (`motion::bvh::to_string`) writes
//! with: each joint's rotation is decomposed in its own channel order, and each angle is moved by whole turns
//! (and, for three-channel joints, to the equivalent second solution) to stay nearest the previous row, so an
//! engine interpolating the numbers never spins a joint. The "previous row" of the first generated frame is the
//! caller's own last context row ([`RowWriter::seed`]), so generated curves continue the caller's numbers.

pub use phasewise::motion::bvh::{row_to_pose, RowWriter};
use phasewise::motion::{Clip, Skeleton};

/// A clip of `values.len() / channels` frames on `skel`, from rows of channel values.
pub fn rows_to_clip(skel: &Skeleton, values: &[f64], frame_time: f64, name: &str) -> Clip {
    let nc = skel.channel_count();
    assert!(nc > 0 && values.len() % nc == 0, "rows_to_clip: whole rows of {nc} values");
    let frames = values.len() / nc;
    let mut rotations = Vec::with_capacity(frames * skel.len());
    let mut translations = Vec::with_capacity(frames * skel.len());
    for row in values.chunks_exact(nc) {
        row_to_pose(skel, row, &mut rotations, &mut translations);
    }
    Clip { skeleton: skel.clone(), frame_time, rotations, translations, name: name.to_string() }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phasewise::motion::bvh;
    use phasewise::motion::rotation::angle_between;

    fn walk() -> (Clip, Vec<f64>) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/clips/dataset-1_walk_normal_001.bvh");
        let clip = bvh::load(std::path::Path::new(path)).expect("the shipped walk clip loads");
        // The motion rows as the file writes them: the numbers after `Frame Time:`.
        let text = std::fs::read_to_string(path).unwrap();
        let motion = text.split("Frame Time:").nth(1).unwrap();
        let values: Vec<f64> = motion.split_whitespace().skip(1).map(|t| t.parse().unwrap()).collect();
        (clip, values)
    }

    #[test]
    fn rows_read_as_the_bvh_loader_reads_motion_lines() {
        let (clip, values) = walk();
        let ours = rows_to_clip(&clip.skeleton, &values, clip.frame_time, &clip.name);
        // The same operations in the same order on the same f64 numbers: bit-identical.
        assert_eq!(ours, clip);
    }

    #[test]
    fn written_rows_read_back_to_the_same_pose_and_continue_the_callers_numbers() {
        let (clip, values) = walk();
        let skel = &clip.skeleton;
        let nc = skel.channel_count();
        let nj = skel.len();
        let mut w = RowWriter::new(skel);
        w.seed(skel, &values[..nc]);
        let mut out = vec![0.0; nc];
        let mut prev = values[..nc].to_vec();
        let wrapped = values
            .chunks_exact(nc)
            .zip(values.chunks_exact(nc).skip(1))
            .any(|(a, b)| a.iter().zip(b).any(|(x, y)| (x - y).abs() > 180.0));
        let (mut rot, mut tr) = (Vec::new(), Vec::new());
        for f in 1..clip.frames() {
            w.write(skel, &clip.rotations[f * nj..(f + 1) * nj], &clip.translations[f * nj..(f + 1) * nj], &mut out);
            rot.clear();
            tr.clear();
            row_to_pose(skel, &out, &mut rot, &mut tr);
            for j in 0..nj {
                // f64 Euler round trip: ~1e-13 rad; 1e-9 leaves room and still catches any wrong axis or order.
                let a = angle_between(&rot[j], &clip.rotation(f, j));
                assert!(a < 1e-9, "frame {f} joint {j}: {a} rad off");
                assert!((tr[j] - clip.translation(f, j)).norm() < 1e-9);
            }
            // The same Euler solution as the file (equal up to whole turns), but continuous: the file itself
            // wraps from +180 to -180 where a curve crosses it; the written numbers never jump by half a turn.
            let file_row = &values[f * nc..(f + 1) * nc];
            for (k, (a, b)) in out.iter().zip(file_row).enumerate() {
                let d = a - b;
                assert!(
                    (d - 360.0 * (d / 360.0).round()).abs() < 1e-4,
                    "frame {f} channel {k}: wrote {a}, the file has {b}"
                );
                assert!((a - prev[k]).abs() < 180.0, "frame {f} channel {k}: jumped from {} to {a}", prev[k]);
            }
            prev.copy_from_slice(&out);
        }
        // The shipped walk does cross +-180 in some channel, so the continuity above was exercised.
        assert!(wrapped, "the walk clip has a channel that wraps at +-180");
    }

    #[test]
    fn a_seed_beyond_one_turn_is_followed() {
        let (clip, values) = walk();
        let skel = &clip.skeleton;
        let nc = skel.channel_count();
        // The caller's curve of the root's first rotation channel is at +720 degrees: the written row stays
        // there instead of jumping back into [-180, 180].
        let root_rot = skel.joints[0].channels.iter().position(|c| c.is_rotation()).unwrap();
        let mut seed = values[..nc].to_vec();
        seed[root_rot] += 720.0;
        let mut w = RowWriter::new(skel);
        w.seed(skel, &seed);
        let mut out = vec![0.0; nc];
        let nj = skel.len();
        w.write(skel, &clip.rotations[nj..2 * nj], &clip.translations[nj..2 * nj], &mut out);
        assert!(
            (out[root_rot] - (values[nc + root_rot] + 720.0)).abs() < 1e-4,
            "{} vs {}",
            out[root_rot],
            values[nc + root_rot]
        );
    }
}
