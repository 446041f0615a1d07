//! The layout rules of ARCHITECTURE.md, checked on the source tree: no source file over 600 lines
//! outside tests (the `tests` crate is all tests), no import cycle between the modules of a crate, and no module that imports from
//! its own parent (a `mod.rs` declares and re-exports its children; they import their siblings and
//! the leaves below them).
//!
//! Module edges are read from the paths a module names (`crate::a::b`, `super::c`, `self::d`),
//! resolved to the longest module file that exists; a module naming its own descendants is
//! declaring them, not an edge. Test modules (`tests.rs`, after `#[cfg(test)]`) do not count.

#![allow(clippy::unwrap_used)] // tests: panics are failures

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use testkit::harness::repository;

const CRATES: [&str; 6] = [
    "common",
    "physics-node",
    "topology-node",
    "geometry-node",
    "launch",
    "tests",
];

/// Most lines a source file outside tests may have.
const MAX_LINES: usize = 600;

type Module = Vec<String>;

/// The modules of `src` (binaries apart): module path → file.
fn modules(src: &Path) -> BTreeMap<Module, PathBuf> {
    let mut out = BTreeMap::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                if path.file_name().is_some_and(|n| n != "bin") {
                    stack.push(path);
                }
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path.strip_prefix(src).unwrap().with_extension("");
            let mut module: Module = rel.iter().map(|p| p.to_string_lossy().into()).collect();
            if ["mod", "lib", "main"].contains(&module.last().unwrap().as_str()) {
                module.pop();
            }
            if module.last().is_some_and(|m| m == "tests") {
                continue;
            }
            out.insert(module, path);
        }
    }
    out
}

/// The text of a module file without its in-file tests and line comments.
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    let text = text.split("#[cfg(test)]").next().unwrap_or_default();
    text.lines()
        .map(|l| l.split("//").next().unwrap_or_default())
        .collect::<Vec<_>>()
        .join("\n")
}

/// The modules `module` (in `path`) imports from, as paths resolved to existing modules.
fn edges(module: &Module, path: &Path, all: &BTreeMap<Module, PathBuf>) -> Vec<Module> {
    let text = code(path);
    let mut out = Vec::new();
    let bytes = text.as_bytes();
    for start in ["crate::", "super::", "self::"] {
        let mut from = 0;
        while let Some(i) = text[from..].find(start) {
            let at = from + i;
            from = at + start.len();
            if at > 0 && (bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_') {
                continue;
            }
            let path_text: String = text[at..]
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == ':')
                .collect();
            let parts: Vec<&str> = path_text.split("::").filter(|p| !p.is_empty()).collect();
            let mut target: Module = match parts[0] {
                "crate" => Vec::new(),
                "self" => module.clone(),
                // `super` of module `a::b` (file `a/b.rs` or `a/b/mod.rs`) is `a`.
                _ => module[..module.len().saturating_sub(1)].to_vec(),
            };
            let mut rest = &parts[1..];
            while rest.first() == Some(&"super") {
                target.pop();
                rest = &rest[1..];
            }
            target.extend(rest.iter().map(|s| s.to_string()));
            // The longest prefix that is a module.
            while !target.is_empty() && !all.contains_key(&target) {
                target.pop();
            }
            let is_descendant =
                target.len() >= module.len() && target[..module.len()] == module[..];
            if !target.is_empty() && !is_descendant {
                out.push(target);
            }
        }
    }
    out.sort();
    out.dedup();
    out
}

#[test]
fn no_source_file_outside_tests_is_over_600_lines() {
    let mut long = Vec::new();
    // The `tests` crate is all tests (its library is the harness).
    for krate in CRATES.iter().filter(|&&c| c != "tests") {
        let src = repository().join(krate).join("src");
        for path in modules(&src).values() {
            let lines = std::fs::read_to_string(path).unwrap().lines().count();
            if lines > MAX_LINES {
                long.push(format!("{} ({lines} lines)", path.display()));
            }
        }
    }
    assert!(
        long.is_empty(),
        "split by concern (ARCHITECTURE.md): {long:?}"
    );
}

#[test]
fn no_module_imports_its_parent_and_no_modules_import_each_other() {
    let mut found = Vec::new();
    for krate in CRATES {
        let src = repository().join(krate).join("src");
        let all = modules(&src);
        let graph: BTreeMap<&Module, Vec<Module>> =
            all.iter().map(|(m, p)| (m, edges(m, p, &all))).collect();
        for (&m, targets) in &graph {
            for t in targets {
                if m.len() > t.len() && m[..t.len()] == t[..] {
                    found.push(format!(
                        "{krate}: {} imports its ancestor {}",
                        m.join("::"),
                        t.join("::")
                    ));
                }
                // A cycle through two modules: each reaches the other.
                if m < t && reaches(&graph, t, m) {
                    found.push(format!(
                        "{krate}: {} and {} import each other",
                        m.join("::"),
                        t.join("::")
                    ));
                }
            }
        }
    }
    assert!(found.is_empty(), "{found:#?}");
}

/// Whether `to` is reachable from `from` along module edges.
fn reaches(graph: &BTreeMap<&Module, Vec<Module>>, from: &Module, to: &Module) -> bool {
    let mut seen = vec![from.clone()];
    let mut queue = vec![from.clone()];
    while let Some(m) = queue.pop() {
        for t in graph.get(&m).into_iter().flatten() {
            if t == to {
                return true;
            }
            if !seen.contains(t) {
                seen.push(t.clone());
                queue.push(t.clone());
            }
        }
    }
    false
}
