//! `phasewise gradcheck [--json] [--filter NAME]`: run the finite-difference gradient checks of every
//! registered case (`phasewise::models::gradcheck::all_cases()`: each layer, loss and chain, later each model) and print, per
//! case and slot, the worst relative error, its index and the tolerance. Exits non-zero if any case fails.

use std::io::Write;
use std::time::Instant;

use anyhow::bail;
use phasewise::check::gradcheck::SlotKind;
use phasewise::models::gradcheck::all_cases;

#[derive(clap::Args)]
pub struct Args {
    /// One JSON object per line and slot: case, slot, kind, worst_rel_err, index, analytic, numeric, tol, atol, pass.
    #[arg(long)]
    json: bool,
    /// Only run cases whose name contains this text.
    #[arg(long, value_name = "NAME")]
    filter: Option<String>,
    /// List the cases (name and what they check) without running them.
    #[arg(long)]
    list: bool,
}

/// JSON cannot carry inf/NaN; non-finite numbers are written as strings ("inf", "NaN") so the line stays valid.
fn num(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::json!(v.to_string())
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match run_to(args, &mut std::io::stdout().lock()) {
        // `phasewise gradcheck | head` closing the pipe early is not an error.
        Err(e) if e.downcast_ref::<std::io::Error>().is_some_and(|e| e.kind() == std::io::ErrorKind::BrokenPipe) => {
            Ok(())
        }
        r => r,
    }
}

fn run_to(args: Args, out: &mut impl Write) -> anyhow::Result<()> {
    let cases: Vec<_> =
        all_cases().into_iter().filter(|c| args.filter.as_deref().is_none_or(|f| c.name.contains(f))).collect();
    if cases.is_empty() {
        let names: Vec<&str> = all_cases().iter().map(|c| c.name).collect();
        bail!(
            "no gradient-check case matches --filter {:?}; the cases are: {}",
            args.filter.unwrap_or_default(),
            names.join(", ")
        );
    }
    if args.list {
        let w = cases.iter().map(|c| c.name.len()).max().unwrap_or(0);
        for c in &cases {
            writeln!(out, "{:<w$}  {}", c.name, c.what)?;
        }
        return Ok(());
    }
    let mut failed = Vec::new();
    let start = Instant::now();
    if !args.json {
        writeln!(
            out,
            "{:<34} {:<26} {:>11} {:>6} {:>13} {:>13} {:>8} {:>8} {:>5}  result",
            "case", "slot", "worst_rel", "index", "analytic", "numeric", "rtol", "atol", "n"
        )?;
    }
    for case in &cases {
        let report = (case.run)();
        if !report.ok() {
            failed.push(case.name);
        }
        for s in &report.slots {
            if args.json {
                let line = serde_json::json!({
                    "case": case.name, "slot": s.slot,
                    "kind": match s.kind { SlotKind::Param => "param", SlotKind::Input => "input", SlotKind::Accumulate => "accumulate" },
                    "worst_rel_err": num(s.worst_rel_err), "index": s.index,
                    "analytic": num(s.analytic), "numeric": num(s.numeric),
                    "tol": s.rtol, "atol": s.atol, "checked": s.checked, "skipped": s.skipped, "pass": s.pass,
                });
                writeln!(out, "{line}")?;
            } else {
                let verdict = if s.pass { "ok" } else { "FAIL" };
                writeln!(
                    out,
                    "{:<34} {:<26} {:>11.3e} {:>6} {:>13.5e} {:>13.5e} {:>8.1e} {:>8.1e} {:>5}  {verdict}",
                    case.name, s.slot, s.worst_rel_err, s.index, s.analytic, s.numeric, s.rtol, s.atol, s.checked
                )?;
            }
        }
        for n in &report.notes {
            if args.json {
                writeln!(out, "{}", serde_json::json!({ "case": case.name, "note": n, "pass": false }))?;
            } else {
                writeln!(out, "{:<34} note: {n}", case.name)?;
            }
        }
    }
    if !args.json {
        writeln!(out, "{} cases, {} failed, {:.2} s", cases.len(), failed.len(), start.elapsed().as_secs_f64())?;
    }
    if !failed.is_empty() {
        bail!("{} of {} gradient-check cases failed: {}", failed.len(), cases.len(), failed.join(", "));
    }
    Ok(())
}
