//! The modules of every crate layer without cycles (ARCHITECTURE.md): within a crate, no
//! top-level module refers to one that refers back to it, directly or through others. A
//! reference is a `crate::m` path outside comments and outside the `#[cfg(test)]` module at
//! a file's end (tests may share helpers across modules).

use std::collections::{BTreeMap, BTreeSet};
use std::fs;
use std::path::{Path, PathBuf};

/// The crates of the workspace: the root package and every member folder with a `src/`.
fn crate_roots() -> Vec<PathBuf> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut out = vec![root.join("src")];
    for entry in fs::read_dir(root).expect("the workspace folder") {
        let dir = entry.expect("a workspace entry").path();
        if dir.join("Cargo.toml").is_file() && dir.join("src").is_dir() {
            out.push(dir.join("src"));
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in fs::read_dir(dir).expect("a source folder") {
        let path = entry.expect("a source entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The file's code without comment lines and without its trailing test module.
fn code_of(text: &str) -> String {
    let end = [
        "#[cfg(test)]\nmod tests",
        "#[cfg(test)]\npub(crate) mod tests",
    ]
    .iter()
    .filter_map(|m| text.find(m))
    .min()
    .unwrap_or(text.len());
    text[..end]
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

fn is_ident(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The modules named by `crate::m::…` paths and by `crate::{m::…, …}` groups.
fn referenced_modules(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        let preceded = rest[..i].chars().next_back().is_some_and(is_ident);
        rest = &rest[i + "crate::".len()..];
        if preceded {
            continue; // `mumi_crate::` and the like
        }
        if let Some(group) = rest.strip_prefix('{') {
            // Names at the group's top level that are followed by `::` are modules.
            let (mut depth, mut word) = (1usize, String::new());
            for (j, c) in group.char_indices() {
                match c {
                    '{' => depth += 1,
                    '}' => {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                    }
                    ':' if depth == 1 && group[j..].starts_with("::") && !word.is_empty() => {
                        out.insert(std::mem::take(&mut word));
                    }
                    c if is_ident(c) && depth == 1 => word.push(c),
                    _ => word.clear(),
                }
            }
        } else {
            let name: String = rest.chars().take_while(|&c| is_ident(c)).collect();
            if rest[name.len()..].starts_with("::") {
                out.insert(name);
            }
        }
    }
    out
}

/// The top-level module graph of one crate: module → the modules it refers to.
fn module_graph(src: &Path) -> BTreeMap<String, BTreeSet<String>> {
    let mut files = Vec::new();
    rust_files(src, &mut files);
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in &files {
        let rel = file.strip_prefix(src).expect("a file under src");
        let top = rel
            .components()
            .next()
            .and_then(|c| c.as_os_str().to_str())
            .map(|s| s.trim_end_matches(".rs").to_string())
            .expect("a module name");
        if top == "lib" || top == "main" {
            continue;
        }
        let text = fs::read_to_string(file).expect("a source file");
        let refs = referenced_modules(&code_of(&text));
        graph
            .entry(top.clone())
            .or_default()
            .extend(refs.into_iter().filter(|m| *m != top));
    }
    let names: BTreeSet<String> = graph.keys().cloned().collect();
    for deps in graph.values_mut() {
        deps.retain(|m| names.contains(m));
    }
    graph
}

/// A cycle through `graph`, as the modules along it, if there is one.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        m: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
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
        for dep in graph.get(m).into_iter().flatten() {
            if let Some(c) = visit(dep, graph, path, done) {
                return Some(c);
            }
        }
        path.pop();
        done.insert(m.to_string());
        None
    }
    let mut done = BTreeSet::new();
    graph
        .keys()
        .find_map(|m| visit(m, graph, &mut Vec::new(), &mut done))
}

#[test]
fn no_crate_has_a_module_cycle() {
    let roots = crate_roots();
    assert!(roots.len() >= 9, "found only {roots:?}");
    let cycles: Vec<String> = roots
        .iter()
        .filter_map(|src| find_cycle(&module_graph(src)).map(|c| (src, c)))
        .map(|(src, c)| format!("{}: {}", src.display(), c.join(" → ")))
        .collect();
    assert!(cycles.is_empty(), "module cycles:\n{}", cycles.join("\n"));
}

/// The check sees the references it must: paths, groups, nested groups; not other crates'
/// paths, comments or the test module.
#[test]
fn references_are_read_from_paths_and_groups() {
    let code = code_of(
        "use crate::a::X;\nuse crate::{b::Y, c::{D, e::F}, Error};\nlet z = crate::g::h();\n\
         // crate::comment::Z\nuse mumi_crate::n::M;\n#[cfg(test)]\nmod tests { use crate::t::T; }",
    );
    let got: Vec<String> = referenced_modules(&code).into_iter().collect();
    assert_eq!(got, ["a", "b", "c", "g"]);
    let mut graph = BTreeMap::new();
    graph.insert("a".to_string(), BTreeSet::from(["b".to_string()]));
    graph.insert("b".to_string(), BTreeSet::from(["c".to_string()]));
    graph.insert("c".to_string(), BTreeSet::new());
    assert_eq!(find_cycle(&graph), None);
    graph.get_mut("c").unwrap().insert("a".to_string());
    assert_eq!(find_cycle(&graph).map(|c| c.len()), Some(4));
}
