//! The crate graph of docs/ARCHITECTURE.md, checked against the crates' manifests: each crate
//! depends only on the `ssd-*` crates drawn below it, the libraries on none of the command
//! line's crates, and no crate on the benchmarks.

use std::collections::BTreeSet;
use std::path::Path;

/// Crates that only programs use: argument parsing, progress bars, error reports, allocators.
const PROGRAM_ONLY: [&str; 5] = ["clap", "indicatif", "anyhow", "mimalloc", "libmimalloc-sys"];

/// The `ssd-*` crates each crate may depend on (normal dependencies), as drawn in ARCHITECTURE.md.
const ALLOWED: [(&str, &[&str]); 12] = [
    ("ssd-kernels", &[]),
    ("ssd-env", &[]),
    ("ssd-data", &[]),
    ("ssd-model", &["ssd-kernels"]),
    ("ssd-critic", &["ssd-kernels"]),
    ("ssd-report", &[]),
    ("ssd-plan", &["ssd-env", "ssd-data", "ssd-model", "ssd-critic"]),
    ("ssd-train", &["ssd-env", "ssd-data", "ssd-model", "ssd-critic", "ssd-plan"]),
    (
        "ssd-baselines",
        &["ssd-kernels", "ssd-env", "ssd-data", "ssd-model", "ssd-critic", "ssd-plan"],
    ),
    (
        "ssd-reproduce",
        &["ssd-env", "ssd-model", "ssd-plan", "ssd-train", "ssd-report", "ssd-baselines"],
    ),
    ("ssd-bench", &["ssd-env", "ssd-data", "ssd-model", "ssd-critic", "ssd-plan", "ssd-train"]),
    ("ssd-cli", &["ssd-env", "ssd-plan", "ssd-train", "ssd-reproduce", "ssd-baselines"]),
];

/// The crates that build programs (the `ssd` command line, the benchmarks); the others are
/// libraries.
const PROGRAMS: [&str; 2] = ["ssd-cli", "ssd-bench"];

fn dependencies(krate: &str) -> BTreeSet<String> {
    let manifest =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates").join(krate).join("Cargo.toml");
    let text = std::fs::read_to_string(&manifest).expect("every crate of the graph exists");
    let value: toml::Table = text.parse().expect("a valid manifest");
    value
        .get("dependencies")
        .and_then(|d| d.as_table())
        .map(|d| d.keys().cloned().collect())
        .unwrap_or_default()
}

#[test]
fn every_crate_depends_only_on_what_the_architecture_allows() {
    let crates = Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates");
    let on_disk: BTreeSet<String> = std::fs::read_dir(&crates)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    let drawn: BTreeSet<String> = ALLOWED.iter().map(|(c, _)| c.to_string()).collect();
    assert_eq!(on_disk, drawn, "a crate missing from the graph (or from disk)");
    for (krate, allowed) in ALLOWED {
        let deps = dependencies(krate);
        let ours: BTreeSet<&str> =
            deps.iter().map(String::as_str).filter(|d| d.starts_with("ssd-")).collect();
        let extra: Vec<_> = ours.difference(&allowed.iter().copied().collect()).copied().collect();
        assert!(extra.is_empty(), "{krate} depends on {extra:?}, outside the drawn graph");
        if !PROGRAMS.contains(&krate) {
            let cli: Vec<_> = PROGRAM_ONLY.iter().filter(|d| deps.contains(**d)).collect();
            assert!(cli.is_empty(), "library {krate} depends on the program crates {cli:?}");
        }
    }
}

/// Top-level modules of a library crate's `src/` (a file `m.rs` or folder `m/`), each with the
/// other top-level modules its files name as `crate::<module>`. The binary's files (`main.rs`,
/// `commands/`) are not the library's.
fn module_graph(krate: &str) -> Vec<(String, BTreeSet<String>)> {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../crates").join(krate).join("src");
    let mut files = Vec::new();
    let mut stack = vec![src.clone()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                files.push(path);
            }
        }
    }
    let module_of = |path: &Path| -> String {
        let rel = path.strip_prefix(&src).unwrap();
        let first = rel.components().next().unwrap().as_os_str().to_string_lossy().into_owned();
        first.trim_end_matches(".rs").to_string()
    };
    let mut graph: std::collections::BTreeMap<String, BTreeSet<String>> = Default::default();
    for path in files {
        let module = module_of(&path);
        if ["main", "commands", "lib"].contains(&module.as_str()) {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        let edges = graph.entry(module.clone()).or_default();
        for (at, _) in text.match_indices("crate::") {
            let rest = &text[at + "crate::".len()..];
            let name: String =
                rest.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
            let preceded =
                text[..at].chars().last().is_some_and(|c| c.is_ascii_alphanumeric() || c == '_');
            if !preceded && !name.is_empty() && name != module {
                edges.insert(name);
            }
        }
    }
    let modules: BTreeSet<String> = graph.keys().cloned().collect();
    graph.into_iter().map(|(m, e)| (m, e.intersection(&modules).cloned().collect())).collect()
}

/// A cycle of `graph` as its modules in order, if it has one.
fn find_cycle(graph: &[(String, BTreeSet<String>)]) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        graph: &std::collections::BTreeMap<&str, &BTreeSet<String>>,
        path: &mut Vec<String>,
        done: &mut BTreeSet<String>,
    ) -> Option<Vec<String>> {
        if let Some(at) = path.iter().position(|p| p == m) {
            let mut cycle = path[at..].to_vec();
            cycle.push(m.to_string());
            return Some(cycle);
        }
        if done.contains(m) {
            return None;
        }
        path.push(m.to_string());
        for next in graph.get(m).copied().into_iter().flatten() {
            if let Some(c) = visit(next, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_string());
        None
    }
    let map: std::collections::BTreeMap<&str, &BTreeSet<String>> =
        graph.iter().map(|(m, e)| (m.as_str(), e)).collect();
    let mut done = BTreeSet::new();
    map.keys().find_map(|m| visit(m, &map, &mut Vec::new(), &mut done))
}

#[test]
fn no_library_has_an_import_circle_between_its_modules() {
    for (krate, _) in ALLOWED {
        let graph = module_graph(krate);
        if let Some(cycle) = find_cycle(&graph) {
            panic!("{krate}: modules import each other in a circle: {}", cycle.join(" -> "));
        }
    }
    // The check finds a circle where there is one.
    let toy = vec![
        ("a".to_string(), BTreeSet::from(["b".to_string()])),
        ("b".to_string(), BTreeSet::from(["a".to_string()])),
    ];
    assert_eq!(find_cycle(&toy), Some(vec!["a".into(), "b".into(), "a".into()]));
}
