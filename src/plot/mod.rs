//! PNG pictures: charts, text and stick figures, drawn by hand on an RGB raster and encoded with `png`.
//!
//! - [`Canvas`]: the raster, with anti-aliased lines, polylines, dashes, circles, rectangles, clipping, an
//!   embedded 5 x 8 bitmap font (integer scales, left/centre/right alignment, vertical text) and atomic PNG
//!   writing that fails with a [`PlotError`] naming the file.
//! - [`Chart`] / [`Figure`]: line and scatter charts with 1-2-5 ticks, optional fixed ranges, log y, grid,
//!   legend (by default in the corner covering the least data; [`LegendPos::Outside`] never covers any),
//!   reference lines ([`Chart::vline`], e.g. where the transition starts), equal aspect (for phase manifolds),
//!   in a grid of subplots. Series colours come from the colour-blind-safe [`PALETTE`] in order.
//! - [`skeleton`]: stick figures from global joint positions, and contact sheets of poses over time (rows
//!   such as "unedited" / "legs amp x2.5" at one shared scale, context and target frames highlighted).
//!
//! - [`viewer`]: motion in 3D: a self-contained HTML page that plays clips on a ground grid with an orbiting
//!   camera, and an animated GIF of the same scene in a three-quarter view.
//!
//! The raster is opaque RGB; translucency exists only while drawing ([`Canvas::blend`] with an alpha).
//!
//! Output is deterministic: the same input gives the same bytes (no clocks, no hashing, no threads).
//!
//! ```no_run
//! use phasewise::plot::{Chart, Figure, Series, LineStyle};
//!
//! let steps: Vec<f64> = (0..100).map(|i| i as f64).collect();
//! let loss: Vec<f64> = steps.iter().map(|s| 1.0 / (1.0 + s)).collect();
//! Chart::new("PAE training")
//!     .x_label("step")
//!     .y_label("loss")
//!     .log_y(true)
//!     .add(Series::line("train", &steps, &loss))
//!     .write_png("loss.png")?;
//!
//! // Amplitude and frequency of two parts over time in one picture.
//! let amp = [0.1f32, 0.5, 0.9, 0.7];
//! let mut fig = Figure::new(2, 1).title("walk");
//! fig.push(Chart::new("amplitude").add(Series::line_y("legs", &amp)));
//! fig.push(Chart::new("frequency").add(Series::line_y("legs", &amp).style(LineStyle::Dashed)));
//! fig.write_png("walk_af.png")?;
//! # Ok::<(), phasewise::plot::PlotError>(())
//! ```
//!
//! Contact sheet of an unedited and an edited transition (positions from `motion::kinematics::forward_all`):
//!
//! ```no_run
//! use phasewise::plot::skeleton::{contact_sheet, SheetOptions, SheetRow};
//! # let parents: Vec<Option<usize>> = vec![None, Some(0)];
//! # let unedited: Vec<[f64; 3]> = vec![[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]];
//! # let edited = unedited.clone();
//! let mut opts = SheetOptions::new(parents);
//! opts.every = 4;
//! let rows = [
//!     SheetRow::new("unedited", &unedited).with_transition(10, 40),
//!     SheetRow::new("legs amp x2.5", &edited).with_transition(10, 40),
//! ];
//! contact_sheet(&rows, &opts).write_png("sheet.png")?;
//! # Ok::<(), phasewise::plot::PlotError>(())
//! ```

#![warn(missing_docs)]

mod canvas;
mod chart;
pub mod edits;
pub mod font;
pub mod skeleton;
pub mod viewer;

pub use canvas::{palette, Align, Canvas, Color, PlotError, Rect, VAlign, MAX_SIDE, PALETTE};
pub use chart::{
    format_tick, log_ticks, nice_ticks, Chart, Figure, LegendPos, LineStyle, Marker, Series, Value, DEFAULT_SIZE,
};
