//! Evaluation: the paper's metrics, its test protocol, the classical baselines and the report.
//!
//! ```text
//! cache or BVH folder --protocol--> test sets (windows: 10 context + L + target, a style clip each)
//!   --method::Inbetweener (a MethodSpec: zero_velocity, interpolation, phasewise N-part + corrections)-->
//!   L poses per window --run::score (FK, faced at frame 9; metrics)--> rows (method, parts, corrections,
//!   set, length) --report--> markdown, JSON
//! ```
//!
//! docs/EVALUATION.md records every choice (which frames are scored, the floor heights of the skating metric,
//! where L2P's sigma comes from, how the part-modified style clips are made).

pub mod method;
pub mod metrics;
pub mod pose;
pub mod protocol;
pub mod report;
pub mod run;

pub use method::{Inbetweener, Interpolation, Kind, MethodSpec, Query, StyleClip, ZeroVelocity};
pub use metrics::{MetricSums, Metrics};
pub use pose::{Body, Pose};
pub use protocol::{L2pNorm, Sample, TestSet};
pub use run::Row;
