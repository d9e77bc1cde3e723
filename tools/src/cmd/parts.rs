//! `phasewise parts [--profile NAME|FILE] [--json]`: the body-part names (and their joints) of each part scheme
//! of a skeleton profile: the names `phasewise infill --part NAME` and `--swap NAME=...` take.
//!
//! A model is trained for one scheme (1, 2 or 5 parts); its parts are that scheme's, in this order (the order
//! of the phase channels). Joints in no part (the profile's static joints) are listed too: no edit reaches them.

use anyhow::Context as _;
use phasewise::motion::{profile, Profile};
use serde_json::json;

use super::inspect::print_out;

#[derive(clap::Args)]
pub struct Args {
    /// A built-in profile (bandai, 100style, cmu21) or a .toml/.json profile file; default: bandai, the
    /// profile of the shipped model.
    #[arg(long, default_value = "bandai")]
    pub profile: String,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let prof = profile::resolve(&args.profile).with_context(|| format!("--profile {}", args.profile))?;
    let text = if args.json { serde_json::to_string_pretty(&to_json(&prof))? + "\n" } else { text(&prof) };
    print_out(&text)
}

/// The schemes in the order a model's `--parts N` names them.
fn schemes(p: &Profile) -> [(usize, &[profile::Part]); 3] {
    [(1, &p.parts.one), (2, &p.parts.two), (5, &p.parts.five)]
}

fn text(p: &Profile) -> String {
    let mut s = format!("profile {}: body parts of each scheme (a model uses one; `--parts N` when trained)\n", p.name);
    for (n, parts) in schemes(p) {
        s += &format!("\n{n} part{}:\n", if n == 1 { "" } else { "s" });
        let width = parts.iter().map(|q| q.name.len()).max().unwrap_or(0);
        for q in parts {
            s += &format!("  {:<width$}  {} joints: {}\n", q.name, q.joints.len(), q.joints.join(" "));
        }
    }
    if !p.static_joints.is_empty() {
        s += &format!("\nin no part (static): {}\n", p.static_joints.join(" "));
    }
    s += "\nedit a part with `phasewise infill ... --part NAME --amp X --freq Y` or `--swap NAME=STYLE.bvh`\n";
    s
}

fn to_json(p: &Profile) -> serde_json::Value {
    let mut schemes_json = serde_json::Map::new();
    for (n, parts) in schemes(p) {
        let list: Vec<_> = parts.iter().map(|q| json!({ "name": q.name, "joints": q.joints })).collect();
        schemes_json.insert(n.to_string(), serde_json::Value::Array(list));
    }
    json!({ "profile": p.name, "schemes": schemes_json, "static_joints": p.static_joints })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every scheme of every built-in profile is listed with all of its parts and joints, in profile order.
    #[test]
    fn lists_every_part_and_joint_of_every_builtin_profile() {
        for name in profile::builtin_names() {
            let p = profile::builtin(name).unwrap();
            let t = text(&p);
            let j = to_json(&p);
            for (n, parts) in schemes(&p) {
                let listed = j["schemes"][n.to_string()].as_array().unwrap();
                assert_eq!(listed.len(), n, "{name}: scheme {n}");
                for (q, l) in parts.iter().zip(listed) {
                    assert_eq!(l["name"], q.name.as_str());
                    assert_eq!(l["joints"].as_array().unwrap().len(), q.joints.len());
                    let line = t.lines().find(|s| s.trim_start().starts_with(&format!("{} ", q.name))).unwrap();
                    assert!(line.ends_with(&q.joints.join(" ")), "{name}: {line}");
                }
            }
        }
    }
}
