//! `phasewise`: the command line. Each subcommand lives in `cmd/<name>.rs` with its own arguments.
//! Every failure prints one line, `error: ...`, on stderr and exits non-zero; nothing here panics on user input.

use clap::{Parser, Subcommand};

mod cmd;

#[derive(Parser)]
#[command(name = "phasewise", version, about = "Stylized, editable motion in-betweening with part-wise phase")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job on the shipped clips: write an in-between BVH and a contact-sheet PNG.
    Demo(cmd::demo::Args),
    /// Fill in the frames between context frames and a target keyframe, in a style, with per-part edits.
    Infill(cmd::infill::Args),
    /// List the body parts (and their joints) of each part scheme of a skeleton profile.
    Parts(cmd::parts::Args),
    /// Measure the kernels (and, later, inference and training) on this machine.
    Bench(cmd::bench::Args),
    /// Run the finite-difference gradient checks of every layer and print the worst errors.
    Gradcheck(cmd::gradcheck::Args),
    /// Build datasets from BVH folders.
    Data(cmd::data::Args),
    /// Describe a BVH file: joints, frames, fps, which profile fits, and any problem.
    Inspect(cmd::inspect::Args),
    /// Resample or mirror a BVH file.
    Convert(cmd::convert::Args),
    /// Train one stage of the networks.
    Train(cmd::train::Args),
    /// Print the per-frame body-part phases of a BVH file.
    Phase(cmd::phase::Args),
    /// Evaluate in-betweeners with the paper's metrics and write a report.
    Eval(cmd::eval::Args),
    /// Pack a trained phase autoencoder, BPMoE and sampler into one model bundle.
    Bundle(cmd::bundle::Args),
    /// Compare checkpoints (`checkpoint diff A B`: each slot's largest difference) or rewrite the paths their configs name (`checkpoint relocate`)
    Checkpoint(cmd::checkpoint::Args),
    /// See the motion: write a self-contained HTML page (and optionally a GIF) that plays BVH clips in 3D.
    View(cmd::view::Args),
}

fn main() {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            // --help and --version are not errors.
            if !e.use_stderr() {
                let _ = e.print();
                std::process::exit(0);
            }
            // A usage mistake is one line too (clap's own rendering spans several: message, usage, hint).
            let text = e.render().to_string();
            if e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                // clap prints the whole help here; one line naming the usage is enough to go on.
                let usage = text.lines().find(|l| l.starts_with("Usage: ")).unwrap_or("Usage: phasewise <COMMAND>");
                eprintln!("error: a subcommand is missing; {usage}; add --help to list the subcommands");
            } else {
                let text = text.strip_prefix("error: ").unwrap_or(&text);
                eprintln!("error: {}", one_line(text));
            }
            std::process::exit(2);
        }
    };
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Infill(a) => cmd::infill::run(a),
        Command::Parts(a) => cmd::parts::run(a),
        Command::Bench(a) => cmd::bench::run(a),
        Command::Gradcheck(a) => cmd::gradcheck::run(a),
        Command::Data(a) => cmd::data::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Convert(a) => cmd::convert::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Phase(a) => cmd::phase::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Bundle(a) => cmd::bundle::run(a),
        Command::View(a) => cmd::view::run(a),
        Command::Checkpoint(a) => cmd::checkpoint::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {}", one_line(&format!("{e:#}")));
        std::process::exit(1);
    }
}

/// Errors are printed on one line so scripts can read them.
fn one_line(s: &str) -> String {
    s.split('\n').map(str::trim).filter(|l| !l.is_empty()).collect::<Vec<_>>().join("; ")
}
