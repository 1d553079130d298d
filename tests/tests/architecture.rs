//! The crate graph of docs/ARCHITECTURE.md, checked against the crates' manifests: each crate
//! depends only on the `ssd-*` crates drawn below it, the libraries on none of the command
//! line's crates, and no crate on the benchmarks.

use std::collections::BTreeSet;
use std::path::Path;

/// Crates that only programs use: argument parsing, progress bars, error reports, allocators.
const PROGRAM_ONLY: [&str; 5] = ["clap", "indicatif", "anyhow", "mimalloc", "libmimalloc-sys"];

/// The `ssd-*` crates each crate may depend on (normal dependencies), as drawn in ARCHITECTURE.md.
const ALLOWED: [(&str, &[&str]); 8] = [
    ("ssd-env", &[]),
    ("ssd-data", &[]),
    ("ssd-model", &[]),
    ("ssd-critic", &[]),
    ("ssd-report", &[]),
    ("ssd-plan", &["ssd-env", "ssd-data", "ssd-model", "ssd-critic"]),
    ("ssd-train", &["ssd-env", "ssd-data", "ssd-model", "ssd-critic", "ssd-plan", "ssd-report"]),
    ("ssd-bench", &["ssd-env", "ssd-data", "ssd-model", "ssd-plan", "ssd-train"]),
];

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
        if krate != "ssd-train" && krate != "ssd-bench" {
            let cli: Vec<_> = PROGRAM_ONLY.iter().filter(|d| deps.contains(**d)).collect();
            assert!(cli.is_empty(), "library {krate} depends on the program crates {cli:?}");
        }
    }
}
