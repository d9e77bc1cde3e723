//! Corrections: what runs on the network's frames before they are returned, gathered in one value.
//!
//! The network (the sampler, decoded to world poses) gives frames that may drift from the straight line to
//! the target, slide a planted foot and miss the keyframe by a few cm. Each correction below fixes one of
//! these and costs something else; all are optional, and [`Corrections::default`] is the one place that says
//! which a [`Request`](super::Request) gets unless told otherwise.
//!
//! | name (the list form) | field | what it does | online |
//! |---|---|---|---|
//! | `no-ik` | `limb_ik: false` | FK of the predicted rotations alone, the limbs not turned toward the predicted positions | yes |
//! | `pelvis` | `pelvis_from_spine` | the pelvis' rotation rebuilt from the spine's ([`LimbIk`](super::bridge::LimbIk), "The pelvis") | yes |
//! | `steer` | `steering` | the root steered toward the target ([`steering`](super::steering), default setting) | yes |
//! | `track` | `tracking` | the root held near interpolation's straight line to the target ([`Tracking`], default setting) | yes |
//! | `land` | `land` | the frames warped so that the last is the keyframe exactly ([`landing`](super::landing)) | no: `run()` |
//! | `foot-lock` | `foot_lock` | planted feet pinned by two-bone leg IK ([`footlock`](super::footlock)); after the warp when both | yes |
//!
//! The list form joins names with `+` (`track+land`), `none` for the empty list; the CLI (`phasewise infill
//! --corrections`, `phasewise eval --corrections`) and the C ABI (`pw_inbetweener_set_corrections`) read it
//! with [`Corrections::parse`], and [`Corrections::names`] writes it back in the order above (the order the
//! corrections run in).
//!
//! **The network alone** ([`Corrections::none`], the paper's method, the empty list): the predicted
//! rotations with the limbs turned toward the predicted joint positions (limb IK, RSMT's evaluation
//! post-process). The network predicts both, and the limb IK is how the two are read together, so it is on
//! in the empty list; `no-ik` turns it off.
//!
//! **Landing is not online.** The warp needs the network's miss at the last frame, so it cannot run frame by
//! frame: with `land` set, [`Transition::run`](super::Transition::run) (and `BatchTransition::run`)
//! generates every remaining frame and then warps them; [`Transition::step`](super::Transition::step)
//! returns the network's frames unwarped (the frames a caller takes with `step` are not changed by a later
//! `run`, whose warp spreads over the frames it returns).

use super::steering::{Steering, Tracking};
use super::ApiError;

/// The post-processes of a transition (module docs). Build with [`Corrections::default`],
/// [`Corrections::none`] or [`Corrections::parse`] and set fields as needed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corrections {
    /// Turn the limbs toward the model's predicted joint positions ([`LimbIk`](super::bridge::LimbIk));
    /// false gives FK of the predicted rotations alone. On in [`Corrections::none`].
    pub limb_ik: bool,
    /// Rebuild the pelvis' rotation from the spine's ([`LimbIk`](super::bridge::LimbIk), "The pelvis"): the
    /// network's hip rotation is about 30 degrees off at the first frame on the shipped model; the rebuild
    /// also damps a leg frequency edit's effect on the knees.
    pub pelvis_from_spine: bool,
    /// Steer the root toward the target online ([`steering`](super::steering)); None: the network's path.
    pub steering: Option<Steering>,
    /// Keep the root near interpolation's straight line to the target, the body the network's ([`Tracking`]);
    /// with steering too, steering corrects first.
    pub tracking: Option<Tracking>,
    /// Warp the frames so that the last is the target keyframe exactly ([`landing`](super::landing)); not
    /// online: it applies in `run()` (module docs).
    pub land: bool,
    /// Pin feet where they touch the ground ([`FootLock`](super::footlock::FootLock)); the last frame stays
    /// on the target. With `land`, the lock runs on the warped frames.
    pub foot_lock: bool,
}

/// The names of the list form, in the order [`Corrections::names`] writes them.
pub const CORRECTION_NAMES: [&str; 6] = ["no-ik", "pelvis", "steer", "track", "land", "foot-lock"];

impl Default for Corrections {
    /// The corrections a [`Request`](super::Request) gets unless told otherwise, and what the CLI's and the
    /// C ABI's defaults are: this is the one place to change them. `track+land`: the root held near
    /// interpolation's line to the target and the last frame warped onto the keyframe exactly, with limb IK.
    /// Of the lists docs/EVALUATION.md measures on the held-out style (online context phases), it scores
    /// best overall: the tracking's length ramp ([`Tracking::ramp_frames`]) leaves transitions of up to 40
    /// frames to `land` alone, which is best there, and tracks the long ones, where the network's own root
    /// drifts. The network alone is [`Corrections::none`].
    fn default() -> Self {
        Corrections { tracking: Some(Tracking::default()), land: true, ..Corrections::none() }
    }
}

impl Corrections {
    /// The network alone, the paper's method: limb IK on (module docs), nothing else.
    pub fn none() -> Self {
        Corrections {
            limb_ik: true,
            pelvis_from_spine: false,
            steering: None,
            tracking: None,
            land: false,
            foot_lock: false,
        }
    }

    /// The list form: `none`, or names of [`CORRECTION_NAMES`] joined by `+` (`track+land`), each at most
    /// once, in any order; steering and tracking get their default settings. Anything else is an
    /// [`ApiError::BadCorrections`] that lists the valid names.
    pub fn parse(list: &str) -> Result<Self, ApiError> {
        let bad = |what: String| ApiError::BadCorrections { list: list.to_string(), what };
        let list_t = list.trim();
        let mut c = Corrections::none();
        if list_t == "none" {
            return Ok(c);
        }
        if list_t.is_empty() {
            return Err(bad("it is empty; write `none` for the network alone".into()));
        }
        let mut seen = [false; CORRECTION_NAMES.len()];
        for name in list_t.split('+').map(str::trim) {
            let Some(k) = CORRECTION_NAMES.iter().position(|n| *n == name) else {
                return Err(bad(if name == "none" {
                    "`none` stands alone (the network alone); drop it or the other names".into()
                } else {
                    format!("`{name}` is not a correction")
                }));
            };
            if seen[k] {
                return Err(bad(format!("`{name}` is listed twice")));
            }
            seen[k] = true;
            match name {
                "no-ik" => c.limb_ik = false,
                "pelvis" => c.pelvis_from_spine = true,
                "steer" => c.steering = Some(Steering::default()),
                "track" => c.tracking = Some(Tracking::default()),
                "land" => c.land = true,
                "foot-lock" => c.foot_lock = true,
                _ => unreachable!("every name of CORRECTION_NAMES is handled"),
            }
        }
        Ok(c)
    }

    /// The list form's names of what is set, in [`CORRECTION_NAMES`] order (the order they run in); empty
    /// for the network alone. Steering and tracking are named whatever their settings.
    pub fn names(&self) -> Vec<&'static str> {
        let on = [
            !self.limb_ik,
            self.pelvis_from_spine,
            self.steering.is_some(),
            self.tracking.is_some(),
            self.land,
            self.foot_lock,
        ];
        CORRECTION_NAMES.iter().zip(on).filter(|(_, on)| *on).map(|(n, _)| *n).collect()
    }

    /// The list form: `none`, or the names joined by `+` (`track+land`). `parse(label())` gives the same
    /// corrections when steering and tracking are at their default settings.
    pub fn label(&self) -> String {
        let names = self.names();
        if names.is_empty() {
            "none".into()
        } else {
            names.join("+")
        }
    }

    /// Whether the settings are usable (steering's and tracking's numbers in range); the API refuses others.
    pub(crate) fn check(&self) -> Result<(), ApiError> {
        if let Some(st) = self.steering.filter(|st| !st.is_valid()) {
            return Err(ApiError::BadSteering { gain: st.gain, max_cm_per_frame: st.max_cm_per_frame });
        }
        if let Some(t) = self.tracking.filter(|t| !t.is_valid()) {
            return Err(ApiError::BadTracking {
                gain: t.gain,
                max_cm_per_frame: t.max_cm_per_frame,
                ramp_from: t.ramp_frames.0,
                ramp_full: t.ramp_frames.1,
            });
        }
        Ok(())
    }
}

impl std::fmt::Display for Corrections {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label())
    }
}

impl std::str::FromStr for Corrections {
    type Err = ApiError;

    fn from_str(s: &str) -> Result<Self, ApiError> {
        Corrections::parse(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_list_form_round_trips_in_the_order_the_corrections_run() {
        assert_eq!(Corrections::parse("none").unwrap(), Corrections::none());
        assert_eq!(Corrections::none().label(), "none");
        assert!(Corrections::none().names().is_empty());
        let c = Corrections::parse("land+track").unwrap();
        assert!(c.land && c.tracking == Some(Tracking::default()) && c.limb_ik && c.steering.is_none());
        assert_eq!(c.label(), "track+land");
        let all = Corrections::parse(&CORRECTION_NAMES.join("+")).unwrap();
        assert_eq!(all.names(), CORRECTION_NAMES.to_vec());
        assert!(!all.limb_ik && all.pelvis_from_spine && all.foot_lock);
        for c in [c, all] {
            assert_eq!(Corrections::parse(&c.label()).unwrap(), c);
        }
        assert_eq!(" track + land ".parse::<Corrections>().unwrap().label(), "track+land");
    }

    #[test]
    fn a_wrong_list_is_refused_naming_the_valid_names() {
        for (list, want) in [
            ("lnad", "`lnad` is not a correction"),
            ("track+track", "listed twice"),
            ("none+land", "stands alone"),
            ("", "empty"),
            ("track+", "`` is not a correction"),
        ] {
            let e = Corrections::parse(list).unwrap_err().to_string();
            assert!(e.contains(want), "{list:?}: {e}");
            // The message's list (written out in `ApiError::BadCorrections`) is the parser's.
            assert!(e.contains(&format!("none, {}", CORRECTION_NAMES.join(", "))), "{list:?}: {e}");
        }
    }

    #[test]
    fn the_default_is_track_and_land() {
        // The shipped default is chosen from measurements (docs/EVALUATION.md); this pins what it is so that
        // a change of it is a deliberate edit of `Default for Corrections` and of this line.
        assert_eq!(Corrections::default(), Corrections::parse("track+land").unwrap());
    }
}
