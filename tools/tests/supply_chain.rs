//! The dependency tree, checked offline from `cargo metadata` against `deny.toml` (CI has neither network nor
//! cargo-deny): every licence expression is satisfied by the allow-list; no crate has two versions unless
//! `bans.skip` lists it; no crate with a known unsound / unmaintained advisory unless `advisories.ignore` lists
//! the advisory (and docs/SECURITY.md explains it); and the library links no native library beyond libc.
//!
//! The advisory table below is an offline snapshot of RustSec entries for crates that commonly creep into trees
//! like ours; `cargo deny check advisories` with the live database is the authority when a network is at hand.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use serde_json::Value;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Crate name -> (advisory, kind) for crates with RustSec unsound or unmaintained advisories (all versions).
const KNOWN_ADVISORIES: &[(&str, &str, &str)] = &[
    ("lexical", "RUSTSEC-2023-0055", "unsound"),
    ("lexical-core", "RUSTSEC-2023-0086", "unsound"),
    ("paste", "RUSTSEC-2024-0436", "unmaintained"),
    ("atty", "RUSTSEC-2021-0145", "unsound"),
    ("ansi_term", "RUSTSEC-2021-0139", "unmaintained"),
    ("instant", "RUSTSEC-2024-0384", "unmaintained"),
    ("proc-macro-error", "RUSTSEC-2024-0370", "unmaintained"),
    ("serde_cbor", "RUSTSEC-2021-0127", "unmaintained"),
    ("yaml-rust", "RUSTSEC-2024-0320", "unmaintained"),
    ("net2", "RUSTSEC-2020-0016", "unmaintained"),
    ("tempdir", "RUSTSEC-2018-0017", "unmaintained"),
    ("mach", "RUSTSEC-2020-0168", "unmaintained"),
    ("difference", "RUSTSEC-2020-0095", "unmaintained"),
    ("stdweb", "RUSTSEC-2020-0056", "unmaintained"),
    ("failure", "RUSTSEC-2020-0036", "unmaintained"),
    ("number_prefix", "RUSTSEC-2025-0119", "unmaintained"),
    ("bincode", "RUSTSEC-2025-0141", "unmaintained"),
    ("safemem", "RUSTSEC-2023-0081", "unmaintained"),
    ("dotenv", "RUSTSEC-2021-0141", "unmaintained"),
    ("memmap", "RUSTSEC-2020-0077", "unmaintained"),
    ("wee_alloc", "RUSTSEC-2022-0054", "unmaintained"),
    ("atomic-polyfill", "RUSTSEC-2023-0089", "unmaintained"),
    ("derivative", "RUSTSEC-2024-0388", "unmaintained"),
    ("fxhash", "RUSTSEC-2025-0057", "unmaintained"),
];

/// `links =` keys allowed in the library's tree: neither links a native library.
const LINKS_ALLOWED: &[(&str, &str)] = &[
    ("rayon-core", "a uniqueness marker so one global thread pool exists; no native library"),
    ("wasm_bindgen", "wasm-bindgen-shared, only on wasm targets; a version marker, no native library"),
];

/// `-sys` crates allowed: bindings to the operating system itself, no library of their own.
const SYS_ALLOWED: &[(&str, &str)] = &[
    ("linux-raw-sys", "Linux syscall numbers and structs in pure Rust (rustix); links nothing"),
    ("windows-sys", "Windows API declarations, only on Windows; links the system's own DLLs"),
];

/// Build-time helpers that compile or locate native code: none may be in the library's tree.
const NATIVE_BUILD_HELPERS: &[&str] = &["cc", "cmake", "pkg-config", "bindgen", "vcpkg", "system-deps"];

/// The host's target triple (`rustc -vV`'s `host:` line), for `cargo metadata --filter-platform`.
fn host_triple(cargo: &str) -> String {
    let rustc = std::path::Path::new(cargo).with_file_name("rustc");
    let rustc = if rustc.exists() { rustc.into_os_string() } else { "rustc".into() };
    let out = std::process::Command::new(rustc).arg("-vV").output().expect("rustc runs");
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .find_map(|l| l.strip_prefix("host: ").map(|h| h.trim().to_string()))
        .expect("rustc -vV prints the host triple")
}

struct Tree {
    packages: BTreeMap<String, Value>,
    /// id -> [(dependency id, kinds)], kinds `None` (normal), `Some("dev")`, `Some("build")`.
    deps: BTreeMap<String, Vec<(String, Vec<Option<String>>)>>,
    members: Vec<String>,
}

impl Tree {
    fn load() -> Tree {
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| env!("CARGO").to_string());
        let metadata = |extra: &[&str]| {
            std::process::Command::new(&cargo)
                .args(["metadata", "--format-version", "1", "--manifest-path"])
                .arg(repo().join("Cargo.toml"))
                .args(extra)
                .output()
                .expect("cargo runs")
        };
        // The whole tree, every target platform. A fresh machine's `cargo test` has fetched only the crates of
        // its own platform (not, say, Windows-only `anstyle-wincon`), so offline that fails: then ask the
        // registry (CI reaches it), and only if that fails too check the host platform's tree, saying so.
        let mut out = metadata(&["--offline"]);
        if !out.status.success() {
            out = metadata(&[]);
        }
        if !out.status.success() {
            eprintln!(
                "supply_chain: cargo metadata could not resolve every platform's crates ({}); checking the tree of \
                 this host's platform only",
                String::from_utf8_lossy(&out.stderr)
                    .lines()
                    .find(|l| l.starts_with("error"))
                    .unwrap_or("no error line")
            );
            let host = host_triple(&cargo);
            out = metadata(&["--offline", "--filter-platform", &host]);
        }
        assert!(out.status.success(), "cargo metadata: {}", String::from_utf8_lossy(&out.stderr));
        let m: Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
        let packages = m["packages"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| (p["id"].as_str().unwrap().to_string(), p.clone()))
            .collect();
        let mut deps = BTreeMap::new();
        for n in m["resolve"]["nodes"].as_array().unwrap() {
            let edges = n["deps"]
                .as_array()
                .unwrap()
                .iter()
                .map(|d| {
                    let kinds = d["dep_kinds"]
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|k| k["kind"].as_str().map(String::from))
                        .collect();
                    (d["pkg"].as_str().unwrap().to_string(), kinds)
                })
                .collect();
            deps.insert(n["id"].as_str().unwrap().to_string(), edges);
        }
        let members =
            m["workspace_members"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_string()).collect();
        Tree { packages, deps, members }
    }

    fn id_of(&self, name: &str) -> String {
        self.members
            .iter()
            .find(|id| self.packages[*id]["name"] == name)
            .unwrap_or_else(|| panic!("no member {name}"))
            .clone()
    }

    /// Packages reachable from `roots`: the roots' own dev-dependencies when `dev`, and below them normal and
    /// build dependencies for every target.
    fn reachable(&self, roots: &[String], dev: bool) -> BTreeSet<String> {
        let mut seen = BTreeSet::new();
        let mut stack: Vec<String> = roots.to_vec();
        while let Some(id) = stack.pop() {
            if !seen.insert(id.clone()) {
                continue;
            }
            let is_root = roots.contains(&id);
            for (dep, kinds) in &self.deps[&id] {
                if kinds.iter().any(|k| k.as_deref() != Some("dev") || (dev && is_root)) {
                    stack.push(dep.clone());
                }
            }
        }
        seen
    }

    fn name(&self, id: &str) -> &str {
        self.packages[id]["name"].as_str().unwrap()
    }

    fn version(&self, id: &str) -> &str {
        self.packages[id]["version"].as_str().unwrap()
    }
}

fn deny() -> toml::Value {
    let text = std::fs::read_to_string(repo().join("deny.toml")).expect("deny.toml at the repository root");
    toml::Value::Table(toml::from_str(&text).expect("deny.toml is TOML"))
}

/// Whether an SPDX licence expression holds with the allowed licences: OR, AND, WITH, parentheses, and the
/// legacy `/` for OR (`MIT/Apache-2.0`). An identifier with `WITH exception` is allowed if `X WITH Y` is listed
/// verbatim. Malformed expressions are not allowed.
fn licence_allowed(expr: &str, allow: &BTreeSet<String>) -> bool {
    let spaced = expr.replace('(', " ( ").replace(')', " ) ").replace('/', " OR ");
    let tokens: Vec<&str> = spaced.split_whitespace().collect();
    let mut at = 0;
    let ok = parse_or(&tokens, &mut at, allow);
    ok == Some(true) && at == tokens.len()
}

fn parse_or(t: &[&str], at: &mut usize, allow: &BTreeSet<String>) -> Option<bool> {
    let mut v = parse_and(t, at, allow)?;
    while t.get(*at) == Some(&"OR") {
        *at += 1;
        v |= parse_and(t, at, allow)?;
    }
    Some(v)
}

fn parse_and(t: &[&str], at: &mut usize, allow: &BTreeSet<String>) -> Option<bool> {
    let mut v = parse_atom(t, at, allow)?;
    while t.get(*at) == Some(&"AND") {
        *at += 1;
        v &= parse_atom(t, at, allow)?;
    }
    Some(v)
}

fn parse_atom(t: &[&str], at: &mut usize, allow: &BTreeSet<String>) -> Option<bool> {
    let tok = *t.get(*at)?;
    *at += 1;
    if tok == "(" {
        let v = parse_or(t, at, allow)?;
        (t.get(*at) == Some(&")")).then(|| *at += 1)?;
        return Some(v);
    }
    if ["OR", "AND", "WITH", ")"].contains(&tok) {
        return None;
    }
    if t.get(*at) == Some(&"WITH") {
        let exception = *t.get(*at + 1)?;
        *at += 2;
        return Some(allow.contains(&format!("{tok} WITH {exception}")));
    }
    Some(allow.contains(tok))
}

#[test]
fn licence_expressions_are_evaluated_as_spdx() {
    let allow: BTreeSet<String> = ["MIT", "Apache-2.0", "Zlib", "Unicode-3.0"].map(String::from).into();
    for (expr, want) in [
        ("MIT", true),
        ("MIT OR Apache-2.0", true),
        ("MIT/Apache-2.0", true),
        ("GPL-3.0", false),
        ("GPL-3.0 OR MIT", true),
        ("GPL-3.0 AND MIT", false),
        ("(MIT OR Apache-2.0) AND Unicode-3.0", true),
        ("(MIT OR Apache-2.0) AND GPL-2.0", false),
        ("Apache-2.0 WITH LLVM-exception", false),
        ("Apache-2.0 WITH LLVM-exception OR MIT", true),
        ("MIT OR", false),
        ("(MIT", false),
        ("", false),
    ] {
        assert_eq!(licence_allowed(expr, &allow), want, "{expr:?}");
    }
}

#[test]
fn every_licence_is_in_the_allow_list() {
    let deny = deny();
    let allow: BTreeSet<String> = deny["licenses"]["allow"]
        .as_array()
        .expect("licenses.allow")
        .iter()
        .map(|v| v.as_str().unwrap().to_string())
        .collect();
    let tree = Tree::load();
    let all = tree.reachable(&tree.members, true);
    let mut by_licence: BTreeMap<String, Vec<String>> = BTreeMap::new();
    let mut refused = Vec::new();
    for id in &all {
        let p = &tree.packages[id];
        let lic = p["license"].as_str().unwrap_or("").to_string();
        if !licence_allowed(&lic, &allow) {
            refused.push(format!("{} {}: {lic:?}", tree.name(id), tree.version(id)));
        }
        by_licence.entry(lic).or_default().push(tree.name(id).to_string());
    }
    println!("{} packages; licences:", all.len());
    for (lic, names) in &by_licence {
        println!("  {:>3}  {lic}", names.len());
    }
    assert!(refused.is_empty(), "licences outside deny.toml's allow-list {allow:?}: {refused:#?}");
}

#[test]
fn no_duplicate_versions_beyond_the_documented_skips() {
    let deny = deny();
    let skipped: BTreeSet<String> = deny["bans"]["skip"]
        .as_array()
        .expect("bans.skip")
        .iter()
        .map(|e| e["crate"].as_str().expect("skip entries are { crate = \"name@version\", reason }").to_string())
        .collect();
    for e in deny["bans"]["skip"].as_array().unwrap() {
        assert!(e["reason"].as_str().is_some_and(|r| !r.is_empty()), "every skip says why: {e}");
    }
    let tree = Tree::load();
    let all = tree.reachable(&tree.members, true);
    let mut versions: BTreeMap<&str, BTreeSet<&str>> = BTreeMap::new();
    for id in &all {
        versions.entry(tree.name(id)).or_default().insert(tree.version(id));
    }
    let mut bad = Vec::new();
    let mut used = BTreeSet::new();
    for (name, vs) in &versions {
        if vs.len() < 2 {
            continue;
        }
        let unskipped: Vec<&&str> = vs.iter().filter(|v| !skipped.contains(&format!("{name}@{v}"))).collect();
        used.extend(vs.iter().map(|v| format!("{name}@{v}")).filter(|s| skipped.contains(s)));
        if unskipped.len() > 1 {
            bad.push(format!("{name}: {vs:?}"));
        }
    }
    assert!(bad.is_empty(), "crates with several versions not listed in deny.toml's bans.skip: {bad:#?}");
    // A skip that no longer matches is harmless but stale: say so (the tree changes as others update crates).
    for s in skipped.difference(&used) {
        println!("note: deny.toml skips {s}, which is no longer duplicated; remove the entry");
    }
}

#[test]
fn known_unsound_or_unmaintained_crates_are_only_the_documented_exceptions() {
    let deny = deny();
    let ignored: BTreeSet<String> = deny["advisories"]["ignore"]
        .as_array()
        .expect("advisories.ignore")
        .iter()
        .map(|e| e["id"].as_str().expect("ignore entries are { id, reason }").to_string())
        .collect();
    let security = std::fs::read_to_string(repo().join("docs/SECURITY.md")).expect("docs/SECURITY.md");
    for id in &ignored {
        assert!(security.contains(id.as_str()), "deny.toml ignores {id}; docs/SECURITY.md must explain why");
    }
    let tree = Tree::load();
    let all = tree.reachable(&tree.members, true);
    let mut found = Vec::new();
    for id in &all {
        if let Some(&(name, adv, kind)) = KNOWN_ADVISORIES.iter().find(|(n, _, _)| *n == tree.name(id)) {
            println!("{name} {}: {adv} ({kind}), ignored in deny.toml: {}", tree.version(id), ignored.contains(adv));
            found.push((name, adv, kind));
        }
    }
    let undocumented: Vec<_> = found.iter().filter(|(_, adv, _)| !ignored.contains(*adv)).collect();
    assert!(undocumented.is_empty(), "crates with advisories that deny.toml does not document: {undocumented:?}");
    // bvh_anim's lexical crates are expected today: if they leave the tree, the exceptions should go too.
    assert!(found.iter().any(|(n, _, _)| *n == "lexical-core"), "lexical-core left the tree: drop its exception");
}

#[test]
fn the_library_links_no_native_library_beyond_libc() {
    let tree = Tree::load();
    let lib = tree.reachable(&[tree.id_of("phasewise")], false);
    let mut bad = Vec::new();
    for id in &lib {
        let (name, p) = (tree.name(id), &tree.packages[id]);
        if let Some(links) = p["links"].as_str() {
            if !LINKS_ALLOWED.iter().any(|(l, _)| *l == links) {
                bad.push(format!("{name} declares links = {links:?}"));
            }
        }
        if name.ends_with("-sys") && !SYS_ALLOWED.iter().any(|(s, _)| *s == name) {
            bad.push(format!("{name} is a native binding"));
        }
        if NATIVE_BUILD_HELPERS.contains(&name) {
            bad.push(format!("{name} builds or finds native code"));
        }
    }
    assert!(bad.is_empty(), "the library's tree reaches native code: {bad:#?}");
    // The tree must at least contain what we know is there, so the walk itself is not empty.
    let names: BTreeSet<&str> = lib.iter().map(|id| tree.name(id)).collect();
    for expected in ["bvh_anim", "nalgebra", "safetensors", "rayon-core", "libc"] {
        assert!(names.contains(expected), "the library's tree holds {expected}");
    }
    assert!(!names.contains("clap") && !names.contains("indicatif"), "the tools' crates are not the library's");
}
