//! The house's one direction (issue 44): the server's modules stand in tiers, and a module
//! imports only from its own tier or below:
//!
//! cli > app > config > replay > api > record > protocol > {study, lab, input} > {runtime, tasks} >
//! bridge > engines.
//!
//! The engines (geometry to calibration, in `server/` or their own crate's folder) are the
//! ground floor. Read from the source as written: every `crate::module` a file names.
//!
//! And no file imports another that imports it back, directly or round a loop (a module's
//! own `mod.rs` and the files under it excepted: they are one module). And nothing grows
//! past what a reader holds: no source file (Rust, the dashboard's JavaScript) of 700 lines
//! or more, no Rust function over 120.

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
        "tf",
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

/// A file's module path under `server/` (`runtime::predict`, `api`), the engines' folder
/// left out; `None` for `lib.rs`, `main.rs` and test files.
fn file_module(root: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(root).ok()?;
    let rel = rel.strip_prefix("engines").unwrap_or(rel);
    let mut parts: Vec<String> = rel
        .with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if parts.last().is_some_and(|p| p == "mod") {
        parts.pop();
    }
    let test = parts
        .iter()
        .any(|p| p == "tests" || p.starts_with("tests_") || p == "test");
    let top = matches!(parts.as_slice(), [one] if one == "lib" || one == "main");
    (!parts.is_empty() && !test && !top).then(|| parts.join("::"))
}

/// `src` without its `#[cfg(test)] mod tests` and its comment lines.
fn code_of(src: &str) -> String {
    let src = src.split("#[cfg(test)]\nmod tests").next().unwrap_or("");
    src.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The paths `src` names from `crate::`, `super::` and `self::`, each made absolute for a
/// file in module `module` (`a::b`).
fn paths_named(module: &str, src: &str) -> Vec<String> {
    let parent = module.rsplit_once("::").map_or("", |(p, _)| p);
    let mut out = vec![];
    for start in ["crate::", "super::", "self::"] {
        for (i, _) in src.match_indices(start) {
            let before = src[..i].chars().next_back();
            if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
                continue;
            }
            let rest = &src[i + start.len()..];
            let mut segs = vec![];
            let mut r = rest;
            loop {
                let end = r
                    .find(|c: char| !(c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_'))
                    .unwrap_or(r.len());
                if end == 0 {
                    break;
                }
                segs.push(&r[..end]);
                match r[end..].strip_prefix("::") {
                    Some(next) => r = next,
                    None => break,
                }
            }
            if segs.is_empty() {
                continue;
            }
            let base = match start {
                "crate::" => String::new(),
                "super::" => parent.to_string(),
                _ => module.to_string(),
            };
            let joined = segs.join("::");
            out.push(if base.is_empty() {
                joined
            } else {
                format!("{base}::{joined}")
            });
        }
    }
    out
}

#[test]
fn no_file_imports_another_that_imports_it_back() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("server");
    let mut files = vec![];
    sources(&root, &mut files);
    let mut code = BTreeMap::new();
    for file in &files {
        if let Some(m) = file_module(&root, file) {
            code.insert(m, code_of(&std::fs::read_to_string(file).unwrap()));
        }
    }
    // The file a path lands in: its longest prefix that is a file's module.
    let resolve = |path: &str| -> Option<String> {
        let segs: Vec<&str> = path.split("::").collect();
        (1..=segs.len())
            .rev()
            .map(|k| segs[..k].join("::"))
            .find(|m| code.contains_key(m))
    };
    let nested =
        |a: &str, b: &str| a.starts_with(&format!("{b}::")) || b.starts_with(&format!("{a}::"));
    let graph: BTreeMap<&str, Vec<String>> = code
        .iter()
        .map(|(m, src)| {
            let mut deps: Vec<String> = paths_named(m, src)
                .iter()
                .filter_map(|p| resolve(p))
                .filter(|d| d != m && !nested(d, m))
                .collect();
            deps.sort();
            deps.dedup();
            (m.as_str(), deps)
        })
        .collect();
    // A loop: a file that reaches itself again through what it imports.
    let mut loops = vec![];
    for &start in graph.keys() {
        let mut seen = std::collections::BTreeSet::new();
        let mut stack: Vec<(String, Vec<String>)> =
            vec![(start.to_string(), vec![start.to_string()])];
        while let Some((at, path)) = stack.pop() {
            for next in &graph[at.as_str()] {
                if next == start {
                    loops.push(format!("{} -> {start}", path.join(" -> ")));
                } else if seen.insert(next.clone()) {
                    let mut p = path.clone();
                    p.push(next.clone());
                    stack.push((next.clone(), p));
                }
            }
        }
    }
    assert!(graph.len() > 100, "read {} files", graph.len());
    assert!(loops.is_empty(), "import loops: {}", loops.join("; "));
}

/// The loop finder's reader: paths made absolute, and files placed in modules.
#[test]
fn the_loop_reader_resolves_paths_and_places_files() {
    assert_eq!(
        paths_named(
            "runtime::core",
            "use super::types::X; crate::geom::Twist; self::a"
        ),
        ["geom", "runtime::types", "runtime::core::a"]
    );
    let root = Path::new("/r/server");
    let m = |p: &str| file_module(root, &root.join(p));
    assert_eq!(m("runtime/predict.rs").as_deref(), Some("runtime::predict"));
    assert_eq!(m("engines/classify/mod.rs").as_deref(), Some("classify"));
    assert_eq!(m("runtime/predict/tests.rs"), None);
    assert_eq!(m("lib.rs"), None);
    assert!(code_of("a\n// crate::x\n#[cfg(test)]\nmod tests { crate::y }").trim() == "a");
}

/// Lines a file may not reach, and a function may not pass.
const FILE_LINES: usize = 700;
const FN_LINES: usize = 120;

/// The functions of `src` longer than [`FN_LINES`], as (name, lines): a `fn` line and the
/// first line after it that closes at its indentation (rustfmt's layout).
fn long_functions(src: &str) -> Vec<(String, usize)> {
    let lines: Vec<&str> = src.lines().collect();
    let mut out = Vec::new();
    for (i, l) in lines.iter().enumerate() {
        let body = l.trim_start();
        let indent = &l[..l.len() - body.len()];
        let mut words = body.split_whitespace().peekable();
        while words
            .peek()
            .is_some_and(|w| w.starts_with("pub") || ["const", "async", "unsafe"].contains(w))
        {
            words.next();
        }
        if words.next() != Some("fn") {
            continue;
        }
        let name: String = words
            .next()
            .unwrap_or("")
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let close = format!("{indent}}}");
        if let Some(n) = lines[i + 1..].iter().position(|m| *m == close) {
            // From the `fn` line to its closing brace, both counted.
            if n + 2 > FN_LINES {
                out.push((name, n + 2));
            }
        }
    }
    out
}

#[test]
fn no_file_reaches_700_lines_and_no_function_passes_120() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["server", "tests", "benches", "examples"] {
        if root.join(dir).is_dir() {
            sources(&root.join(dir), &mut files);
        }
    }
    // The copy of the peer robot is not ours; the dashboard's scripts are.
    files.retain(|f| !f.starts_with(root.join("tests/peers")));
    for e in std::fs::read_dir(root.join("web")).unwrap().flatten() {
        if e.path().extension().is_some_and(|x| x == "js") {
            files.push(e.path());
        }
    }
    let mut too_long = Vec::new();
    for f in &files {
        let src = std::fs::read_to_string(f).unwrap();
        let name = f.strip_prefix(root).unwrap().display().to_string();
        let n = src.lines().count();
        if n >= FILE_LINES {
            too_long.push(format!("{name}: {n} lines"));
        }
        if name.ends_with(".rs") {
            for (func, n) in long_functions(&src) {
                too_long.push(format!("{name}: fn {func}, {n} lines"));
            }
        }
    }
    assert!(files.len() > 100, "read only {} files", files.len());
    assert!(too_long.is_empty(), "split these:\n{}", too_long.join("\n"));
}

#[test]
fn the_length_reader_measures_functions_to_their_closing_brace() {
    let long = format!(
        "    pub(crate) async fn big() {{\n{}    }}\n",
        "        x;\n".repeat(130)
    );
    let short = "fn small() {\n    y;\n}\n";
    let found = long_functions(&format!("{short}impl A {{\n{long}}}\n"));
    assert_eq!(found, vec![("big".to_string(), 132)]);
    assert!(long_functions(short).is_empty());
}
