//! The house's one direction (issue 44): the server's modules stand in tiers, and a module
//! imports only from its own tier or below:
//!
//! cli > app > config > replay > api > record > protocol > {study, lab, input} > {runtime, tasks} >
//! bridge > engines.
//!
//! The engines (geometry to calibration, in `server/` or their own crate's folder) are the
//! ground floor. Read from the source as written: every `crate::module` a file names.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The tiers, top first.
const TIERS: [&[&str]; 11] = [
    &["cli"],
    &["app"],
    &["config"],
    &["replay"],
    &["api"],
    &["record"],
    &["protocol"],
    &["study", "lab", "input"],
    &["runtime", "tasks"],
    &["bridge"],
    &[
        "geom",
        "clock",
        "lograte",
        "terrain",
        "robot",
        "physics",
        "predict",
        "plan",
        "control",
        "estimate",
        "classify",
        "traverse",
        "mapping",
        "calibrate",
        "sim",
        "script",
        "mission",
    ],
];

fn rank(module: &str) -> Option<usize> {
    TIERS.iter().position(|t| t.contains(&module))
}

/// Every `.rs` file under `dir`.
fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The modules `src` names as `crate::name`.
fn named(src: &str) -> Vec<&str> {
    src.match_indices("crate::")
        .map(|(i, m)| {
            let rest = &src[i + m.len()..];
            let end = rest
                .find(|c: char| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'))
                .unwrap_or(rest.len());
            &rest[..end]
        })
        .collect()
}

/// The top-level module a file under `server/` belongs to (`None` for `lib.rs`, `main.rs`).
fn module_of(root: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(root).ok()?;
    let mut parts: Vec<String> = rel
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    // An engines crate of its own keeps its modules one folder down.
    if parts.first().is_some_and(|p| p == "engines") && parts.len() > 1 {
        parts.remove(0);
    }
    let first = parts.first()?.trim_end_matches(".rs").to_string();
    (parts.len() > 1 || !matches!(first.as_str(), "lib" | "main")).then_some(first)
}

#[test]
fn no_module_imports_from_a_tier_above_its_own() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("server");
    let mut files = vec![];
    sources(&root, &mut files);
    assert!(
        files.len() > 100,
        "read {} files under {root:?}",
        files.len()
    );
    let mut wrong = BTreeMap::<String, Vec<String>>::new();
    let mut unplaced = vec![];
    for file in &files {
        let Some(module) = module_of(&root, file) else {
            continue;
        };
        let Some(own) = rank(&module) else {
            unplaced.push(module);
            continue;
        };
        let src = std::fs::read_to_string(file).unwrap();
        for name in named(&src) {
            if rank(name).is_some_and(|r| r < own) {
                let at = file.strip_prefix(&root).unwrap().display().to_string();
                wrong.entry(at).or_default().push(name.to_string());
            }
        }
    }
    unplaced.sort();
    unplaced.dedup();
    assert!(
        unplaced.is_empty(),
        "modules in no tier (add them to TIERS): {unplaced:?}"
    );
    for names in wrong.values_mut() {
        names.sort();
        names.dedup();
    }
    assert!(
        wrong.is_empty(),
        "imports from a tier above: {}",
        wrong
            .iter()
            .map(|(f, n)| format!("{f} -> {}", n.join(", ")))
            .collect::<Vec<_>>()
            .join("; ")
    );
}

/// The test's reader itself: it finds what a file names, and places files in modules.
#[test]
fn the_reader_finds_imports_and_places_files() {
    assert_eq!(
        named("use crate::protocol::X; f(crate::runtime::predict::pool())"),
        ["protocol", "runtime"]
    );
    let root = Path::new("/r/server");
    let m = |p: &str| module_of(root, &root.join(p));
    assert_eq!(m("runtime/core.rs").as_deref(), Some("runtime"));
    assert_eq!(m("engines/predict/mod.rs").as_deref(), Some("predict"));
    assert_eq!(m("geom.rs").as_deref(), Some("geom"));
    assert_eq!(m("lib.rs"), None);
    assert!(rank("api") < rank("runtime"));
}
