//! The module graph has no cycle and no arrow from a lower layer up: in the library, every `crate::<module>`
//! path in code (comments aside) goes to a module of a lower layer than its own, in the order [`LAYERS`]
//! gives; among the command-line modules (`tools/src/cmd`), the `super::<module>` paths form no cycle.
//! It reads the source files, so a new arrow fails here, naming the files that make it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// The library's top-level modules, lowest first. A module may use those before it, never one after it.
const LAYERS: &[&str] = &[
    "kernels", "rng", "params", "optim", "io", "nn", "check", "motion", "data", "plot", "models", "runtime", "train",
    "api", "eval", "bench",
];

/// Source text without comments (`//` to the end of the line, which also drops doc comments) or string
/// literals' contents (so a message naming a path is not an arrow).
fn code_of(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for line in text.lines() {
        let mut in_str = false;
        let mut prev = ' ';
        let mut kept = String::new();
        let chars: Vec<char> = line.chars().collect();
        let mut i = 0;
        while i < chars.len() {
            let c = chars[i];
            if !in_str && c == '/' && chars.get(i + 1) == Some(&'/') {
                break;
            }
            if c == '"' && prev != '\\' {
                in_str = !in_str;
            } else if !in_str {
                kept.push(c);
            }
            prev = if prev == '\\' && c == '\\' { ' ' } else { c };
            i += 1;
        }
        out.push_str(&kept);
        out.push('\n');
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let p = e.unwrap().path();
        if p.is_dir() {
            rust_files(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Every `<prefix><name>` in `code` whose name is in `names`.
fn uses(code: &str, prefix: &str, names: &BTreeSet<String>) -> BTreeSet<String> {
    let mut found = BTreeSet::new();
    for (i, _) in code.match_indices(prefix) {
        // `crate::` at the start of a path, not `phasewise_crate::` or a longer word.
        let before = code[..i].chars().next_back().unwrap_or(' ');
        if before.is_alphanumeric() || before == '_' {
            continue;
        }
        let rest = &code[i + prefix.len()..];
        let name: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
        if names.contains(&name) {
            found.insert(name);
        }
    }
    found
}

/// A cycle of `graph`, if it has one.
fn find_cycle(graph: &BTreeMap<String, BTreeMap<String, Vec<String>>>) -> Option<Vec<String>> {
    fn visit(
        n: &str, graph: &BTreeMap<String, BTreeMap<String, Vec<String>>>, state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for m in graph.get(n).map(|e| e.keys().cloned().collect::<Vec<_>>()).unwrap_or_default() {
            match state.get(&m).copied().unwrap_or(0) {
                1 => {
                    let at = path.iter().position(|x| *x == m).unwrap();
                    let mut c = path[at..].to_vec();
                    c.push(m);
                    return Some(c);
                }
                0 => {
                    if let Some(c) = visit(&m, graph, state, path) {
                        return Some(c);
                    }
                }
                _ => {}
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if state.get(n).copied().unwrap_or(0) == 0 {
            if let Some(c) = visit(n, graph, &mut state, &mut Vec::new()) {
                return Some(c);
            }
        }
    }
    None
}

/// `module -> (used module -> files that use it)` for the files under `root`, a file's module being the first
/// component of its path below `root` (its stem for a file directly there).
fn graph(root: &Path, prefix: &str, names: &BTreeSet<String>) -> BTreeMap<String, BTreeMap<String, Vec<String>>> {
    let mut files = Vec::new();
    rust_files(root, &mut files);
    let mut g: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    for f in files {
        let rel = f.strip_prefix(root).unwrap();
        let first = rel.components().next().unwrap().as_os_str().to_string_lossy().into_owned();
        let module = first.trim_end_matches(".rs").to_string();
        if !names.contains(&module) {
            continue;
        }
        let code = code_of(&std::fs::read_to_string(&f).unwrap());
        for used in uses(&code, prefix, names) {
            if used != module {
                let shown = f.display().to_string();
                g.entry(module.clone()).or_default().entry(used).or_default().push(shown);
            }
        }
    }
    g
}

fn repo() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn the_library_s_modules_only_use_lower_layers() {
    let names: BTreeSet<String> = LAYERS.iter().map(|s| s.to_string()).collect();
    // Every top-level module of src/ is placed in a layer.
    for e in std::fs::read_dir(repo().join("src")).unwrap() {
        let p = e.unwrap().path();
        let stem = p.file_stem().unwrap().to_string_lossy().into_owned();
        let is_module = p.is_dir() || (p.extension().is_some_and(|x| x == "rs") && stem != "lib");
        if is_module {
            assert!(names.contains(&stem), "src/{stem} is in no layer of LAYERS; place it");
        }
    }
    let g = graph(&repo().join("src"), "crate::", &names);
    let rank = |m: &str| LAYERS.iter().position(|l| *l == m).unwrap();
    let mut upward = Vec::new();
    for (from, to) in &g {
        for (m, files) in to {
            if rank(m) > rank(from) {
                upward.push(format!("{from} -> {m} (in {})", files.join(", ")));
            }
        }
    }
    assert!(upward.is_empty(), "arrows from a lower layer up:\n{}", upward.join("\n"));
    assert_eq!(find_cycle(&g), None);
}

#[test]
fn the_commands_form_no_cycle() {
    let root = repo().join("tools/src/cmd");
    let names: BTreeSet<String> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().path().file_stem().unwrap().to_string_lossy().into_owned())
        .filter(|n| n != "mod")
        .collect();
    assert!(names.contains("common") && names.contains("infill"), "the command modules were not found");
    let g = graph(&root, "super::", &names);
    if let Some(c) = find_cycle(&g) {
        let edges: Vec<String> =
            c.windows(2).map(|w| format!("{} -> {} (in {})", w[0], w[1], g[&w[0]][&w[1]].join(", "))).collect();
        panic!("the commands form a cycle:\n{}", edges.join("\n"));
    }
}

#[test]
fn the_checker_finds_a_cycle_and_an_upward_arrow() {
    // The checks must be able to fail: a planted two-module cycle, and a use that the code filter must keep.
    let mut g: BTreeMap<String, BTreeMap<String, Vec<String>>> = BTreeMap::new();
    g.entry("a".into()).or_default().insert("b".into(), vec![]);
    g.entry("b".into()).or_default().insert("a".into(), vec![]);
    assert_eq!(find_cycle(&g), Some(vec!["a".to_string(), "b".to_string(), "a".to_string()]));
    let names: BTreeSet<String> = ["eval", "api"].iter().map(|s| s.to_string()).collect();
    let code = code_of("use crate::eval::pose; // crate::api in a comment\nlet s = \"crate::api\";\n");
    assert_eq!(uses(&code, "crate::", &names), ["eval".to_string()].into_iter().collect());
}
