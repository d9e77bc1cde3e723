//! The markdown report, in the layout of the paper's tables: rows = methods; Table 1 has one column group
//! per metric with the transition lengths inside, per plain set (`seen`, `unseen`); Table 2 has one block per
//! metric with a column group per part-modified style set; Table 3 (when `motion_style` and a phase-based
//! model were scored) repeats the Table 1 layout with only the [`ABLATION`] rows, for every set
//! (the paper builds its test data as for Table 2). Short (<= 40) and long lengths are
//! tabled separately to keep the tables readable. The best method value of each column is bold, as in the
//! paper; the GT row shows only skating (its errors are 0 by construction). Rows are named by
//! [`Row::label`] (`phasewise 2-part + track+land`), and the `methods` lists below are such labels.

use super::run::{Row, GROUND_TRUTH};
use std::fmt::Write;

/// What the report says about how it was made.
#[derive(Clone, Debug, Default)]
pub struct ReportMeta {
    pub title: String,
    /// Free lines printed under the title (command, machine, data, normalisation source...).
    pub lines: Vec<String>,
    /// (set name, description, [(length, windows, dropped)]).
    pub sets: Vec<(String, String, Vec<(usize, usize, usize)>)>,
    /// (caption, path relative to the report) of PNG plots.
    pub plots: Vec<(String, String)>,
    pub notes: Vec<String>,
}

#[derive(Clone, Copy)]
enum Metric {
    Npss,
    L2p,
    Mpjpe,
    Skating,
    SkatingRaw,
    Root,
    RootAlong,
    RootAcross,
    RootAhead,
    Local,
    L2pLocal,
}

impl Metric {
    fn label(self) -> &'static str {
        match self {
            Metric::Npss => "NPSS",
            Metric::L2p => "L2P",
            Metric::Mpjpe => "MPJPE-cm",
            Metric::Skating => "skating",
            Metric::SkatingRaw => "skating-raw",
            Metric::Root => "root-cm",
            Metric::RootAlong => "root-along-cm",
            Metric::RootAcross => "root-across-cm",
            Metric::RootAhead => "root-ahead-cm",
            Metric::Local => "local-MPJPE-cm",
            Metric::L2pLocal => "local-L2P",
        }
    }

    fn of(self, r: &Row) -> Option<f64> {
        let m = &r.metrics;
        match self {
            Metric::Npss => m.npss,
            Metric::L2p => m.l2p,
            Metric::Mpjpe => m.mpjpe_cm,
            Metric::Skating => m.skating,
            Metric::SkatingRaw => m.skating_raw,
            Metric::Root => m.root_cm,
            Metric::RootAlong => m.root_along_cm,
            Metric::RootAcross => m.root_across_cm,
            Metric::RootAhead => m.root_ahead_cm,
            Metric::Local => m.local_mpjpe_cm,
            Metric::L2pLocal => m.l2p_local,
        }
    }
}

const TABLE1: [Metric; 4] = [Metric::Npss, Metric::L2p, Metric::Mpjpe, Metric::Skating];

/// The rows of the Table 3 layout, in order (labels): the motion-based style encoder, then the phase-based
/// models, each the network alone.
pub const ABLATION: [&str; 3] = ["motion_style", "phasewise 2-part", "phasewise 5-part"];

/// The row of the method labelled `method` ([`Row::label`]) on `set` at `length`.
fn find<'a>(rows: &'a [Row], method: &str, set: &str, length: usize) -> Option<&'a Row> {
    rows.iter().find(|r| r.set == set && r.length == length && r.label() == method)
}

/// A table: columns are (header, metric, set, length); rows are methods; GT shows skating only.
fn table(out: &mut String, rows: &[Row], methods: &[String], cols: &[(String, Metric, String, usize)]) {
    let _ = writeln!(out, "| Method | {} |", cols.iter().map(|c| c.0.as_str()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(out, "|---|{}", "---:|".repeat(cols.len()));
    let best: Vec<Option<f64>> = cols
        .iter()
        .map(|(_, m, s, l)| {
            methods
                .iter()
                .filter(|n| *n != GROUND_TRUTH)
                .filter_map(|n| find(rows, n, s, *l).and_then(|r| m.of(r)))
                .min_by(f64::total_cmp)
        })
        .collect();
    let several = methods.iter().filter(|n| *n != GROUND_TRUTH).count() > 1;
    for name in methods {
        let cells: Vec<String> = cols
            .iter()
            .zip(&best)
            .map(|((_, m, s, l), b)| {
                let gt = name == GROUND_TRUTH;
                let is_skating = matches!(m, Metric::Skating | Metric::SkatingRaw);
                match find(rows, name, s, *l).and_then(|r| m.of(r)) {
                    Some(_) if gt && !is_skating => "–".into(),
                    Some(v) if !gt && several && Some(v) == *b => format!("**{v:.3}**"),
                    Some(v) => format!("{v:.3}"),
                    None => "–".into(),
                }
            })
            .collect();
        let label = if name == GROUND_TRUTH { "GT" } else { name.as_str() };
        let _ = writeln!(out, "| {label} | {} |", cells.join(" | "));
    }
    out.push('\n');
}

fn length_groups(lengths: &[usize]) -> Vec<Vec<usize>> {
    let short: Vec<usize> = lengths.iter().copied().filter(|&l| l <= 40).collect();
    let long: Vec<usize> = lengths.iter().copied().filter(|&l| l > 40).collect();
    [short, long].into_iter().filter(|g| !g.is_empty()).collect()
}

/// The Table-1 layout of one set.
fn table1(out: &mut String, rows: &[Row], methods: &[String], set: &str, lengths: &[usize], metrics: &[Metric]) {
    for group in length_groups(lengths) {
        let _ = writeln!(out, "Frames {}:\n", group.iter().map(|l| l.to_string()).collect::<Vec<_>>().join(", "));
        let cols: Vec<(String, Metric, String, usize)> = metrics
            .iter()
            .flat_map(|&m| group.iter().map(move |&l| (format!("{} {l}", m.label()), m, set.to_string(), l)))
            .collect();
        table(out, rows, methods, &cols);
    }
}

/// The method the ratios are taken against.
const BASELINE: &str = "interpolation";

/// One row per (set, method other than the baseline and the ground truth): the ratio cells of the section
/// "Against interpolation and the ground truth", every length in one cell.
fn ratios(out: &mut String, rows: &[Row], methods: &[String], sets: &[&str], lengths: &[usize]) {
    let joined = |cells: Vec<Option<String>>| -> String {
        cells.into_iter().map(|c| c.unwrap_or_else(|| "–".into())).collect::<Vec<_>>().join(" / ")
    };
    let _ = writeln!(
        out,
        "| set | method | L2P | MPJPE | NPSS | root-cm | skating | land cm | land root cm | first frame deg | \
         first frame cm |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
    for set in sets {
        for name in methods.iter().filter(|n| *n != GROUND_TRUTH && *n != BASELINE) {
            if lengths.iter().all(|&l| find(rows, name, set, l).is_none()) {
                continue;
            }
            let against = |m: Metric, to: &str| {
                joined(
                    lengths
                        .iter()
                        .map(|&l| {
                            let v = m.of(find(rows, name, set, l)?)?;
                            let b = m.of(find(rows, to, set, l)?)?;
                            (b > 0.0).then(|| format!("{:.2}", v / b))
                        })
                        .collect(),
                )
            };
            let own = |f: &dyn Fn(&Row) -> Option<f64>, digits: usize| {
                joined(
                    lengths
                        .iter()
                        .map(|&l| find(rows, name, set, l).and_then(f).map(|v| format!("{v:.digits$}")))
                        .collect(),
                )
            };
            let _ = writeln!(
                out,
                "| {set} | {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                against(Metric::L2p, BASELINE),
                against(Metric::Mpjpe, BASELINE),
                against(Metric::Npss, BASELINE),
                against(Metric::Root, BASELINE),
                against(Metric::Skating, GROUND_TRUTH),
                own(&|r| r.metrics.land_cm, 1),
                own(&|r| r.metrics.land_root_cm, 1),
                own(&|r| r.metrics.first_root_deg, 1),
                own(&|r| r.metrics.first_frame_cm, 2),
            );
        }
    }
    out.push('\n');
}

/// The whole report. `methods`: row labels ([`Row::label`]) in report order (the ground truth,
/// [`GROUND_TRUTH`], included when it was scored); the sets
/// come in `meta.sets` order, those named `mod_*` going to the Table 2 layout.
pub fn markdown(meta: &ReportMeta, rows: &[Row], methods: &[String], lengths: &[usize]) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "# {}\n", meta.title);
    for l in &meta.lines {
        let _ = writeln!(out, "{l}  ");
    }
    out.push('\n');

    let _ = writeln!(out, "## Test sets and windows per transition length\n");
    let _ =
        writeln!(out, "| set | what | {} |", lengths.iter().map(|l| format!("L={l}")).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(out, "|---|---|{}", "---:|".repeat(lengths.len()));
    for (name, what, counts) in &meta.sets {
        let cells: Vec<String> = lengths
            .iter()
            .map(|l| match counts.iter().find(|c| c.0 == *l) {
                Some((_, n, 0)) => n.to_string(),
                Some((_, n, d)) => format!("{n} ({d} dropped)"),
                None => "–".into(),
            })
            .collect();
        let _ = writeln!(out, "| {name} | {what} | {} |", cells.join(" | "));
    }
    out.push('\n');

    let plain: Vec<&str> = meta.sets.iter().map(|s| s.0.as_str()).filter(|n| !n.starts_with("mod_")).collect();
    let modified: Vec<&str> = meta.sets.iter().map(|s| s.0.as_str()).filter(|n| n.starts_with("mod_")).collect();
    for set in &plain {
        let _ = writeln!(out, "## Table 1 layout: set `{set}`\n");
        table1(&mut out, rows, methods, set, lengths, &TABLE1);
        let _ = writeln!(out, "`skating-raw`: RSMT's raw height |y| (floor at 0); – where no foot entry has w > 0:\n");
        table1(&mut out, rows, methods, set, lengths, &[Metric::SkatingRaw]);
        let _ = writeln!(
            out,
            "Where the position error lies: `root-cm`, the root joint's error (the trajectory), \
             `local-MPJPE-cm`, MPJPE relative to the root (the pose), and `local-L2P`, L2P with each \
             predicted frame moved onto the ground truth's root (what L2P would be with a perfect root path \
             and height):\n"
        );
        table1(&mut out, rows, methods, set, lengths, &[Metric::Root, Metric::Local, Metric::L2pLocal]);
        let _ = writeln!(
            out,
            "The root's error on the ground plane split by the way from the last context frame to the keyframe \
             (windows that travel at least {} cm): `root-along-cm`, ahead of or behind the ground truth (the \
             pace), `root-across-cm`, beside its path, and `root-ahead-cm`, the along part with its sign \
             (positive: ahead, a pace too fast; the bold marks the lowest, not the nearest to 0):\n",
            crate::eval::metrics::MIN_TRAVEL_CM
        );
        table1(&mut out, rows, methods, set, lengths, &[Metric::RootAlong, Metric::RootAcross, Metric::RootAhead]);
    }
    if plain.iter().any(|s| methods.iter().any(|n| n == BASELINE && find(rows, n, s, lengths[0]).is_some())) {
        let _ = writeln!(out, "## Against interpolation and the ground truth\n");
        let _ = writeln!(
            out,
            "Each cell lists the lengths {} in order. L2P, MPJPE, NPSS and root-cm as multiples of `{BASELINE}`'s on \
             the same windows, skating as a multiple of the ground truth's (lower is better); `land cm`: the \
             method's own landing frame's mean joint distance to the keyframe (0 with the landing warp), `land \
             root cm` its root joint's distance alone; `first \
             frame`: the first generated frame's root rotation error (degrees, median) and mean joint distance \
             to the clip's next frame (cm):\n",
            lengths.iter().map(|l| l.to_string()).collect::<Vec<_>>().join(" / ")
        );
        ratios(&mut out, rows, methods, &plain, lengths);
    }
    if !modified.is_empty() {
        let _ = writeln!(out, "## Table 2 layout: style clips with body parts from another style\n");
        for &m in &TABLE1 {
            for group in length_groups(lengths) {
                let _ = writeln!(
                    out,
                    "{} (frames {}):\n",
                    m.label(),
                    group.iter().map(|l| l.to_string()).collect::<Vec<_>>().join(", ")
                );
                let cols: Vec<(String, Metric, String, usize)> = modified
                    .iter()
                    .flat_map(|s| {
                        group
                            .iter()
                            .map(move |&l| (format!("{} {l}", s.trim_start_matches("mod_")), m, s.to_string(), l))
                    })
                    .collect();
                table(&mut out, rows, methods, &cols);
            }
        }
    }
    let ablation: Vec<String> =
        ABLATION.iter().filter(|n| methods.iter().any(|m| m == *n)).map(|s| s.to_string()).collect();
    if ablation.len() > 1 && ablation[0] == ABLATION[0] {
        let _ = writeln!(out, "## Table 3 layout: motion-based vs phase-based style encoder\n");
        for set in plain.iter().chain(&modified) {
            let _ = writeln!(out, "Set `{set}`:\n");
            table1(&mut out, rows, &ablation, set, lengths, &TABLE1);
        }
    }
    if !meta.plots.is_empty() {
        let _ = writeln!(out, "## Metrics against transition length\n");
        for (caption, path) in &meta.plots {
            let _ = writeln!(out, "![{caption}]({path})\n");
        }
    }
    if !meta.notes.is_empty() {
        let _ = writeln!(out, "## Notes\n");
        for n in &meta.notes {
            let _ = writeln!(out, "- {n}");
        }
    }
    out
}

/// One JSON object per row, one per line.
pub fn json_lines(rows: &[Row]) -> String {
    rows.iter().map(|r| serde_json::to_string(r).expect("rows serialise") + "\n").collect()
}

/// One PNG per set: a 2 x 2 figure of NPSS, L2P, MPJPE-cm and skating against the transition length, one
/// line per method (the GT skating dashed). Written atomically to `path`.
pub fn plot_set(
    rows: &[Row], methods: &[String], set: &str, path: &std::path::Path,
) -> Result<(), crate::plot::PlotError> {
    use crate::plot::{palette, Chart, Figure, LegendPos, LineStyle, Marker, Series};
    let mut fig = Figure::new(2, 2).title(format!("set `{set}`: metrics against transition length"));
    for m in TABLE1 {
        let mut chart = Chart::new(m.label())
            .x_label("transition length (frames)")
            .y_label(m.label())
            .grid(true)
            .legend(LegendPos::TopLeft);
        let mut top: f64 = 0.0;
        // A method keeps its colour in every panel (its position in `methods`).
        for (i, name) in methods.iter().enumerate() {
            let is_gt = name == GROUND_TRUTH;
            if is_gt && !matches!(m, Metric::Skating) {
                continue;
            }
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.set == set && &r.label() == name)
                .filter_map(|r| m.of(r).map(|v| (r.length as f64, v)))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let (xs, ys): (Vec<f64>, Vec<f64>) = pts.into_iter().unzip();
            top = ys.iter().copied().fold(top, f64::max);
            let label = if is_gt { "GT" } else { name.as_str() };
            let s = Series::line(label, &xs, &ys).marker(Marker::Circle).color(palette(i));
            chart.push(if is_gt { s.style(LineStyle::Dashed) } else { s });
        }
        // Headroom above the lines for the legend.
        if top > 0.0 {
            chart = chart.y_range(0.0, 1.6 * top);
        }
        fig.push(chart);
    }
    fig.write_png(path)
}
