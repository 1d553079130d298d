//! A seeded mutation fuzzer over what users hand the program: config files, `--set` overrides,
//! and HDF5 datasets (D4RL's layout and GoFAR's). Every mutated input must give `Ok` or an
//! error, never a panic or a hang. `SSD_FUZZ_CASES` sets the cases per target (default 300, what
//! CI runs; `cargo xtask bench` runs 10,000); a failure prints the seed and case to replay.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use ssd_data::{Attributes, D4rlDataset, FetchDataset};
use ssd_train::config::ExperimentConfig;

/// A case that takes longer than this counts as a hang.
const HANG: Duration = Duration::from_secs(20);

fn cases() -> usize {
    std::env::var("SSD_FUZZ_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(300)
}

/// Values that have broken parsers elsewhere: extremes, non-numbers, wrong types.
const NASTY: [&str; 18] = [
    "0",
    "-1",
    "1e309",
    "nan",
    "-inf",
    "18446744073709551616",
    "9223372036854775807",
    "\"x\"",
    "[]",
    "{}",
    "true",
    "0.0",
    "1e-300",
    "[[1]]",
    "{ rule = \"timeouts\" }",
    "\"../../etc\"",
    "4294967296",
    "-0.0",
];

/// Runs `cases()` cases of `body` (given its generator and index) under a watchdog; collects
/// panics and fails with the first few.
fn fuzz(name: &str, seed: u64, mut body: impl FnMut(&mut ChaCha8Rng, usize)) {
    let current = Arc::new(AtomicUsize::new(usize::MAX));
    let started = Arc::new(Mutex::new(Instant::now()));
    let done = Arc::new(AtomicUsize::new(0));
    let watchdog = {
        let (current, started, done, name) =
            (current.clone(), started.clone(), done.clone(), name.to_string());
        std::thread::spawn(move || {
            while done.load(Ordering::SeqCst) == 0 {
                std::thread::sleep(Duration::from_millis(200));
                let elapsed = started.lock().unwrap().elapsed();
                if elapsed > HANG {
                    let case = current.load(Ordering::SeqCst);
                    eprintln!("{name}: case {case} (seed {seed}) hangs: {elapsed:?}");
                    std::process::abort();
                }
            }
        })
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut panics = Vec::new();
    for case in 0..cases() {
        current.store(case, Ordering::SeqCst);
        *started.lock().unwrap() = Instant::now();
        if let Err(e) = catch_unwind(AssertUnwindSafe(|| body(&mut rng, case))) {
            let message = e
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| e.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_default();
            panics.push(format!("case {case}: {message}"));
        }
    }
    done.store(1, Ordering::SeqCst);
    watchdog.join().unwrap();
    assert!(
        panics.is_empty(),
        "{name} (seed {seed}): {} panics: {:?}",
        panics.len(),
        &panics[..panics.len().min(5)]
    );
}

/// One to three mutations of `text`: a value replaced, a line deleted, duplicated or swapped,
/// bytes inserted, or the text cut.
fn mutate_text(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    for _ in 0..rng.random_range(1..=3) {
        let i = rng.random_range(0..lines.len());
        match rng.random_range(0..6) {
            0 => {
                if let Some((key, _)) = lines[i].clone().split_once('=') {
                    lines[i] = format!("{key}= {}", NASTY[rng.random_range(0..NASTY.len())]);
                }
            }
            1 if lines.len() > 1 => {
                lines.remove(i);
            }
            2 => lines.insert(i, lines[i].clone()),
            3 => {
                let j = rng.random_range(0..lines.len());
                lines.swap(i, j);
            }
            4 => {
                let at = rng.random_range(0..=lines[i].len());
                let junk: String = (0..rng.random_range(1..8))
                    .map(|_| rng.random_range(b' '..=b'~') as char)
                    .collect();
                if lines[i].is_char_boundary(at) {
                    lines[i].insert_str(at, &junk);
                }
            }
            _ => lines.truncate(i.max(1)),
        }
    }
    lines.join("\n")
}

fn shipped_configs() -> Vec<(String, String)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
    let mut out: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| {
            let path = e.unwrap().path();
            (path.display().to_string(), std::fs::read_to_string(&path).unwrap())
        })
        .collect();
    out.sort();
    out
}

#[test]
fn mutated_configs_parse_or_fail_cleanly() {
    let configs = shipped_configs();
    let mut parsed = 0;
    fuzz("config files", 1, |rng, _| {
        let (name, text) = &configs[rng.random_range(0..configs.len())];
        let mutated = mutate_text(text, rng);
        if let Ok(config) = ExperimentConfig::parse(&mutated, Path::new(name)) {
            parsed += 1;
            for profile in [None, Some("quick"), Some("paper"), Some("smoke")] {
                let _ = config.resolve(profile, &[], Path::new(name));
            }
        }
    });
    assert!(parsed > 0, "some mutations (a duplicated comment, a moved line) still parse");
}

/// The dotted keys of a resolved config, for `--set` (sections and their fields).
fn keys(table: &toml::Table, prefix: &str, out: &mut Vec<String>) {
    for (k, v) in table {
        let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        if let toml::Value::Table(t) = v {
            keys(t, &key, out);
        }
        out.push(key);
    }
}

#[test]
fn mutated_set_overrides_apply_or_fail_cleanly() {
    let configs: Vec<(String, ExperimentConfig)> = shipped_configs()
        .into_iter()
        .map(|(name, text)| {
            let c = ExperimentConfig::parse(&text, Path::new(&name)).unwrap();
            (name, c)
        })
        .collect();
    let mut known = Vec::new();
    keys(&toml::Table::try_from(&configs[0].1).unwrap(), "", &mut known);
    known.extend(
        ["", ".", "train.", ".steps", "a.b.c.d", "train.steps.x", "eval=1"].map(String::from),
    );
    fuzz("--set", 2, |rng, _| {
        let (name, config) = &configs[rng.random_range(0..configs.len())];
        let sets: Vec<String> = (0..rng.random_range(1..=3))
            .map(|_| {
                let key = &known[rng.random_range(0..known.len())];
                match rng.random_range(0..4) {
                    0 => key.clone(), // no '='
                    _ => format!("{key}={}", NASTY[rng.random_range(0..NASTY.len())]),
                }
            })
            .collect();
        let profile = [None, Some("quick"), Some("paper"), Some("nope")][rng.random_range(0..4)];
        let _ = config.resolve(profile, &sets, Path::new(name));
    });
}

/// `bytes` with a few bytes changed, a run of them zeroed, or cut short.
fn mutate_bytes(bytes: &[u8], rng: &mut ChaCha8Rng) -> Vec<u8> {
    let mut out = bytes.to_vec();
    match rng.random_range(0..4) {
        0 => out.truncate(rng.random_range(0..bytes.len())),
        1 => {
            let at = rng.random_range(0..bytes.len());
            let end = (at + rng.random_range(1..256)).min(bytes.len());
            out[at..end].fill(0);
        }
        // Most of a file is its data; the first few KiB hold HDF5's metadata.
        2 => {
            for _ in 0..rng.random_range(1..8) {
                let at = rng.random_range(0..bytes.len().min(4096));
                out[at] ^= 1 << rng.random_range(0..8);
            }
        }
        _ => {
            for _ in 0..rng.random_range(1..16) {
                let at = rng.random_range(0..bytes.len());
                out[at] = rng.random();
            }
        }
    }
    out
}

fn tiny_d4rl() -> D4rlDataset {
    let n = 200;
    let column = |k: usize, scale: f32| {
        ndarray::Array2::from_shape_fn((n, k), |(i, j)| ((i * 7 + j * 3) % 11) as f32 * scale)
    };
    D4rlDataset {
        observations: column(4, 0.3),
        actions: column(2, 0.09),
        rewards: ndarray::Array1::zeros(n),
        terminals: ndarray::Array1::from_elem(n, false),
        timeouts: ndarray::Array1::from_shape_fn(n, |i| i % 50 == 49),
        infos: [("goal", 2), ("qpos", 2), ("qvel", 2)]
            .into_iter()
            .map(|(k, d)| (k.to_string(), column(d, 0.2)))
            .collect(),
    }
}

fn tiny_fetch() -> FetchDataset {
    let (n, t, d) = (3, 5, 25);
    let values = |len: usize| (0..len).map(|i| (i % 13) as f32 * 0.05).collect::<Vec<f32>>();
    FetchDataset {
        n_episodes: n,
        obs_per_episode: t,
        obs_dim: d,
        o: values(n * t * d),
        ag: values(n * t * 3),
        g: values(n * (t - 1) * 3),
        u: values(n * (t - 1) * 4),
    }
}

#[test]
fn mutated_hdf5_files_read_or_fail_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let attributes = Attributes::from([("env".to_string(), "maze2d-umaze".to_string())]);
    let (d4rl, fetch) = (dir.path().join("d4rl.hdf5"), dir.path().join("fetch.hdf5"));
    tiny_d4rl().write(&d4rl, &attributes).unwrap();
    tiny_fetch().write(&fetch, &Attributes::new()).unwrap();
    let originals = [std::fs::read(&d4rl).unwrap(), std::fs::read(&fetch).unwrap()];
    let file = dir.path().join("mutated.hdf5");
    let mut read = [0; 2];
    fuzz("HDF5 files", 3, |rng, _| {
        let which = rng.random_range(0..2);
        std::fs::write(&file, mutate_bytes(&originals[which], rng)).unwrap();
        let ok = if which == 0 {
            let _ = ssd_data::read_attributes(&file);
            let _ = ssd_data::list_entries(&file);
            D4rlDataset::read(&file).is_ok()
        } else {
            FetchDataset::read(&file).is_ok()
        };
        read[which] += usize::from(ok);
    });
    eprintln!("mutated files that still read: D4RL {}, Fetch {}", read[0], read[1]);
}
