//! No circular imports between the files of a crate: within every workspace crate, the graph
//! of which file's module names which (`crate::a::b` and `super::a` paths in its code) has no
//! cycle. A module's declaration of its own children (`mod x;`, `pub use x::Y` in a `mod.rs`)
//! is the module tree, not an import, and a file's `#[cfg(test)] mod` block is left out.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// A file's module path inside its crate: `src/task/env.rs` is `["task", "env"]`,
/// `src/task/mod.rs` `["task"]`, `src/lib.rs` and `src/main.rs` `[]`.
fn module_of(src: &Path, file: &Path) -> Vec<String> {
    let relative = file.strip_prefix(src).expect("under src");
    let mut parts: Vec<String> = relative
        .with_extension("")
        .components()
        .map(|c| c.as_os_str().to_string_lossy().into_owned())
        .collect();
    if matches!(
        parts.last().map(String::as_str),
        Some("lib" | "main" | "mod")
    ) {
        parts.pop();
    }
    parts
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("read src") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The code of a file without comments and without its `#[cfg(test)] mod` blocks.
fn code_of(text: &str) -> String {
    let text = match text.find("#[cfg(test)]\nmod ") {
        Some(at) => &text[..at],
        None => text,
    };
    text.lines()
        .map(|line| match line.find("//") {
            Some(at) => &line[..at],
            None => line,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

/// Every `prefix::a::b…` path in `code`, as its segments.
fn paths_after(code: &str, prefix: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let mut rest = code;
    while let Some(at) = rest.find(prefix) {
        let before = rest[..at].chars().next_back();
        rest = &rest[at + prefix.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_') {
            continue;
        }
        let mut segments = Vec::new();
        let mut tail = rest;
        loop {
            let end = tail
                .find(|c: char| !(c.is_alphanumeric() || c == '_'))
                .unwrap_or(tail.len());
            if end == 0 {
                break;
            }
            segments.push(tail[..end].to_owned());
            match tail[end..].strip_prefix("::") {
                Some(next) => tail = next,
                None => break,
            }
        }
        out.push(segments);
    }
    out
}

/// The import graph of one crate: module → modules it names.
fn graph_of(src: &Path) -> BTreeMap<Vec<String>, BTreeSet<Vec<String>>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let modules: BTreeMap<Vec<String>, PathBuf> = files
        .iter()
        .map(|f| (module_of(src, f), f.clone()))
        .collect();
    // The longest prefix of `path` that is a file's module (the crate root excluded).
    let resolve = |path: &[String]| -> Option<Vec<String>> {
        (1..=path.len())
            .rev()
            .map(|k| path[..k].to_vec())
            .find(|m| modules.contains_key(m))
    };
    let mut graph = BTreeMap::new();
    for (module, file) in &modules {
        let code = code_of(&std::fs::read_to_string(file).expect("read"));
        // `super` of `a/b.rs` is `a`; of `a/b/mod.rs` also `a`.
        let parent = module[..module.len().saturating_sub(1)].to_vec();
        let mut targets = BTreeSet::new();
        for path in paths_after(&code, "crate::") {
            targets.extend(resolve(&path));
        }
        for path in paths_after(&code, "super::") {
            let mut full = parent.clone();
            full.extend(path);
            targets.extend(resolve(&full));
        }
        targets.remove(module);
        graph.insert(module.clone(), targets);
    }
    graph
}

/// A cycle through the graph, as module paths, if there is one.
fn find_cycle(graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        Open,
        Done,
    }
    fn visit(
        node: &Vec<String>,
        graph: &BTreeMap<Vec<String>, BTreeSet<Vec<String>>>,
        marks: &mut BTreeMap<Vec<String>, Mark>,
        stack: &mut Vec<Vec<String>>,
    ) -> Option<Vec<String>> {
        marks.insert(node.clone(), Mark::Open);
        stack.push(node.clone());
        for next in graph.get(node).into_iter().flatten() {
            match marks.get(next) {
                Some(Mark::Open) => {
                    let from = stack.iter().position(|m| m == next).expect("on the stack");
                    let mut cycle: Vec<String> =
                        stack[from..].iter().map(|m| m.join("::")).collect();
                    cycle.push(next.join("::"));
                    return Some(cycle);
                }
                Some(Mark::Done) => {}
                None => {
                    if let Some(cycle) = visit(next, graph, marks, stack) {
                        return Some(cycle);
                    }
                }
            }
        }
        stack.pop();
        marks.insert(node.clone(), Mark::Done);
        None
    }
    let mut marks = BTreeMap::new();
    for node in graph.keys() {
        if !marks.contains_key(node)
            && let Some(cycle) = visit(node, graph, &mut marks, &mut Vec::new())
        {
            return Some(cycle);
        }
    }
    None
}

fn workspace_crates() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut crates: Vec<PathBuf> = std::fs::read_dir(&root)
        .expect("read the workspace")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.join("Cargo.toml").is_file() && p.join("src").is_dir())
        .collect();
    crates.sort();
    crates
}

#[test]
fn no_crate_has_a_circular_import_between_its_files() {
    let crates = workspace_crates();
    assert!(
        crates.len() >= 10,
        "found only {} crates: {crates:?}",
        crates.len()
    );
    let mut cycles = Vec::new();
    for dir in &crates {
        if let Some(cycle) = find_cycle(&graph_of(&dir.join("src"))) {
            cycles.push(format!(
                "{}: {}",
                dir.file_name().unwrap_or_default().to_string_lossy(),
                cycle.join(" -> ")
            ));
        }
    }
    assert!(
        cycles.is_empty(),
        "circular imports:\n{}",
        cycles.join("\n")
    );
}

#[test]
fn the_check_finds_a_cycle_between_two_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = dir.path().join("src");
    std::fs::create_dir_all(src.join("task")).expect("mkdir");
    std::fs::write(src.join("lib.rs"), "pub mod task;\n").expect("write");
    std::fs::write(src.join("task/mod.rs"), "pub mod env;\npub mod scripted;\n").expect("write");
    std::fs::write(
        src.join("task/env.rs"),
        "use super::scripted::Controller;\n// crate::task::nothing in a comment\n",
    )
    .expect("write");
    std::fs::write(
        src.join("task/scripted.rs"),
        "pub fn f(_: &crate::task::env::Env) {}\n",
    )
    .expect("write");
    let cycle = find_cycle(&graph_of(&src)).expect("a cycle");
    assert_eq!(cycle.len(), 3, "{cycle:?}");
    assert!(cycle.contains(&"task::env".to_owned()), "{cycle:?}");
    assert!(cycle.contains(&"task::scripted".to_owned()), "{cycle:?}");
    // Without the back edge there is none; a test module's imports do not count.
    std::fs::write(
        src.join("task/scripted.rs"),
        "pub fn f() {}\n#[cfg(test)]\nmod tests {\n    use crate::task::env::Env;\n}\n",
    )
    .expect("write");
    assert_eq!(find_cycle(&graph_of(&src)), None);
}
