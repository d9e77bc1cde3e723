//! What a body-part edit changes over a transition, in the style of the paper's Fig. 4-5 (g-i): one curve per
//! scale factor of a quantity a viewer can see, over the frames of the transition.
//!
//! - **leg lift**: the height of the knee above the floor (the paper's HighKnees "knee height"),
//! - **hand distance**: the distance between the two hands (Swimming's "wrist distance"),
//! - **hand height**: the height of the hand above the floor (Flapping's "hand height"),
//! - **foot height**: the height of the ankle, whose cycles count the steps.
//!
//! All in centimetres, from world positions (`motion::kinematics::forward_all`). The joints are found from the
//! skeleton profile ([`Landmarks::from_profile`]): the knee is the parent of each side's first contact joint
//! (the ankle), the hand is the end of each arm chain of the five-part scheme. Measuring lives here, next to the
//! drawing, so the behaviour tests (`tests/edit_behaviour.rs`) and the pictures read the same numbers.

use crate::motion::profile::Profile;
use crate::motion::skeleton::Skeleton;

use super::chart::{Chart, Figure, LegendPos, LineStyle, Series};

/// The joints and axis the measures read, as indices into a skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Landmarks {
    /// Knee joints (left, right).
    pub knees: [usize; 2],
    /// Ankle joints (left, right): the first contact joint of each side.
    pub ankles: [usize; 2],
    /// Hand joints (left, right): the end of each arm chain.
    pub hands: [usize; 2],
    /// The world up axis (0 = X, 1 = Y, 2 = Z).
    pub up: usize,
    /// File units per centimetre (measures are divided by it).
    pub units_per_cm: f64,
}

impl Landmarks {
    /// Finds the landmarks of `skeleton` from `profile`: the ankles are `feet[0]` (left) and `feet[2]` (right),
    /// as every built-in profile lists them (ankle, toe, ankle, toe); the knees their parents; the hands the
    /// joints of the five-part scheme's `left_arm` and `right_arm` with no child in their part. Fails, saying
    /// which, when the profile does not have that shape or the skeleton lacks a joint.
    pub fn from_profile(profile: &Profile, skeleton: &Skeleton) -> Result<Landmarks, String> {
        let ix = |name: &str| {
            skeleton.index(name).ok_or_else(|| format!("the skeleton has no joint {name} (profile {})", profile.name))
        };
        if profile.feet.len() != 4 {
            return Err(format!(
                "profile {} lists {} feet joints; the edit measures need 4 (left ankle, left toe, right ankle, right toe)",
                profile.name,
                profile.feet.len()
            ));
        }
        let ankles = [ix(&profile.feet[0])?, ix(&profile.feet[2])?];
        let parent = |j: usize| {
            skeleton.joints[j].parent.ok_or_else(|| format!("{} has no parent joint", skeleton.joints[j].name))
        };
        let knees = [parent(ankles[0])?, parent(ankles[1])?];
        let hand = |part: &str| -> Result<usize, String> {
            let p = profile.parts.five.iter().find(|p| p.name == part).ok_or_else(|| {
                format!(
                    "profile {} has no five-part `{part}`; the hand measures need left_arm and right_arm",
                    profile.name
                )
            })?;
            let js = p.joints.iter().map(|n| ix(n)).collect::<Result<Vec<_>, _>>()?;
            let ends: Vec<usize> =
                js.iter().copied().filter(|&j| !js.iter().any(|&c| skeleton.joints[c].parent == Some(j))).collect();
            match ends[..] {
                [end] => Ok(end),
                _ => Err(format!(
                    "part {part} of profile {} is not one chain (it ends in {} joints)",
                    profile.name,
                    ends.len()
                )),
            }
        };
        Ok(Landmarks {
            knees,
            ankles,
            hands: [hand("left_arm")?, hand("right_arm")?],
            up: profile.up.index(),
            units_per_cm: profile.units_per_cm,
        })
    }
}

/// The visible quantities of one motion, in cm, one value per frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Measures {
    /// Knee height above the floor, left and right.
    pub knee_height: [Vec<f64>; 2],
    /// Ankle height above the floor, left and right.
    pub ankle_height: [Vec<f64>; 2],
    /// Hand height above the floor, left and right.
    pub hand_height: [Vec<f64>; 2],
    /// Distance between the two hands.
    pub hand_distance: Vec<f64>,
}

impl Measures {
    /// Measures `frames * joints` world positions (frame-major, as `plot::skeleton::points` of
    /// `forward_all`); a trailing partial frame is ignored.
    pub fn of(positions: &[[f64; 3]], joints: usize, lm: &Landmarks) -> Measures {
        let frames = if joints == 0 { 0 } else { positions.len() / joints };
        let s = 1.0 / lm.units_per_cm;
        let at = |t: usize, j: usize| positions[t * joints + j];
        let height = |j: usize| (0..frames).map(|t| at(t, j)[lm.up] * s).collect::<Vec<f64>>();
        let hand_distance = (0..frames)
            .map(|t| {
                let (a, b) = (at(t, lm.hands[0]), at(t, lm.hands[1]));
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt() * s
            })
            .collect();
        Measures {
            knee_height: [height(lm.knees[0]), height(lm.knees[1])],
            ankle_height: [height(lm.ankles[0]), height(lm.ankles[1])],
            hand_height: [height(lm.hands[0]), height(lm.hands[1])],
            hand_distance,
        }
    }

    /// Frames measured.
    pub fn frames(&self) -> usize {
        self.hand_distance.len()
    }

    /// The curve of `q` (the left side for the two-sided quantities).
    pub fn curve(&self, q: Quantity) -> &[f64] {
        match q {
            Quantity::LegLift => &self.knee_height[0],
            Quantity::HandDistance => &self.hand_distance,
            Quantity::HandHeight => &self.hand_height[0],
            Quantity::FootHeight => &self.ankle_height[0],
        }
    }
}

/// A quantity plotted over the transition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Left knee height (cm).
    LegLift,
    /// Distance between the hands (cm).
    HandDistance,
    /// Left hand height (cm).
    HandHeight,
    /// Left ankle height (cm).
    FootHeight,
}

impl Quantity {
    /// The chart title.
    pub fn title(self) -> &'static str {
        match self {
            Quantity::LegLift => "leg lift (left knee height)",
            Quantity::HandDistance => "hand distance",
            Quantity::HandHeight => "hand height (left hand)",
            Quantity::FootHeight => "foot height (left ankle)",
        }
    }

    /// The axis label.
    pub fn short(self) -> &'static str {
        match self {
            Quantity::LegLift => "knee height",
            Quantity::HandDistance => "hand distance",
            Quantity::HandHeight => "hand height",
            Quantity::FootHeight => "ankle height",
        }
    }
}

/// `max - min` of `v[range]` (0 for an empty range).
pub fn range_of(v: &[f64], range: std::ops::Range<usize>) -> f64 {
    let s = &v[range.start.min(v.len())..range.end.min(v.len())];
    let (lo, hi) = s.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
    if s.is_empty() {
        0.0
    } else {
        hi - lo
    }
}

/// How many times `v` crosses its own mean, with hysteresis: a crossing counts only once the signal has gone
/// `band` beyond the mean on the other side, so noise around the mean is not counted. Two crossings are one
/// cycle of a periodic signal.
pub fn mean_crossings(v: &[f64], band: f64) -> usize {
    if v.is_empty() {
        return 0;
    }
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let mut side = 0i8; // unknown until the signal first leaves the band
    let mut n = 0;
    for &x in v {
        let s = if x > mean + band {
            1
        } else if x < mean - band {
            -1
        } else {
            0
        };
        if s != 0 {
            if side != 0 && s != side {
                n += 1;
            }
            side = s;
        }
    }
    n
}

/// One curve of an edit chart: a label (e.g. "legs amp x2.5") and the motion's measures.
#[derive(Clone, Copy, Debug)]
pub struct Curve<'a> {
    /// The legend entry.
    pub label: &'a str,
    /// The measured motion (context frames, then the transition).
    pub measures: &'a Measures,
}

/// A chart of `q` over the frames of each curve's motion, with the first generated frame (`context`) and the
/// target frame (`target`) marked. A curve labelled "unedited" or ending in "x1" is drawn dashed black as the
/// reference, as the paper draws the unmodified motion; the others take palette colours in order.
pub fn edit_chart(title: &str, q: Quantity, curves: &[Curve], context: usize, target: usize) -> Chart {
    let mut c = Chart::new(title)
        .x_label("frame (dashed: 1st generated, target)")
        .y_label(format!("{} (cm)", q.short()))
        .legend(LegendPos::Auto)
        .vline(context as f64, "")
        .vline(target as f64, "");
    let mut colour = 0;
    for cv in curves {
        let mut s = Series::line_y(cv.label, cv.measures.curve(q));
        if cv.label.ends_with("x1") || cv.label == "unedited" {
            s = s.color(super::Color::BLACK).style(LineStyle::Dashed);
        } else {
            s = s.color(super::palette(colour));
            colour += 1;
        }
        c.push(s);
    }
    c
}

/// A row of edit charts under one title (the paper's (g), (h), (i) panels side by side).
pub fn edit_figure(title: &str, charts: Vec<Chart>) -> Figure {
    let n = charts.len().max(1);
    let mut f = Figure::new(1, n).title(title).size(560 * n as u32, 480);
    for c in charts {
        f.push(c);
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::profile;
    use crate::motion::skeleton::Skeleton;

    fn bandai_skeleton() -> Skeleton {
        let clip = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/clips/dataset-2_walk_normal_013.bvh");
        crate::motion::bvh::load(&clip).expect("the shipped sample clip loads").skeleton
    }

    #[test]
    fn landmarks_of_bandai_are_the_knees_ankles_and_hands() {
        let skel = bandai_skeleton();
        let lm = Landmarks::from_profile(&profile::builtin("bandai").unwrap(), &skel).unwrap();
        let name = |j: usize| skel.joints[j].name.as_str();
        assert_eq!(lm.knees.map(name), ["LowerLeg_L", "LowerLeg_R"]);
        assert_eq!(lm.ankles.map(name), ["Foot_L", "Foot_R"]);
        assert_eq!(lm.hands.map(name), ["Hand_L", "Hand_R"]);
        assert_eq!(lm.up, 1);
    }

    #[test]
    fn measures_read_heights_and_the_hand_distance_in_cm() {
        // Two joints used as everything; positions in metres (units_per_cm 0.01).
        let lm = Landmarks { knees: [0, 1], ankles: [0, 1], hands: [0, 1], up: 1, units_per_cm: 0.01 };
        let pos = [[0.0, 0.5, 0.0], [0.3, 0.1, 0.4], [0.0, 0.7, 0.0], [0.0, 0.7, 0.0]];
        let m = Measures::of(&pos, 2, &lm);
        assert_eq!(m.frames(), 2);
        assert_eq!(m.knee_height[0], vec![50.0, 70.0]);
        assert!((m.knee_height[1][0] - 10.0).abs() < 1e-9);
        assert!((m.hand_distance[0] - (0.09f64 + 0.16 + 0.16).sqrt() * 100.0).abs() < 1e-9);
        assert_eq!(m.hand_distance[1], 0.0);
    }

    #[test]
    fn mean_crossings_count_cycles_and_ignore_noise_in_the_band() {
        let sine = |cycles: f64| {
            (0..200).map(|t| (2.0 * std::f64::consts::PI * cycles * t as f64 / 200.0).sin()).collect::<Vec<_>>()
        };
        assert_eq!(mean_crossings(&sine(3.0), 0.1), 5); // 3 cycles from 0: the last half ends at the mean
        assert_eq!(mean_crossings(&sine(6.0), 0.1), 11);
        let noisy: Vec<f64> = (0..200).map(|t| if t % 2 == 0 { 0.01 } else { -0.01 }).collect();
        assert_eq!(mean_crossings(&noisy, 0.1), 0);
        assert_eq!(range_of(&[3.0, -1.0, 2.0], 1..3), 3.0);
        assert_eq!(range_of(&[3.0], 5..9), 0.0);
    }

    #[test]
    fn an_edit_figure_draws_every_curve() {
        let lm = Landmarks { knees: [0, 0], ankles: [0, 0], hands: [0, 0], up: 1, units_per_cm: 1.0 };
        let walk = |a: f64| -> Measures {
            let pos: Vec<[f64; 3]> = (0..40).map(|t| [0.0, 50.0 + a * (t as f64 * 0.4).sin(), 0.0]).collect();
            Measures::of(&pos, 1, &lm)
        };
        let (lo, mid, hi) = (walk(5.0), walk(10.0), walk(25.0));
        let curves = [
            Curve { label: "legs amp x0.5", measures: &lo },
            Curve { label: "legs amp x1", measures: &mid },
            Curve { label: "legs amp x2.5", measures: &hi },
        ];
        let c = edit_chart("amplitude", Quantity::LegLift, &curves, 10, 39);
        assert_eq!(c.series.len(), 3);
        assert_eq!(c.series[1].line, LineStyle::Dashed);
        assert_eq!(c.series[0].color, Some(super::super::palette(0)));
        assert_eq!(c.series[2].color, Some(super::super::palette(1)));
        let png = edit_figure("edits", vec![c.clone(), c]).render();
        assert_eq!((png.width(), png.height()), (1120, 480));
        // Some pixels carry the first curve's colour (the figure is not blank).
        let first = super::super::palette(0);
        let hits = (0..png.width())
            .flat_map(|x| (0..png.height()).map(move |y| (x, y)))
            .filter(|&(x, y)| png.pixel(x, y) == Some(first))
            .count();
        assert!(hits > 50, "{hits} pixels of the first curve");
    }
}
