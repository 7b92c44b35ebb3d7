//! The module graph of every crate has no cycles: each module imports only from modules below
//! it. Edges come from `crate::`/`super::` paths in the library code (test modules, which sit
//! at the end of a file after `#[cfg(test)]`, are left out), from a parent module's own uses of
//! its children, and through a parent's `pub use child::Item` re-exports to the child that
//! defines the item. Nodes are modules two levels deep (`planners::coscan`); the same check
//! then runs on the top-level modules alone (`planners` → `topo`).
//!
//! Run `cargo test -p mantm-tests --test module_layers -- --nocapture` to print both graphs.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// One parsed source file: its module path and its library text without comments.
struct Source {
    module: Vec<String>,
    is_dir_module: bool,
    text: String,
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Library code of a file: everything before its first `#[cfg(test)]`, comments removed.
fn library_text(raw: &str) -> String {
    let cut = raw.find("#[cfg(test)]").unwrap_or(raw.len());
    raw[..cut]
        .lines()
        .map(|l| match l.find("//") {
            Some(i) => &l[..i],
            None => l,
        })
        .collect::<Vec<_>>()
        .join("\n")
}

fn sources(src: &Path) -> Vec<Source> {
    let mut out = Vec::new();
    let mut stack = vec![src.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("read src dir") {
            let path = entry.expect("dir entry").path();
            if path.is_dir() {
                stack.push(path);
                continue;
            }
            if path.extension().is_none_or(|e| e != "rs") {
                continue;
            }
            let rel = path.strip_prefix(src).expect("under src");
            let mut module: Vec<String> = rel.iter().map(|c| c.to_string_lossy().trim_end_matches(".rs").to_string()).collect();
            let is_dir_module = matches!(module.last().map(String::as_str), Some("mod" | "lib" | "main"));
            if is_dir_module {
                module.pop();
            }
            let raw = std::fs::read_to_string(&path).expect("read source");
            out.push(Source { module, is_dir_module, text: without_inline_modules(&library_text(&raw)) });
        }
    }
    out
}

/// The first segment of every item of a `{a::b, c}` group at its top nesting level.
fn group_heads(group: &str) -> Vec<String> {
    let mut heads = Vec::new();
    let (mut depth, mut start) = (0usize, 0usize);
    let inner = &group[1..group.len().saturating_sub(1)];
    for (i, ch) in inner.char_indices().chain(std::iter::once((inner.len(), ','))) {
        match ch {
            '{' => depth += 1,
            '}' => depth = depth.saturating_sub(1),
            ',' if depth == 0 => {
                let item = inner[start..i].trim();
                let head: String = item.chars().take_while(|c| c.is_alphanumeric() || *c == '_').collect();
                if !head.is_empty() {
                    heads.push(item.to_string());
                }
                start = i + 1;
            }
            _ => {}
        }
    }
    heads
}

/// `text` with the bodies of inline `mod name { ... }` blocks blanked out: a `super::` inside one
/// names the file's own module, so it is no edge to another.
fn without_inline_modules(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(pos) = rest.find("mod ") {
        let before_ok = pos == 0 || !rest.as_bytes()[pos - 1].is_ascii_alphanumeric() && rest.as_bytes()[pos - 1] != b'_';
        let after = &rest[pos + 4..];
        let name_len = after.chars().take_while(|c| c.is_alphanumeric() || *c == '_').count();
        let tail = after[name_len..].trim_start();
        if !before_ok || name_len == 0 || !tail.starts_with('{') {
            out.push_str(&rest[..pos + 4]);
            rest = &rest[pos + 4..];
            continue;
        }
        let open = pos + 4 + name_len + (after[name_len..].len() - tail.len());
        out.push_str(&rest[..=open]);
        let mut depth = 0usize;
        let mut end = rest.len();
        for (i, c) in rest[open..].char_indices() {
            match c {
                '{' => depth += 1,
                '}' => {
                    depth -= 1;
                    if depth == 0 {
                        end = open + i;
                        break;
                    }
                }
                _ => {}
            }
        }
        // Keep `crate::` paths of the block (they are absolute); drop the rest.
        let body = &rest[open + 1..end];
        for p in paths_after(body, "crate::") {
            out.push_str(&format!(" crate::{};", p.join("::")));
        }
        rest = &rest[end..];
    }
    out.push_str(rest);
    out
}

/// Paths that follow `prefix` (`crate::`, `super::` or `child::`) in `text`, as segment lists.
fn paths_after(text: &str, prefix: &str) -> Vec<Vec<String>> {
    let mut out = Vec::new();
    let bytes = text.as_bytes();
    let mut from = 0;
    while let Some(pos) = text[from..].find(prefix) {
        let at = from + pos;
        from = at + prefix.len();
        if at > 0 && (bytes[at - 1].is_ascii_alphanumeric() || bytes[at - 1] == b'_' || bytes[at - 1] == b':') {
            continue;
        }
        let rest = &text[from..];
        if rest.starts_with('{') {
            let mut depth = 0;
            let end = rest
                .char_indices()
                .find(|&(_, c)| {
                    depth += match c {
                        '{' => 1,
                        '}' => -1,
                        _ => 0,
                    };
                    depth == 0
                })
                .map_or(rest.len(), |(i, _)| i + 1);
            for item in group_heads(&rest[..end]) {
                out.push(item.split("::").map(|s| s.trim().to_string()).collect());
            }
        } else {
            let path: String = rest.chars().take_while(|c| c.is_alphanumeric() || *c == '_' || *c == ':').collect();
            out.push(path.split("::").filter(|s| !s.is_empty()).map(str::to_string).collect());
        }
    }
    out
}

/// The module graph of one crate, nodes two levels deep.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let files = sources(src);
    let known: BTreeSet<Vec<String>> = files.iter().map(|f| f.module.clone()).collect();
    // Re-exports: (parent module, item) → the child that defines it.
    let mut reexports: BTreeMap<(Vec<String>, String), Vec<String>> = BTreeMap::new();
    for f in files.iter().filter(|f| f.is_dir_module) {
        for line in f.text.lines().map(str::trim).filter(|l| l.starts_with("pub use ")) {
            let body = line.trim_start_matches("pub use ").trim_end_matches(';');
            let Some((child, items)) = body.split_once("::") else { continue };
            let mut child_path = f.module.clone();
            child_path.push(child.to_string());
            if !known.contains(&child_path) {
                continue;
            }
            for item in items.trim_matches(|c| c == '{' || c == '}').split(',') {
                let name = item.split(" as ").last().unwrap_or(item).trim().to_string();
                reexports.insert((f.module.clone(), name), child_path.clone());
            }
        }
    }
    let resolve = |path: &[String]| -> Option<Vec<String>> {
        let mut best: Option<Vec<String>> = None;
        for len in 1..=path.len().min(2) {
            if known.contains(&path[..len]) {
                best = Some(path[..len].to_vec());
            }
        }
        let mut found = best?;
        if let Some(item) = path.get(found.len())
            && let Some(child) = reexports.get(&(found.clone(), item.clone()))
        {
            found = child.clone();
        }
        Some(found.into_iter().take(2).collect())
    };
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for f in &files {
        if f.module.is_empty() {
            continue;
        }
        let from: Vec<String> = f.module.iter().take(2).cloned().collect();
        let mut targets = Vec::new();
        for p in paths_after(&f.text, "crate::") {
            targets.extend(resolve(&p));
        }
        // `super::` in `a/b.rs` names `a`; in `a/mod.rs` it names the crate root.
        let parent: Vec<String> = f.module[..f.module.len() - 1].to_vec();
        for p in paths_after(&f.text, "super::") {
            if p.first().is_some_and(|s| s == "*") {
                continue;
            }
            let mut full = parent.clone();
            full.extend(p);
            targets.extend(resolve(&full));
        }
        // A parent module's own code that calls into its children (`coscan::CoScan` in `mod.rs`).
        if f.is_dir_module {
            let children: Vec<String> = known.iter().filter(|k| k.len() == f.module.len() + 1 && k.starts_with(&f.module)).filter_map(|k| k.last().cloned()).collect();
            let code: String = f.text.lines().filter(|l| !l.trim_start().starts_with("pub use ")).collect::<Vec<_>>().join("\n");
            for child in children {
                if !paths_after(&code, &format!("{child}::")).is_empty() {
                    let mut full = f.module.clone();
                    full.push(child);
                    targets.extend(resolve(&full));
                }
            }
        }
        let entry = graph.entry(from.join("::")).or_default();
        for t in targets {
            let t = t.join("::");
            if t != from.join("::") && !t.is_empty() {
                entry.insert(t);
            }
        }
    }
    graph
}

/// The graph on top-level modules (`a::b` → `a`), without self-edges.
fn top_level(graph: &BTreeMap<String, BTreeSet<String>>) -> BTreeMap<String, BTreeSet<String>> {
    let head = |s: &str| s.split("::").next().unwrap_or(s).to_string();
    let mut out: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for (from, tos) in graph {
        let entry = out.entry(head(from)).or_default();
        entry.extend(tos.iter().map(|t| head(t)).filter(|t| *t != head(from)));
    }
    out
}

/// One cycle of `graph`, if it has any.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    #[derive(Clone, Copy, PartialEq)]
    enum Mark {
        Open,
        Done,
    }
    fn visit(node: &str, graph: &BTreeMap<String, BTreeSet<String>>, marks: &mut BTreeMap<String, Mark>, path: &mut Vec<String>) -> Option<Vec<String>> {
        match marks.get(node) {
            Some(Mark::Done) => return None,
            Some(Mark::Open) => {
                let start = path.iter().position(|p| p == node).unwrap_or(0);
                let mut cycle = path[start..].to_vec();
                cycle.push(node.to_string());
                return Some(cycle);
            }
            None => {}
        }
        marks.insert(node.to_string(), Mark::Open);
        path.push(node.to_string());
        for next in graph.get(node).into_iter().flatten() {
            if let Some(c) = visit(next, graph, marks, path) {
                return Some(c);
            }
        }
        path.pop();
        marks.insert(node.to_string(), Mark::Done);
        None
    }
    let mut marks = BTreeMap::new();
    graph.keys().find_map(|n| visit(n, graph, &mut marks, &mut Vec::new()))
}

fn print(name: &str, graph: &BTreeMap<String, BTreeSet<String>>) {
    println!("== {name}");
    for (from, tos) in graph {
        println!("{from} -> {}", tos.iter().cloned().collect::<Vec<_>>().join(", "));
    }
}

#[test]
fn no_crate_has_an_import_cycle() {
    let mut failures = Vec::new();
    for krate in ["common", "htp", "proto", "actor", "learner"] {
        let graph = module_graph(&workspace().join(krate).join("src"));
        assert!(!graph.is_empty(), "{krate}: no modules found");
        let top = top_level(&graph);
        print(&format!("{krate} (two levels)"), &graph);
        print(&format!("{krate} (top level)"), &top);
        for (level, g) in [("two levels", &graph), ("top level", &top)] {
            if let Some(cycle) = find_cycle(g) {
                failures.push(format!("{krate} ({level}): {}", cycle.join(" -> ")));
            }
        }
    }
    assert!(failures.is_empty(), "import cycles:\n{}", failures.join("\n"));
}

#[test]
fn the_cycle_finder_finds_a_planted_cycle() {
    let dir = tempfile::tempdir().expect("tempdir");
    let src = dir.path();
    std::fs::create_dir_all(src.join("a")).expect("mkdir");
    std::fs::write(src.join("lib.rs"), "pub mod a;\npub mod b;\n").expect("write");
    std::fs::write(src.join("a/mod.rs"), "mod x;\nmod y;\npub use y::Thing;\n").expect("write");
    std::fs::write(src.join("a/x.rs"), "use crate::b::helper;\n").expect("write");
    std::fs::write(src.join("a/y.rs"), "pub struct Thing;\n").expect("write");
    std::fs::write(src.join("b.rs"), "// crate::a::Thing in a comment is no edge\npub fn helper() {}\n").expect("write");
    let graph = module_graph(src);
    assert_eq!(find_cycle(&graph), None, "{graph:?}");
    // `b` now uses the re-exported `Thing`, which resolves to `a::y`: still no cycle ...
    std::fs::write(src.join("b.rs"), "use crate::a::Thing;\npub fn helper() {}\n").expect("write");
    let graph = module_graph(src);
    assert!(graph["b"].contains("a::y"), "{graph:?}");
    assert_eq!(find_cycle(&graph), None);
    // ... but on the top level `a` → `b` → `a` is one.
    assert!(find_cycle(&top_level(&graph)).is_some());
    // A `super::` inside an inline module names the file's own module: no edge.
    std::fs::write(src.join("a/x.rs"), "use crate::b::helper;\nmod inner { use super::helper; }\n").expect("write");
    assert!(!module_graph(src)["a::x"].contains("a"), "{:?}", module_graph(src));
    // `a::y` calling back into `b` closes a cycle at two levels too.
    std::fs::write(src.join("a/y.rs"), "pub struct Thing;\nfn f() { crate::b::helper() }\n").expect("write");
    assert!(find_cycle(&module_graph(src)).is_some());
}
